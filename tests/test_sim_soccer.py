"""The soccer task (sim/soccer*.py): field, goals and outcomes, reward terms and the lingering check,
observation frames from both sides, the unaware variant, opponents, errors, seeding, the batched path,
and the scripted bot."""

import math

import numpy as np
import pytest

import sim
from sim.soccer import GOAL_X, LINE_X, SoccerEnv, line_up, scored
from sim.soccer_bot import SoccerBot, play_match
from sim.soccer_reward import DEFAULT_SCALES, reward_terms
from sim.world import body_to_world, world_to_body
from vec_helpers import assert_batched_equals_single

BALL_R, HALF = 0.25, (9.0, 6.0)


def soccer(**kw):
    kw.setdefault("seed", 0)
    return sim.make("soccer", **kw)


def _zeros(env):
    return np.zeros((env.n_agents, 3))


def _run(env, actions=None, n=1000):
    """Step until the match ends (or n decisions) with fixed actions; returns the infos."""
    infos = []
    for _ in range(n):
        infos.append(env.step(_zeros(env) if actions is None else actions, observe=False)[4])
        if env.done:
            break
    return infos


# ---- make, kick-off -------------------------------------------------------------------------
def test_registered_and_kick_off_lines_up_both_teams_with_the_ball_moving_at_the_centre():
    assert sim.TASKS["soccer"] is SoccerEnv
    env = soccer(n_robots=(1, 3), n_opponents=(0, 3))
    sides, counts = set(), set()
    for _ in range(16):
        env.reset()
        ws = env.world_state()
        R, O = env.n_agents, env.n_opponents
        assert 1 <= R <= 3 and 0 <= O <= 3 and ws["team"].shape == (R, 6) and ws["opponents"].shape == (O, 6)
        sign = np.sign(ws["defend_goal"][0])
        assert ws["defend_goal"].tolist() == [sign * GOAL_X, 0.0]
        assert ws["attack_goal"].tolist() == [-sign * GOAL_X, 0.0]
        # a row 2 m apart in front of its own goal, facing the other end
        np.testing.assert_allclose(ws["team"][:, 0], sign * LINE_X)
        np.testing.assert_allclose(np.diff(ws["team"][:, 1]), 2.0)
        np.testing.assert_allclose(np.cos(ws["team"][:, 2]), -sign, atol=1e-12)
        if O:
            np.testing.assert_allclose(ws["opponents"][:, 0], -sign * LINE_X)
            np.testing.assert_allclose(np.cos(ws["opponents"][:, 2]), sign, atol=1e-12)
        assert ws["ball"][:2].tolist() == [0.0, 0.0] and 0.5 <= np.hypot(*ws["ball"][2:]) <= 2.0
        sides.add(env.side)
        counts.add((R, O))
    assert sides == {"left", "right"} and len(counts) >= 5
    pos, yaw = line_up(3, 1.0)
    assert pos.tolist() == [[LINE_X, -2.0], [LINE_X, 0.0], [LINE_X, 2.0]] and np.allclose(yaw, np.pi)


# ---- field and goals -----------------------------------------------------------------------------
@pytest.mark.parametrize("speed", [25.0, 4.0])
@pytest.mark.parametrize("angle", [0.5 * math.pi, 0.2, -0.7 * math.pi, 0.27 * math.pi])
def test_field_boundary_holds_a_ball_fired_hard_at_a_wall(angle, speed):
    """A ball fired at a side wall or into a corner at 25 m/s (12x a robot's top speed) or 4 m/s stays
    in the field and bounces back (it may end the match in a goal). Contacts are found once per 0.02 s
    physics step, so a ball sinks into a wall by at most its travel in one step (0.5 m at 25 m/s, of
    the 2 m walls) before it is pushed back out."""
    sink = speed * 0.02 + 0.01
    env = soccer(time_limit_s=6.0)
    v = speed * np.array([math.cos(angle), math.sin(angle)])
    env.reset_to([[-6.0, -4.0]], [0.0], [[6.0, -4.0]], [math.pi], [0.0, 2.0], v)
    w, track, vel = env.world, [], []
    while not env.done:
        env.step(_zeros(env), observe=False)
        track.append(w.ball_pos.copy())
        vel.append(w.ball_vel.copy())
    for _ in range(50):                                                         # every physics step too
        w.step(1)
        track.append(w.ball_pos.copy())
        vel.append(w.ball_vel.copy())
    track, vel = np.array(track), np.array(vel)
    assert (np.abs(track) <= np.array(HALF) - BALL_R + sink).all()
    hit = np.abs(track).max(0) > np.array(HALF) - BALL_R - 0.1                  # it reached a wall ...
    assert hit.any()
    axis = int(np.argmax(hit))
    assert (np.sign(vel[:, axis]) == -np.sign(v[axis])).any()                 # ... and came back


def test_slope_edge_lets_the_ball_roll_up_and_back_and_keeps_the_robots_in():
    """field_edge="slope": a ball fired at a side wall or into a corner at 4 m/s rolls past the field's
    edge onto the 2 m slope (never past it), comes back into the field and does not come to rest on the
    slope; robots still stop at the edge. With walls the same ball never passes the edge."""
    from sim.soccer import SLOPE_RUN
    for angle in (0.5 * math.pi, 0.27 * math.pi):
        v = 4.0 * np.array([math.cos(angle), math.sin(angle)])
        peak = {}
        for edge in ("wall", "slope"):
            env = soccer(time_limit_s=8.0, field_edge=edge)
            env.reset_to([[-6.0, -4.0]], [0.0], [[6.0, -4.0]], [math.pi], [0.0, 2.0], v)
            track = []
            while not env.done:
                env.step(_zeros(env), observe=False)
                track.append(env.world.ball_pos.copy())
            track = np.array(track)
            peak[edge] = np.abs(track).max(0)
            if edge == "slope" and env.outcome is None:
                assert (np.abs(track[-1]) < np.array(HALF)).all()            # back on the field at the end
        assert (peak["wall"] < np.array(HALF)).all()
        assert (peak["slope"] > np.array(HALF)).any() and (peak["slope"] < np.array(HALF) + SLOPE_RUN).all()
    env = soccer(time_limit_s=3.0, field_edge="slope")
    env.reset_to([[7.0, 4.0], [-7.0, -5.0]], [0.3, -math.pi / 2], [], [], [0.0, 0.0])
    _run(env, np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    assert (np.abs(env.world.robot_pos) < np.array(HALF)).all() and env.world.contact_robot_wall.all()


def test_robots_cannot_leave_the_field():
    env = soccer(time_limit_s=3.0)
    env.reset_to([[7.0, 4.0], [-7.0, -5.0]], [0.3, -math.pi / 2], [], [], [0.0, 0.0])
    _run(env, np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    assert (np.abs(env.world.robot_pos) < np.array(HALF)).all() and env.world.contact_robot_wall.all()


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_goal_counts_for_the_right_team_on_either_side_and_the_outcome_is_zero_sum(side):
    """The ball rolled into the goal the learning team attacks is a win (+5 for it, -5 for the
    opponents); into its own goal a loss, whoever pushed it."""
    sign = -1.0 if side == "left" else 1.0                  # x sign of the defended goal
    team, opp = [[sign * 4.0, 4.0]], [[-sign * 4.0, -4.0]]
    for into, outcome in ((-sign, "win"), (sign, "loss")):
        env = soccer()
        env.reset_to(team, [0.0], opp, [0.0], [into * 5.5, 0.5], [into * 3.0, 0.0], defend_side=side)
        assert env.world_state()["defend_goal"][0] == sign * GOAL_X
        infos = _run(env)
        assert [i["outcome"] for i in infos[:-1]] == [None] * (len(infos) - 1) and len(infos) < 25
        last = infos[-1]
        assert last["outcome"] == outcome and last["success"] == (outcome == "win") and env.done
        assert last["reward_terms"]["termination"] == (5.0 if outcome == "win" else -5.0)
        assert last["opponent_reward_terms"]["termination"] == -last["reward_terms"]["termination"]
        assert env.episode_metrics()["outcome"] == outcome
        assert math.isnan(last["completion_time_s"]) == (outcome == "loss")
    env = soccer()
    env.reset_to(team, [0.0], opp, [0.0], [-sign * 5.5, 0.5], [-sign * 3.0, 0.0], defend_side=side)
    o, r, te, tr, info = [None] * 5
    while not env.done:
        o, r, te, tr, info = env.step(_zeros(env))
    assert te.all() and not tr.any() and r[0] == pytest.approx(sum(info["reward_terms"].values()))


def test_a_ball_rolling_past_the_disk_does_not_score_and_one_crossing_it_within_a_decision_does():
    env = soccer(time_limit_s=4.0)
    env.reset_to([[-4.0, 4.0]], [0.0], [], [], [4.0, 1.3], [3.0, 0.0])            # passes 1.3 m from the centre
    assert _run(env)[-1]["outcome"] == "draw"
    # 25 m/s, 0.95 m off the axis: it crosses the disk's edge, bounces off the end wall and ends the
    # decision outside the disk; the segment between its positions counts it
    env.reset_to([[-4.0, 4.0]], [0.0], [], [], [6.4, 0.95], [25.0, 0.0])
    info = env.step(_zeros(env))[4]
    assert np.hypot(*(env.world.ball_pos - env.attack_goal)) > 1.0 and info["outcome"] == "win"
    p0, goal = np.array([[6.4, 0.95], [6.4, 1.05]]), np.array([[8.0, 0.0]] * 2)
    assert scored(p0, p0 + [2.2, 0.0], goal).tolist() == [True, False]
    assert scored(p0, p0, goal).tolist() == [False, False] and scored(goal, goal, goal).all()


def test_time_out_is_a_draw_and_a_finished_match_refuses_steps():
    env = soccer(time_limit_s=0.5)
    env.reset_to([[-4.0, 0.0]], [0.0], [[4.0, 0.0]], [math.pi], [0.0, 0.0])
    for k in range(5):
        obs, r, te, tr, info = env.step(_zeros(env))
        assert info["outcome"] == (None if k < 4 else "draw")
    assert tr.all() and not te.any() and not info["success"] and info["reward_terms"]["termination"] == 0.0
    assert obs["local"][0, 14] == 0.0                                                # no time left
    with pytest.raises(ValueError, match="reset"):
        env.step(_zeros(env))


def test_robot_ball_contacts_are_reported():
    env = soccer(time_limit_s=3.0)
    env.reset_to([[-2.0, 0.0], [-2.0, 3.0]], [0.0, 0.0], [[3.0, -3.0]], [0.0], [-1.0, 0.0])
    infos = _run(env, np.array([[2.0, 0, 0], [0, 0, 0]]), n=15)           # robot 0 drives into the ball
    assert np.any([i["ball_touch"] for i in infos], axis=0).tolist() == [True, False]
    assert not np.any([i["opponent_ball_touch"] for i in infos])
    assert env.episode_metrics()["touches"] >= 1 and env.episode_metrics()["opponent_touches"] == 0


@pytest.mark.parametrize("restitution", [0.0, 0.8])
def test_a_robot_pushes_the_ball_by_default_and_kicks_it_with_a_kick_restitution(restitution):
    """A robot 1.5 m behind a resting ball drives at it at 2 m/s for 1 s and stops: by default the
    contact is inelastic, so the ball never moves faster than the robot (2 m/s); with restitution e
    it leaves at about (1 + e) 2 m/s (3.6 at e = 0.8) and rolls on much farther."""
    env = soccer(time_limit_s=10.0, kick_restitution=restitution)
    env.reset_to([[-6.0, 0.0]], [0.0], np.zeros((0, 2)), np.zeros(0), [-4.5, 0.0])
    speeds = []
    for k in range(40):
        env.step(np.array([[2.0 if k < 10 else 0.0, 0.0, 0.0]]))
        speeds.append(float(np.hypot(*env.world.ball_vel)))
    if restitution == 0.0:
        assert max(speeds) <= 2.0 + 1e-6 and env.world.ball_pos[0] < 1.0
    else:
        assert 3.3 < max(speeds) < 3.7 and env.world.ball_pos[0] > 3.0
    for bad in (-0.1, 1.5, float("nan"), "0.5"):
        with pytest.raises(ValueError, match="kick_restitution"):
            soccer(kick_restitution=bad)


# ---- reward ------------------------------------------------------------------------------------
def test_every_reward_term_on_a_constructed_situation():
    """Three robots (two 0.8 m apart), the ball at (6, 1) rolling +x at 1 m/s towards the goal at (8, 0)."""
    dt = 0.1
    rp = np.array([[0.0, 0.0], [0.0, 0.8], [3.0, 0.0]])
    t = reward_terms(rp, [6.0, 1.0], [1.0, 0.0], [8.0, 0.0], 0, dt=dt)
    assert set(t) == set(DEFAULT_SCALES)
    assert t["termination"] == 0.0
    assert t["ball_velocity"] == pytest.approx(1.0 * dt * 2 / math.sqrt(5))       # v . (2, -1) / sqrt(5)
    assert t["ball_position"] == pytest.approx(0.25 * dt * math.exp(-5.0))
    assert t["neighbor"] == pytest.approx(-1.0 * dt * 2 / 3)
    assert reward_terms(rp, [6.0, 1.0], [1.0, 0.0], [8.0, 0.0], 1)["termination"] == 5.0
    assert reward_terms(rp, [6.0, 1.0], [1.0, 0.0], [8.0, 0.0], -1)["termination"] == -5.0
    away = reward_terms(rp, [6.0, 1.0], [-1.0, 0.0], [8.0, 0.0], 0, dt=dt)["ball_velocity"]
    assert away == pytest.approx(-t["ball_velocity"])
    assert reward_terms(rp[:1], [6.0, 1.0], [1.0, 0.0], [8.0, 0.0], 0)["neighbor"] == 0.0     # alone
    s = reward_terms(rp, [6.0, 1.0], [1.0, 0.0], [8.0, 0.0], 1, dt=dt, scales={"termination": 2.0, "neighbor": 0.0})
    assert s["termination"] == 2.0 and s["neighbor"] == 0.0 and s["ball_position"] == t["ball_position"]


def test_reward_terms_in_the_env_are_the_functions_on_its_state_and_honour_scales():
    env = soccer(n_robots=2, n_opponents=2, reward_scales={"ball_position": 3.0})
    env.reset_to([[1.0, 0.0], [1.0, 0.7]], [0.0, 0.0], [[-3.0, 0.0], [-3.0, 0.6]], [0.0, 0.0], [5.0, -1.0],
                 [1.0, 0.5], defend_side="left")
    obs, r, te, tr, info = env.step(np.tile([0.5, 0.0, 0.1], (2, 1)))
    ws = env.world_state()
    want = reward_terms(ws["team"][:, :2], ws["ball"][:2], ws["ball"][2:], ws["attack_goal"], 0,
                        scales={"ball_position": 3.0})
    assert info["reward_terms"] == pytest.approx(want, rel=1e-12) and want["neighbor"] < 0
    assert r.tolist() == [pytest.approx(sum(want.values()))] * 2
    theirs = reward_terms(ws["opponents"][:, :2], ws["ball"][:2], ws["ball"][2:], ws["defend_goal"], 0,
                          scales={"ball_position": 3.0})
    assert info["opponent_reward_terms"] == pytest.approx(theirs, rel=1e-12)
    assert info["opponent_reward"] == pytest.approx(sum(theirs.values()))


def test_finishing_beats_lingering_for_any_time_left_with_the_papers_scales():
    """Lingering: the ball at rest (or circling at 2 m/s) just outside the goal disk, 1.01 m from its
    centre, earns the ball_position wage every decision. Finishing: the ball rolls in (win). With
    time-outs terminal, for every number n = 1..450 of decisions left (a whole 45 s match), scoring now
    must beat lingering to the time-out (for any gamma <= 1) and lingering first and scoring later
    (for gamma < 1 - wage / win = 0.9982, which includes PPO's 0.99)."""
    rp = np.array([[5.0, 1.5], [5.0, -1.5]])
    goal = np.array([8.0, 0.0])
    at = goal + [-1.01, 0.0]
    linger = sum(reward_terms(rp, at, [0.0, 0.0], goal, 0).values())
    circle = sum(reward_terms(rp, at, [0.0, 2.0], goal, 0).values())          # tangential: no velocity pay
    finish = sum(reward_terms(rp, goal + [-0.9, 0.0], [1.0, 0.0], goal, 1).values())
    assert linger == pytest.approx(0.25 * 0.1 * math.exp(-1.01 ** 2)) and circle == pytest.approx(linger)
    assert 0.009 < linger < 0.0093 and finish > 5.0
    n = np.arange(1, 451)
    for gamma in (0.99, 0.995, 0.998, 0.999, 1.0):
        geo = lambda k: (k if gamma == 1.0 else (1 - gamma ** k) / (1 - gamma))      # noqa: E731
        linger_n = linger * geo(n)                                                 # then a draw (0)
        later_n = linger * geo(n - 1) + gamma ** (n - 1) * finish
        assert finish > linger_n.max(), gamma
        assert (finish >= later_n.max()) == (gamma < 1 - linger / finish), gamma
    bound = 450 * DEFAULT_SCALES["ball_position"] * 0.1 * math.exp(-1)        # at rest on the disk's edge, 45 s
    assert bound == pytest.approx(4.14, abs=0.01) and bound < DEFAULT_SCALES["termination"]
    assert 1 - linger / finish == pytest.approx(0.9982, abs=1e-4)


@pytest.mark.parametrize("point", ["ball", "behind"])
def test_ball_shaping_is_off_by_default_and_telescopes_to_minus_the_first_potential(point):
    """ball_approach = s (gamma Phi' - Phi), Phi = -(nearest robot to the ball, or to the point behind
    it): its discounted sum over a match is -Phi_0 + gamma^T Phi_T, Phi_T = 0 after a goal; the
    opponents get theirs."""
    from sim.soccer import behind_ball
    env = soccer(n_robots=2, n_opponents=1, opponent="still")
    env.reset(seed=0)
    assert "ball_approach" not in env.step(_zeros(env))[4]["reward_terms"]        # the paper's terms only
    for gamma, match in ((0.99, "draw"), (0.95, "draw"), (0.99, "win")):
        env = soccer(n_robots=2, n_opponents=1, opponent="still", ball_shaping=2.0, reward_gamma=gamma,
                     time_limit_s=6.0, ball_shaping_point=point)
        if match == "win":       # the ball rolls into the attacked goal while the robots drive at it
            env.reset_to([[4.0, 2.0], [4.0, -2.0]], [0.0, 0.0], [[-6.0, 0.0]], [0.0], [6.0, 0.0], [3.0, 0.0],
                         defend_side="left")
        else:
            env.reset(seed=1)
        w, R = env.world, env.n_agents

        def phi(team):
            rows = w.robot_pos[:R] if team else w.robot_pos[R:]
            goal = env.attack_goal if team else env.defend_goal
            q = w.ball_pos if point == "ball" else behind_ball(w.ball_pos, goal)
            return -np.min(np.hypot(*(rows - q).T))
        phi0, ophi0, total, ototal, k = phi(True), phi(False), 0.0, 0.0, 0
        while not env.done:
            info = env.step(np.tile([1.0, 0.0, 0.0], (R, 1)))[4]
            total += gamma ** k * info["reward_terms"]["ball_approach"]
            ototal += gamma ** k * info["opponent_reward_terms"]["ball_approach"]
            k += 1
        assert env.outcome == match
        end, oend = (0.0, 0.0) if match == "win" else (phi(True), phi(False))
        assert total == pytest.approx(2.0 * (-phi0 + gamma ** k * end), rel=1e-9, abs=1e-9)
        assert ototal == pytest.approx(2.0 * (-ophi0 + gamma ** k * oend), rel=1e-9, abs=1e-9)
    for bad in ({"ball_shaping": -1.0}, {"ball_shaping": float("inf")}, {"reward_gamma": 0.0},
                {"reward_gamma": 1.5}, {"ball_shaping_point": "goal"}):
        with pytest.raises(ValueError, match=list(bad)[0]):
            soccer(**bad)


# ---- observation ------------------------------------------------------------------------------
def test_observation_shapes_and_the_ball_straight_ahead_at_plus_x():
    """Team robot 0 at (2, 1) facing north; the ball 3 m north of it, rolling south at 1 m/s."""
    env = soccer(n_robots=2, n_opponents=3)
    obs = env.reset_to([[2.0, 1.0], [0.0, -2.0]], [math.pi / 2, 0.0], [[-3.0, 0.0], [-3.0, 2.0], [4.0, 4.0]],
                       [0.0, 0.0, math.pi], [2.0, 4.0], [0.0, -1.0], defend_side="left")
    D = 9 + 2 * env.H
    assert env.local_dim == 15 and env.entity_dims == {"teammates": D, "opponents": D} and env.action_dim == 3
    assert env.action_low.tolist() == [-2.0, -1.0, -1.5] and env.action_high.tolist() == [2.0, 1.0, 1.5]
    assert obs["local"].shape == (2, 15) and obs["teammates"].shape == (2, 1, D) and obs["opponents"].shape == (2, 3, D)
    assert obs["teammates_mask"].all() and obs["opponents_mask"].all()
    loc = obs["local"][0]
    np.testing.assert_allclose(loc[6:8], [3.0, 0.0], atol=1e-12)                # ball ahead: +x
    np.testing.assert_allclose(loc[8:10], [-1.0, 0.0], atol=1e-12)              # rolling towards the robot
    np.testing.assert_allclose(loc[10:12], [-1.0, -6.0], atol=1e-12)            # attack (8, 0): 6 m east = right
    np.testing.assert_allclose(loc[12:14], [-1.0, 10.0], atol=1e-12)            # defend (-8, 0): left
    assert loc[14] == 1.0 and not loc[:6].any()
    np.testing.assert_allclose(obs["teammates"][0, 0, 0:2], [-3.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(obs["opponents"][0, 2, 0:2], [3.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(obs["opponents"][0, 2, 2:4], [0.0, 1.0], atol=1e-12)    # heading pi: to its left
    assert (obs["teammates"][..., -1] == 0.0).all() and (obs["opponents"][..., -1] == 1.0).all()   # team flag
    obs = env.step(np.array([[5.0, 0.0, 0.0], [1.0, 0.5, 0.2]]))[0]
    np.testing.assert_array_equal(obs["local"][:, 3:6], [[2.0, 0.0, 0.0], [1.0, 0.5, 0.2]])          # clipped
    w = env.world
    aim1 = w.robot_pos[1] + body_to_world(np.array([1.0, 0.5]), w.robot_yaw[1])
    np.testing.assert_allclose(obs["teammates"][0, 0, 6 + 2 * env.H:8 + 2 * env.H],
                               world_to_body(aim1 - w.robot_pos[0], w.robot_yaw[0]), atol=1e-12)


def _mirrored_pair(opp_a, opp_b):
    """env A and env B = A turned by 180 degrees about the centre with the teams swapped."""
    team, team_yaw = np.array([[-4.0, 1.0], [-2.5, -2.0]]), np.array([0.3, -0.4])
    opp, opp_yaw = np.array([[3.0, 0.5], [5.0, -1.0], [1.0, 3.0]]), np.array([2.8, 3.5, -1.0])
    ball, bv = np.array([1.0, -0.7]), np.array([0.8, 0.3])
    a = soccer(opponent=opp_a)
    a.reset_to(team, team_yaw, opp, opp_yaw, ball, bv, defend_side="left")
    b = soccer(opponent=opp_b)
    b.reset_to(-opp, opp_yaw + np.pi, -team, team_yaw + np.pi, -ball, -bv, defend_side="left")
    return a, b


def test_the_opponents_view_is_the_learning_teams_view_of_the_mirrored_match():
    """Turning the field by 180 degrees and swapping the teams swaps the roles: the opponents' own
    observation (what a policy opponent gets) equals the learning team's of the turned match, also
    after a few decisions with the same body-frame commands on both sides."""
    cmd_team = np.array([[1.0, 0.2, 0.3], [0.5, -0.5, -0.2]])
    cmd_opp = np.array([[0.8, 0.0, 0.1], [1.5, 0.3, 0.0], [-0.5, 0.4, 1.0]])
    seen = []
    a, b = _mirrored_pair(lambda o: (seen.append(o), cmd_opp)[1], lambda o: cmd_team)
    for k in range(4):
        theirs, mine = a.opponent_observation(), (b._obs() if k == 0 else ob)
        assert theirs.keys() == mine.keys()
        for key in theirs:
            np.testing.assert_allclose(theirs[key], mine[key], atol=1e-9, err_msg=f"{key} after {k} decisions")
        a.step(cmd_team)
        ob = b.step(cmd_opp)[0]
        for key in theirs:                                  # the callable got exactly that observation
            np.testing.assert_array_equal(seen[k][key], theirs[key])
    assert len(seen) == 4
    ws = a.world_state("opponents")
    assert ws["attack_goal"].tolist() == a.defend_goal.tolist() and ws["team"].shape == (3, 6)
    np.testing.assert_allclose(a.opponent_observation()["local"][:, 10:12],        # they attack our goal
                               world_to_body(a.defend_goal - ws["team"][:, :2], ws["team"][:, 2]), atol=1e-12)


def test_world_state_is_the_world_frame_state_of_each_side():
    env = soccer(n_robots=2, n_opponents=1)
    env.reset()
    env.step(np.array([[1.0, 0.5, 0.3], [0.0, 0.0, -1.0]]))
    w, ws, theirs = env.world, env.world_state(), env.world_state("opponents")
    rows = np.column_stack([w.robot_pos, w.robot_yaw, w.robot_vel, w.robot_omega])
    np.testing.assert_array_equal(ws["team"], rows[:2])
    np.testing.assert_array_equal(ws["opponents"], rows[2:])
    np.testing.assert_array_equal(ws["opponents"], theirs["team"])
    np.testing.assert_array_equal(ws["ball"], np.r_[w.ball_pos, w.ball_vel])
    assert theirs["defend_goal"].tolist() == ws["attack_goal"].tolist() and ws["ball"].shape == (4,)
    with pytest.raises(ValueError, match="side"):
        env.world_state("referee")


def test_unaware_variant_keeps_the_categories_empty():
    kw = dict(n_robots=3, n_opponents=2)
    D = 9 + 2 * 3
    for see_t, see_o in ((False, False), (False, True), (True, False)):
        env = soccer(observe_teammates=see_t, observe_opponents=see_o, **kw)
        obs = env.reset()
        assert obs["teammates"].shape == (3, 2 * see_t, D) and obs["teammates_mask"].shape == (3, 2 * see_t)
        assert obs["opponents"].shape == (3, 2 * see_o, D) and obs["opponents_mask"].shape == (3, 2 * see_o)
        assert obs["teammates_mask"].all() and obs["opponents_mask"].all()
        their = env.opponent_observation()                 # by default the opponents see as the learning team
        assert their["teammates"].shape[1] == see_t and their["opponents"].shape[1] == 3 * see_o
    env = soccer(observe_teammates=False, observe_opponents=False, opponent_observe_teammates=True, **kw)
    env.reset()
    their = env.opponent_observation()
    assert their["teammates"].shape[1] == 1 and their["opponents"].shape[1] == 0
    env.set_opponent("still", observe_opponents=True)
    assert env.opponent_observation()["opponents"].shape[1] == 3
    venv = sim.make_vec("soccer", n_envs=2, seed=0, fixed_entity_pad=True, observe_teammates=False, **kw)
    obs = venv.reset()
    assert obs["teammates"].shape[1] == 0 and obs["opponents"].shape[1] == 2 and obs["opponents_mask"].any()
    obs = sim.make_vec("soccer", n_envs=2, seed=0, fixed_entity_pad=True).reset()
    assert obs["teammates"].shape[1] == 2 and obs["opponents"].shape[1] == 3


def test_ball_features_append_the_ball_relative_to_each_robot_in_the_observers_frame():
    """ball_features=True: every teammate / opponent row is the paper's row plus the ball minus that
    robot (observer's body frame); masked and padded rows stay zero; the opponents' own view and the
    batched path get the same rows; envs that differ in it cannot share a batch."""
    kw = dict(n_robots=3, n_opponents=2, opponent=lambda o: np.zeros((2, 3)))
    plain, rich = soccer(**kw), soccer(ball_features=True, **kw)
    D = 9 + 2 * plain.H
    assert rich.entity_dims == {"teammates": D + 2, "opponents": D + 2}
    o_plain, o_rich = plain.reset(seed=4), rich.reset(seed=4)
    cmd = np.array([[1.0, 0.3, 0.5], [0.5, -0.5, -1.0], [-1.0, 0.2, 0.0]])
    for _ in range(5):
        o_plain, o_rich = plain.step(cmd)[0], rich.step(cmd)[0]
    for view in ((o_plain, o_rich), (plain.opponent_observation(), rich.opponent_observation())):
        for c in ("teammates", "opponents"):
            np.testing.assert_array_equal(view[1][c][..., :D], view[0][c])          # the paper's row unchanged
            np.testing.assert_array_equal(view[1][c + "_mask"], view[0][c + "_mask"])
    ws = rich.world_state()
    for a in range(3):
        others = [j for j in range(3) if j != a]
        want_t = [world_to_body(ws["ball"][:2] - ws["team"][j, :2], ws["team"][a, 2]) for j in others]
        want_o = [world_to_body(ws["ball"][:2] - ws["opponents"][j, :2], ws["team"][a, 2]) for j in range(2)]
        np.testing.assert_allclose(o_rich["teammates"][a, :, D:], want_t, atol=1e-9)
        np.testing.assert_allclose(o_rich["opponents"][a, :, D:], want_o, atol=1e-9)
    unaware = soccer(ball_features=True, observe_teammates=False, **kw).reset()
    assert unaware["teammates"].shape == (3, 0, D + 2) and unaware["opponents"].shape == (3, 2, D + 2)
    kw_vec = dict(n_robots=(1, 3), n_opponents=(0, 2), ball_features=True, time_limit_s=1.2, opponent="bot",
                  record=False)
    venv = sim.make_vec("soccer", n_envs=3, seed=7, **kw_vec)
    singles = [SoccerEnv(seed=np.random.SeedSequence([7, e]), **kw_vec) for e in range(3)]
    ended, obs = assert_batched_equals_single(venv, singles, ("teammates", "opponents"), 30,
                                              np.random.default_rng(0))
    assert ended >= 3 and obs["teammates"].shape[2] == D + 2
    for c in ("teammates", "opponents"):                    # padded entities are zero in the new columns too
        assert not obs[c][~obs[c + "_mask"]].any()
    from sim.soccer_obs import observe_batch
    with pytest.raises(ValueError, match="ball_features"):
        observe_batch([plain, rich], 3, 2, 2)
    with pytest.raises(ValueError, match="ball_features"):
        soccer(ball_features=1)


# ---- opponents ----------------------------------------------------------------------------------
def test_opponents_move_by_still_bot_policy_or_callable_and_never_take_agent_slots():
    class Policy:
        def act(self, obs, deterministic=False):
            self.calls = getattr(self, "calls", []) + [(obs["local"].shape, deterministic)]
            return np.tile([1.0, 0.0, 0.0], (len(obs["local"]), 1))
    pol = Policy()
    for opponent in ("still", "bot", SoccerBot(0.5), pol, lambda o: np.tile([0.0, 1.0, 0.0], (len(o["local"]), 1))):
        env = soccer(n_robots=2, n_opponents=3, opponent=opponent)
        obs = env.reset()
        start = env.world_state()["opponents"][:, :2].copy()
        for _ in range(5):
            obs, r, te, tr, info = env.step(_zeros(env))
        assert env.n_agents == 2 and obs["local"].shape[0] == 2 and r.shape == (2,)
        moved = np.hypot(*(env.world_state()["opponents"][:, :2] - start).T)
        assert (moved.max() > 0.2) == (opponent != "still"), opponent
    assert pol.calls == [((3, 15), True)] * 5                # deterministic, on the opponents' own observation
    env = soccer(n_opponents=0, opponent=lambda o: 1 / 0)   # never called without opponents
    env.reset()
    env.step(_zeros(env))


def test_set_opponent_gives_the_bot_a_strength_of_its_own_and_refuses_it_for_others():
    """bot_strength overrides the env's bot_strength for that bot only; the same bot as a SoccerBot of
    that strength plays the same match; it is refused for opponents that are not the bot."""
    env = soccer(n_robots=2, n_opponents=2, bot_strength=1.0)
    env.set_opponent("bot", bot_strength=0.3)
    assert env.opponent_kind == "bot" and env.opponent.strength == 0.3 and env.bot_strength == 1.0
    twin = soccer(n_robots=2, n_opponents=2, opponent=SoccerBot(0.3))
    env.reset(seed=4), twin.reset(seed=4)
    for _ in range(10):
        env.step(_zeros(env)), twin.step(_zeros(twin))
    np.testing.assert_array_equal(env.world_state()["opponents"], twin.world_state()["opponents"])
    env.set_opponent("bot")                                  # None: the env's own strength again
    assert env.opponent.strength == 1.0
    with pytest.raises(ValueError, match="bot_strength is for opponent='bot'"):
        env.set_opponent("still", bot_strength=0.5)
    with pytest.raises(ValueError, match="strength must be a number in"):
        env.set_opponent("bot", bot_strength=1.5)


@pytest.mark.parametrize("bad,match", [
    (lambda o: np.zeros((2, 3)), "shape"), (lambda o: np.zeros((3, 2)), "shape"), (lambda o: np.zeros(9), "shape"),
    (lambda o: np.full((3, 3), np.nan), "non-finite"), (lambda o: [[0, 0, np.inf]] * 3, "non-finite"),
    (lambda o: "fast", "array of numbers"),
])
def test_opponent_callables_of_the_wrong_shape_or_nan_raise_and_change_nothing(bad, match):
    env = soccer(n_robots=2, n_opponents=3, opponent=bad)
    env.reset()
    before = env.world_state()
    with pytest.raises(ValueError, match=match):
        env.step(_zeros(env))
    after = env.world_state()
    assert all(np.array_equal(before[k], after[k]) for k in before) and env.steps == 0
    env.set_opponent(lambda o: np.zeros((3, 3)))
    env.step(_zeros(env))
    venv = sim.make_vec("soccer", n_envs=2, seed=0, n_opponents=3)
    venv.reset()
    venv.envs[1].set_opponent(bad)
    state = [e.world_state()["team"] for e in venv.envs]
    with pytest.raises(ValueError, match=match):
        venv.step(np.zeros((venv.n_slots, 3)))
    assert all(np.array_equal(e.world_state()["team"], s) for e, s in zip(venv.envs, state))


@pytest.mark.parametrize("opts,name", [
    (dict(n_robots=0), "n_robots"), (dict(n_robots=(2, 1)), "n_robots"), (dict(n_robots=6), "n_robots"),
    (dict(n_opponents=-1), "n_opponents"), (dict(n_opponents=(0, 6)), "n_opponents"),
    (dict(opponent="ghost"), "opponent"), (dict(opponent=3), "opponent"), (dict(bot_strength=1.5), "bot_strength"),
    (dict(observe_teammates="no"), "observe_teammates"), (dict(opponent_observe_opponents=0), "opponent_observe"),
    (dict(time_limit_s=0), "time_limit_s"), (dict(defend_side="north"), "defend_side"),
    (dict(ball_speed=(3.0, 1.0)), "ball_speed"), (dict(ball_speed=2.0), "ball_speed"),
    (dict(history_stride=0), "history_stride"), (dict(reward_scales={"goal": 1.0}), "reward_scales"),
    (dict(n_goals=2), "unknown option"), (dict(field_edge="ice"), "field_edge"),
])
def test_bad_options_raise_value_error_naming_the_argument(opts, name):
    with pytest.raises(ValueError, match=name):
        sim.make("soccer", **opts)


def test_bad_actions_and_constructed_states_raise_and_the_env_stays_usable():
    env = soccer(n_robots=2, n_opponents=1)
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((2, 3)))
    env.reset()
    before = env.world.robot_pos.copy()
    for bad in (np.zeros((2, 2)), np.zeros((3, 3)), np.array([[0.0, np.nan, 0.0], [0, 0, 0]])):
        with pytest.raises(ValueError, match="actions"):
            env.step(bad)
    np.testing.assert_array_equal(env.world.robot_pos, before)
    env.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="inside the field"):
        env.reset_to([[9.5, 0.0]], [0.0], [], [], [0.0, 0.0])
    with pytest.raises(ValueError, match="team robots"):
        env.reset_to(np.zeros((0, 2)), [], [], [], [0.0, 0.0])
    with pytest.raises(ValueError, match="ball_pos"):
        env.reset_to([[1.0, 0.0]], [0.0], [], [], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="defend_side"):
        env.reset_to([[1.0, 0.0]], [0.0], [], [], [0.0, 0.0], defend_side="random")
    with pytest.raises(ValueError, match="strength"):
        SoccerBot(strength=-0.1)


# ---- seeding and the batch -------------------------------------------------------------------------
def _match(seed, opponent):
    env = soccer(seed=seed, n_robots=3, n_opponents=3, opponent=opponent, time_limit_s=8.0)
    bot = SoccerBot(0.6, seed=1)
    env.reset()
    states = []
    while not env.done:
        env.step(bot(env.world_state()), observe=False)
        states.append(np.concatenate([env.world_state()[k].ravel() for k in ("team", "opponents", "ball")]))
    return np.array(states), env.outcome


def test_same_seed_same_match_bit_for_bit():
    a, oa = _match(3, "bot")
    b, ob = _match(3, SoccerBot(0.3))
    c, oc = _match(3, SoccerBot(0.3))
    assert np.array_equal(b, c) and ob == oc                        # noisy bot re-seeded per episode
    assert not np.array_equal(a[:20], b[:20])
    d, _ = _match(4, "bot")
    assert not np.array_equal(a[:5], d[:5])
    env = soccer(seed=7, n_robots=(1, 3), n_opponents=(0, 3))
    o1 = env.reset(seed=11)
    env.step(_zeros(env))
    o2 = env.reset(seed=11)
    assert all(np.array_equal(o1[k], o2[k]) for k in o1)


@pytest.mark.parametrize("fixed_entity_pad,field_edge,kick", [(False, "wall", 0.0), (True, "wall", 0.0),
                                                             (False, "slope", 0.0), (False, "wall", 0.8)])
def test_vec_batched_step_equals_per_env_step(fixed_entity_pad, field_edge, kick):
    """sim.VecEnv steps SoccerEnvs in one pass (step_batch / observe_batch, the opponents' observations
    in one more); the outputs equal those of each env stepped alone, bit for bit, through auto-resets,
    with a different opponent in every env, on either field, with and without kicks. With kicks the
    matches are longer (3 s, 60 decisions), so that robots reach the ball: the rewards then differ from
    those of the same matches without kicks, so kicked contacts are among what is compared."""

    def run(kick_restitution, rewards=None):
        time_limit_s, steps = (3.0, 60) if kick else (1.2, 30)
        kw = dict(n_robots=(1, 3), n_opponents=(0, 3), time_limit_s=time_limit_s, record=False,
                  field_edge=field_edge, kick_restitution=kick_restitution)
        venv = sim.make_vec("soccer", n_envs=4, seed=5, fixed_entity_pad=fixed_entity_pad, **kw)
        assert venv._observe_batch is not None
        singles = [SoccerEnv(seed=np.random.SeedSequence([5, e]), **kw) for e in range(4)]
        lin = np.array([[0.1, -0.3, 0.05], [0.2, 0.1, -0.1], [0.0, 0.05, 0.3]])
        for envs in (venv.envs, singles):
            envs[0].set_opponent(SoccerBot(0.7))
            envs[1].set_opponent(lambda o: np.tanh(o["local"][:, 6:9] @ lin + o["opponents_mask"].sum(1)[:, None]))
            envs[2].set_opponent("bot")
        return assert_batched_equals_single(venv, singles, ("teammates", "opponents"), steps,
                                            np.random.default_rng(0), rewards)

    kicked = []
    ended, obs = run(kick, kicked)
    if fixed_entity_pad:
        assert obs["teammates"].shape[1] == 2 and obs["opponents"].shape[1] == 3
    assert ended >= 8
    if kick:                                               # the kicks changed the play: contacts happened
        pushed = []
        run(0.0, pushed)
        assert not np.array_equal(np.nan_to_num(kicked), np.nan_to_num(pushed))


# ---- the bot ---------------------------------------------------------------------------------------
def test_the_bot_beats_still_opponents_from_either_side():
    """20 seeded matches, 1-3 bots as the learning team against 1-3 still robots lined up in front of
    their goal: the bot must win most of them, on both sides of the field."""
    env = soccer(seed=0, n_robots=(1, 3), n_opponents=(1, 3), opponent="still", time_limit_s=30.0, record=False)
    wins, sides = 0, {"left": 0, "right": 0}
    for s in range(20):
        info = play_match(env, SoccerBot(), seed=s)
        wins += info["outcome"] == "win"
        sides[env.side] += info["outcome"] == "win"
    assert wins >= 16 and min(sides.values()) >= 5, (wins, sides)


def test_the_bot_roles_and_its_keeper_stands_between_ball_and_goal():
    bot = SoccerBot()
    state = {"team": np.array([[0.0, 0.0, 0, 0, 0, 0], [-7.0, 0.5, 0, 0, 0, 0], [-3.0, 3.0, 0, 0, 0, 0]]),
             "opponents": np.zeros((0, 6)), "ball": np.array([1.0, 0.0, 0.0, 0.0]),
             "attack_goal": np.array([8.0, 0.0]), "defend_goal": np.array([-8.0, 0.0])}
    assert bot.roles(state) == (0, 1, [2])
    env = soccer(opponent="still", time_limit_s=3.0)
    env.reset_to(state["team"][:, :2], np.zeros(3), [], [], [1.0, 3.0], defend_side="left")
    for _ in range(25):
        env.step(bot(env.world_state()), observe=False)
    ws = env.world_state()
    keeper, ball, goal = ws["team"][1, :2], ws["ball"][:2], ws["defend_goal"]
    u = (ball - goal) / np.hypot(*(ball - goal))
    k = keeper - goal
    assert abs(u[0] * k[1] - u[1] * k[0]) < 0.3 and 1.2 < np.dot(u, k) < 2.0


def test_two_iteration_training_run_on_soccer_against_the_bot(tmp_path):
    from rl import PPOConfig, train
    venv = sim.make_vec("soccer", n_envs=2, seed=0, n_robots=(1, 2), n_opponents=(0, 2), opponent="bot",
                        time_limit_s=1.0)
    cfg = PPOConfig(num_steps_per_env=8, num_learning_epochs=1, num_mini_batches=2)
    net = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(16,), value_hidden=(16,))
    train(venv, tmp_path, iterations=2, config=cfg, network=net, seed=0, verbose=False, plot=False)
    assert (tmp_path / "policy.npz").exists() and len((tmp_path / "progress.csv").read_text().splitlines()) == 3


def test_render_figure_and_gif(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    env = soccer(n_robots=2, n_opponents=2, opponent="bot", time_limit_s=0.3)
    env.reset()
    _run(env)
    assert env.render() is not None
    assert env.render(tmp_path / "match.gif").exists()


def test_behind_the_ball_potential_points_robots_round_to_the_side_away_from_the_goal():
    """With ball_shaping_point="behind" a robot 0.6 m behind the ball (the ball between it and the goal
    it attacks) has potential 0; the same distance on the goal's side of the ball costs 1.2 m."""
    from sim.soccer import BEHIND_BALL, ball_potential
    env = soccer(n_robots=1, n_opponents=1, opponent="still", ball_shaping=1.0, ball_shaping_point="behind")
    env.reset_to([[0.0, 3.0]], [0.0], [[5.0, -3.0]], [0.0], [0.0, 0.0], defend_side="right")   # attacks x = -8
    ball = np.array([[2.0, 0.0]])
    behind = np.array([[2.0 + BEHIND_BALL, 0.0], [0.0, 5.0]])      # team robot, then the opponent
    front = np.array([[2.0 - BEHIND_BALL, 0.0], [0.0, 5.0]])
    assert ball_potential([env], [behind], ball)[0] == pytest.approx(0.0, abs=1e-12)
    assert ball_potential([env], [front], ball)[0] == pytest.approx(-2 * BEHIND_BALL)
    # the opponents attack x = +8: their point behind the ball is on the other side
    opp = np.array([[9.0, 9.0], [2.0 - BEHIND_BALL, 0.0]])
    assert ball_potential([env], [opp], ball)[1] == pytest.approx(0.0, abs=1e-12)


def test_shaping_return_books_ball_approach_and_pays_distance_only_undiscounted():
    """A team that stands still d m from the point behind a ball at rest: each decision pays
    ball_approach = gamma Phi - Phi = (1 - gamma) d > 0, so the undiscounted sum (what return_mean logs)
    grows as T (1 - gamma) d with the time kept away, while the discounted sum stays d (1 - gamma^T) < d;
    the episode's ``shaping_return`` is that undiscounted sum and ``return`` minus it the paper's terms."""
    from sim.soccer import behind_ball
    gamma, scale = 0.99, 1.0
    sums = {}
    for dist in (3.0, 6.0):
        env = soccer(n_robots=1, n_opponents=1, opponent="still", ball_shaping=scale, reward_gamma=gamma,
                     time_limit_s=10.0, ball_shaping_point="behind")
        env.reset_to([[0.0, 5.5]], [0.0], [[0.0, -5.5]], [0.0], [0.0, 0.0], defend_side="left")
        q = behind_ball(env.world.ball_pos, env.attack_goal)
        away = q + dist * (q - env.world.ball_pos) / np.linalg.norm(q - env.world.ball_pos)   # further behind
        env.reset_to([away], [0.0], [[0.0, -5.5]], [0.0], [0.0, 0.0], defend_side="left")
        plain, disc, other, k = 0.0, 0.0, 0.0, 0
        while not env.done:
            info = env.step(_zeros(env))[4]
            plain += info["reward_terms"]["ball_approach"]
            disc += gamma ** k * info["reward_terms"]["ball_approach"]
            other += sum(v for t, v in info["reward_terms"].items() if t != "ball_approach")
            k += 1
        assert env.outcome == "draw" and k == 100
        assert plain == pytest.approx(k * (1 - gamma) * dist, rel=1e-6)
        assert disc == pytest.approx(dist * (1 - gamma ** k), rel=1e-6)
        ep = env.episode_metrics()
        assert ep["shaping_return"] == pytest.approx(plain, rel=1e-12)
        assert ep["return"] - ep["shaping_return"] == pytest.approx(other, rel=1e-9, abs=1e-12)
        sums[dist] = plain
    assert sums[6.0] == pytest.approx(2 * sums[3.0], rel=1e-6)         # farther away: more logged return
    env = soccer(n_robots=1, n_opponents=0, opponent="still")                     # shaping off: books zero
    env.reset(seed=0)
    env.step(_zeros(env))
    assert env.episode_metrics()["shaping_return"] == 0.0
