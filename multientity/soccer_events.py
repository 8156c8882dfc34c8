"""Finding moments worth a GIF in soccer matches: a pass, a rebound off an opponent, teammates colliding.

``multientity reproduce soccer`` plays matches one at a time with :func:`record_match`, which keeps,
per decision, who touched the ball, where the ball was and how fast it moved, and which robots of
the learning team touched each other. The detectors below read only those arrays, so each can be
checked on a constructed match (``tests/test_soccer_events.py``):

- :func:`find_passes`: the ball goes from one robot of the learning team to a teammate: the next
  robot to touch it after robot ``i`` lets go is teammate ``j != i``, nobody else touched it in
  between, and it rolled at least ``min_travel_m`` between the two touches.
- :func:`find_rebounds`: a robot of the learning team touches the ball, the next robot to touch it
  is an opponent within ``within_s``, and the ball leaves that contact moving against its direction
  before it (the cosine of the angle between the ball's velocities just before and just after is
  below ``max_cos``).
- :func:`find_collisions`: two robots of the learning team in contact with each other.

:func:`event_window` gives the span of each event's GIF, drawn by :func:`render_window`.

Times are decision indices (``dt`` s apart, 0.1 s in soccer); index t is the state after decision t.
"""

from __future__ import annotations

import numpy as np

import sim


def record_match(policy, seed, env_kwargs):
    """Play one match of ``policy`` (Beta-mean actions) as the learning team and keep what the detectors read.

    Returns ``(env, trace)``: the finished env (``record=True``, so it can render any window of the
    match) and ``trace`` as :func:`record_from` gives it.
    """
    env = sim.make("soccer", seed=seed, record=True, **env_kwargs)
    return env, record_from(env, env.reset(seed=seed), policy)


def record_from(env, obs, policy, max_decisions=None):
    """Play the started match ``env`` (its first observation ``obs``: from ``reset`` or ``reset_to``) to
    its end with ``policy`` (Beta-mean actions) and return the trace the detectors read: ``touch (T, A + O)
    bool`` (robot-ball contacts of each decision, the learning team's A robots first), ``ball_pos (T, 2)``
    m and ``ball_vel (T, 2)`` m/s, ``team_pos (T, A, 2)`` m (the learning team's robots; all world
    frame, after each decision), ``team_contact (T, A, A) bool``
    (learning-team robots touching each other), ``n_team`` A, ``dt`` s and ``outcome``. Make ``env``
    with ``record=True`` to render windows of the match afterwards. ``max_decisions`` (None: to the
    match's end): stop after that many decisions (``outcome`` is then None if the match goes on).
    """
    A = env.n_agents
    touch, ball_pos, ball_vel, team_pos, team_contact = [], [], [], [], []
    while not env.done and (max_decisions is None or len(touch) < max_decisions):
        obs = env.step(policy.act(obs, deterministic=True))[0]
        w = env.world
        touch.append(w.contact_robot_ball.copy())
        ball_pos.append(w.ball_pos.copy())
        ball_vel.append(w.ball_vel.copy())
        team_pos.append(w.robot_pos[:A].copy())
        team_contact.append(w.contact_robot_robot[:A, :A].copy())
    return {"touch": np.array(touch), "ball_pos": np.array(ball_pos), "ball_vel": np.array(ball_vel),
            "team_pos": np.array(team_pos), "team_contact": np.array(team_contact), "n_team": A, "dt": env.dt,
            "outcome": env.outcome}


def touch_runs(touch):
    """Runs of consecutive decisions in which one robot touched the ball: list of (robot, first t, last t),
    in time order. ``touch (T, N) bool``. Two robots touching at once give two runs."""
    runs, open_runs = [], {}
    for t, row in enumerate(np.asarray(touch, dtype=bool)):
        for i in list(open_runs):
            if not row[i]:
                runs.append((i, open_runs.pop(i), t - 1))
        for i in np.flatnonzero(row):
            open_runs.setdefault(int(i), t)
    T = len(touch)
    runs += [(i, t0, T - 1) for i, t0 in open_runs.items()]
    return sorted(runs, key=lambda r: (r[1], r[0]))


def find_passes(trace, min_travel_m=1.5, max_gap_s=None):
    """Passes between robots of the learning team: list of dicts ``from``, ``to`` (robot indices),
    ``t_release`` (last decision the passer touched), ``t_receive`` (first decision the receiver touched),
    ``travel_m`` (ball displacement between them). ``max_gap_s`` (None: no limit): the receiver must
    touch the ball within that many seconds of the release, so a loose ball collected much later
    does not count."""
    runs, A = touch_runs(trace["touch"]), trace["n_team"]
    out = []
    for (i, _, t_end), (j, t_start, _) in zip(runs, runs[1:]):
        if i < A and j < A and i != j and t_start > t_end:
            if max_gap_s is not None and (t_start - t_end) * trace["dt"] > max_gap_s:
                continue
            travel = float(np.linalg.norm(trace["ball_pos"][t_start] - trace["ball_pos"][t_end]))
            if travel >= min_travel_m:
                out.append({"from": i, "to": j, "t_release": t_end, "t_receive": t_start, "travel_m": travel})
    return out


def find_rebounds(trace, within_s=2.0, max_cos=-0.3, min_speed_mps=0.3):
    """The ball, last touched by the learning team, bouncing back off an opponent: list of dicts
    ``by`` (team robot), ``off`` (opponent robot index in the world), ``t_touch`` (first decision of
    the opponent's contact), ``cos`` (cosine between the ball's velocity before and after it)."""
    runs, A, dt = touch_runs(trace["touch"]), trace["n_team"], trace["dt"]
    vel, T = trace["ball_vel"], len(trace["ball_vel"])
    out = []
    for (i, _, t_end), (o, t0, t1) in zip(runs, runs[1:]):
        if not (i < A <= o) or (t0 - t_end) * dt > within_s or t0 < 1 or t1 + 1 >= T:
            continue
        before, after = vel[t0 - 1], vel[t1 + 1]
        sb, sa = np.linalg.norm(before), np.linalg.norm(after)
        if sb < min_speed_mps or sa < min_speed_mps:
            continue
        cos = float(before @ after / (sb * sa))
        if cos < max_cos:
            out.append({"by": i, "off": o, "t_touch": t0, "cos": cos})
    return out


def find_collisions(trace):
    """Contacts between robots of the learning team: list of dicts ``robots`` (i, j) and ``t`` (first
    decision of each contact run)."""
    contact = np.asarray(trace["team_contact"], dtype=bool)
    A, out = trace["n_team"], []
    for i in range(A):
        for j in range(i + 1, A):
            c = contact[:, i, j]
            starts = np.flatnonzero(c & ~np.r_[False, c[:-1]])
            out += [{"robots": (i, j), "t": int(t)} for t in starts]
    return sorted(out, key=lambda e: e["t"])


def render_window(env, path, t_centre, before_s=3.0, after_s=3.0, title=None):
    """GIF of the recorded match ``env`` from ``before_s`` before decision ``t_centre`` to ``after_s`` after it
    (:meth:`sim.soccer.SoccerEnv.render` with a window; decision t ends at (t + 1) dt s of match time)."""
    t_s = (t_centre + 1) * env.dt
    return env.render(path, window=(t_s - before_s, t_s + after_s), title=title)


def event_window(name, hit, dt):
    """The decision a GIF of event ``name`` centres on and its span: ``(t, before_s, after_s)``. A pass runs
    from 1 s before the release to 2 s after the reception (centred on the reception); the others 3 s
    either side of the event's decision. ``hit`` is one detector's dict, ``dt`` s per decision."""
    if name == "pass":
        t = hit["t_receive"]
        return t, (t - hit["t_release"]) * dt + 1.0, 2.0
    return hit.get("t_touch", hit.get("t")), 3.0, 3.0
