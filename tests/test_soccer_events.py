"""The soccer event detectors (multientity/soccer_events.py) on constructed matches, and one real recorded match."""

import numpy as np
import pytest

import sim
from multientity import soccer_events as se


def trace(T=30, A=3, O=3):
    """An empty match: nobody touches, the ball at rest at the origin."""
    return {"touch": np.zeros((T, A + O), bool), "ball_pos": np.zeros((T, 2)), "ball_vel": np.zeros((T, 2)),
            "team_contact": np.zeros((T, A, A), bool), "n_team": A, "dt": 0.1, "outcome": "draw"}


def roll(tr, t0, t1, p0, p1):
    """The ball rolls in a straight line from p0 (decision t0) to p1 (decision t1)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    for t in range(t0, t1 + 1):
        tr["ball_pos"][t] = p0 + (p1 - p0) * (t - t0) / (t1 - t0)
        tr["ball_vel"][t] = (p1 - p0) / ((t1 - t0) * tr["dt"])


def test_touch_runs_split_by_gaps_and_robots():
    touch = np.zeros((8, 3), bool)
    touch[1:3, 0] = True            # robot 0 at 1-2
    touch[2, 2] = True              # robot 2 at 2, overlapping
    touch[5:8, 0] = True            # robot 0 again at 5-7 (open at the end)
    assert se.touch_runs(touch) == [(0, 1, 2), (2, 2, 2), (0, 5, 7)]


def test_a_pass_is_found_and_a_dribble_or_a_short_tap_is_not():
    tr = trace()
    tr["touch"][2:4, 0] = True                  # robot 0 pushes ...
    roll(tr, 3, 12, (0, 0), (3, 0))             # ... the ball rolls 3 m ...
    tr["touch"][12:14, 1] = True                # ... to robot 1
    (p,) = se.find_passes(tr)
    assert (p["from"], p["to"], p["t_release"], p["t_receive"]) == (0, 1, 3, 12)
    assert p["travel_m"] == pytest.approx(3.0)
    assert se.find_passes(tr, min_travel_m=3.5) == []      # too short for that threshold
    assert len(se.find_passes(tr, max_gap_s=0.9)) == 1      # received 0.9 s after the release: in time
    assert se.find_passes(tr, max_gap_s=0.8) == []          # a limit below the 0.9 s it took

    dribble = trace()
    dribble["touch"][2:4, 0] = dribble["touch"][12:14, 0] = True     # the same robot twice: no pass
    roll(dribble, 3, 12, (0, 0), (3, 0))
    assert se.find_passes(dribble) == []

    to_opponent = trace()
    to_opponent["touch"][2:4, 0] = to_opponent["touch"][12:14, 4] = True   # an opponent receives: no pass
    roll(to_opponent, 3, 12, (0, 0), (3, 0))
    assert se.find_passes(to_opponent) == []


def test_a_rebound_needs_an_opponent_and_a_reversed_ball():
    tr = trace()
    tr["touch"][2:4, 1] = True                  # team robot 1 kicks towards +x
    roll(tr, 3, 10, (0, 0), (2, 0))
    tr["touch"][10:12, 3] = True                # opponent (world index 3) in the way
    roll(tr, 12, 20, (2, 0), (0.5, 0.2))        # the ball comes back
    (r,) = se.find_rebounds(tr)
    assert (r["by"], r["off"], r["t_touch"]) == (1, 3, 10) and r["cos"] < -0.9

    deflected = trace()
    deflected["touch"][2:4, 1] = deflected["touch"][10:12, 3] = True
    roll(deflected, 3, 10, (0, 0), (2, 0))
    roll(deflected, 12, 20, (2, 0), (3, 1))     # the ball goes on forwards: not a rebound
    assert se.find_rebounds(deflected) == []

    teammate = trace()
    teammate["touch"][2:4, 1] = teammate["touch"][10:12, 2] = True       # a teammate, not an opponent
    roll(teammate, 3, 10, (0, 0), (2, 0))
    roll(teammate, 12, 20, (2, 0), (0.5, 0.2))
    assert se.find_rebounds(teammate) == []

    late = trace(T=60)
    late["touch"][2:4, 1] = late["touch"][40:42, 3] = True               # 3.6 s later: beyond within_s
    roll(late, 3, 40, (0, 0), (2, 0))
    roll(late, 42, 50, (2, 0), (0.5, 0.2))
    assert se.find_rebounds(late) == []


def test_collisions_are_runs_of_teammate_contact():
    tr = trace()
    tr["team_contact"][4:7, 0, 2] = tr["team_contact"][4:7, 2, 0] = True
    tr["team_contact"][9, 1, 2] = tr["team_contact"][9, 2, 1] = True
    assert se.find_collisions(tr) == [{"robots": (0, 2), "t": 4}, {"robots": (1, 2), "t": 9}]


def test_a_recorded_match_has_consistent_arrays_and_renders_a_window(tmp_path):
    class Still:                                 # a "policy" that stands still
        def act(self, obs, deterministic=True, rng=None):
            return np.zeros((len(obs["local"]), 3))
    env, tr = se.record_match(Still(), 3, dict(n_robots=2, n_opponents=1, opponent="bot", time_limit_s=3.0))
    T = len(tr["touch"])
    assert T == env.steps and tr["touch"].shape == (T, 3) and tr["team_contact"].shape == (T, 2, 2)
    assert tr["ball_pos"].shape == tr["ball_vel"].shape == (T, 2) and tr["outcome"] == env.outcome
    assert tr["team_pos"].shape == (T, 2, 2) and np.array_equal(tr["team_pos"][-1], env.world.robot_pos[:2])
    path = se.render_window(env, tmp_path / "w.gif", t_centre=T // 2, before_s=0.5, after_s=0.5)
    assert path.stat().st_size > 0
    from PIL import Image
    assert Image.open(path).n_frames == 11                  # every decision from 0.5 s before to 0.5 s after
    with pytest.raises(ValueError, match="holds no recorded state"):
        env.render(tmp_path / "late.gif", window=(10.0, 11.0))


def test_event_window_spans_a_pass_from_before_its_release_and_the_rest_3_s_either_side():
    # a pass released at decision 10 and received at 25 (dt 0.1 s): centred on the reception,
    # 1 s before the release = 2.5 s before the centre, 2 s after it
    t, before, after = se.event_window("pass", {"t_release": 10, "t_receive": 25}, 0.1)
    assert t == 25 and before == pytest.approx(2.5) and after == 2.0
    assert se.event_window("rebound", {"t_touch": 7, "by": 0, "off": 3, "cos": -1.0}, 0.1) == (7, 3.0, 3.0)
    assert se.event_window("collision", {"robots": (0, 1), "t": 40}, 0.1) == (40, 3.0, 3.0)


def test_a_constructed_kick_to_a_teammate_is_found_as_a_pass():
    # robot 0 drives the ball +x at 2 m/s for 1 s and stops; robot 1 stands 4 m down the line facing it.
    # record_from plays the match reset_to built, and find_passes sees the ball go from 0 to 1.
    class Kick:
        t = 0

        def act(self, obs, deterministic=True, rng=None):
            a = np.zeros((len(obs["local"]), 3))
            self.t += 1
            a[0, 0] = 2.0 if self.t <= 10 else 0.0
            return a
    env = sim.make("soccer", n_robots=2, n_opponents=0, opponent="still", time_limit_s=6.0, record=True)
    obs = env.reset_to([[-1.2, 0.0], [4.0, 0.0]], [0.0, np.pi], np.zeros((0, 2)), np.zeros(0), [-0.5, 0.0],
                       defend_side="left")
    tr = se.record_from(env, obs, Kick())
    assert len(tr["touch"]) == env.steps == 60 and env.outcome == "draw"
    (p,) = se.find_passes(tr)
    assert (p["from"], p["to"]) == (0, 1) and p["t_receive"] > p["t_release"] and p["travel_m"] > 1.5
    assert se.find_passes(tr, max_gap_s=0.5) == []         # received 1.2 s after the release
    obs = env.reset_to([[-1.2, 0.0], [4.0, 0.0]], [0.0, np.pi], np.zeros((0, 2)), np.zeros(0), [-0.5, 0.0],
                       defend_side="left")
    short = se.record_from(env, obs, Kick(), max_decisions=15)
    assert len(short["touch"]) == env.steps == 15 and short["outcome"] is None and not env.done
    assert np.array_equal(short["touch"], tr["touch"][:15])
