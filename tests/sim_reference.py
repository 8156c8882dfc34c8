"""Reference implementations the batched simulation code must match bit for bit.

The per-world / per-env code that :func:`sim.world.step_worlds`,
:func:`sim.geodesic.distances`, :func:`sim.navigation.greedy_matching` and
:func:`sim.navigation.observe_batch` (for a lone env's observation too)
replaced, kept verbatim (only turned into functions) as their executable
specification. Used by ``tests/test_sim_world.py``, ``tests/test_sim_navigation.py``
and, for the old-versus-new timing, ``benchmarks/bench_sim.py``.
"""

from __future__ import annotations

import numpy as np
import pymunk.batch as pb

from sim.navigation import neighbor_features, others_index
from sim.pymunk_calls import ARBITER, STATE, VELOCITY
from sim.world import CMD_HIGH, CMD_LOW, write_in_body_frames

try:                                            # what the old World.step called (its speed, for the benchmark)
    from pymunk._chipmunk import lib as _cp
except ImportError:                             # pragma: no cover
    _cp = None


def reference_step(w, n=1):
    """``World.step(n)`` as it was: one world, every physics step its own NumPy calls."""
    if not w._finalized:
        raise ValueError("call finalize() before step()")
    rows, R = w._ctrl_rows, len(w.robots)
    if R and w._targets is not None:
        _position_control(w)
    cmd = w._cmd
    vx, vy, wz = cmd[:, 0].copy(), cmd[:, 1].copy(), cmd[:, 2].copy()   # held for the n steps
    rec = w.__dict__.setdefault("_reference_rec", np.empty((w._n_bodies, 3)))
    dwz = w.dt * wz
    space = w.space
    for _ in range(int(n)):
        if R:
            yaw = w._state[w._robot_rows, 0] + dwz
            c, s = np.cos(yaw), np.sin(yaw)
            rec[:] = w._state[:, 3:6]
            rec[rows, 0] = c * vx - s * vy
            rec[rows, 1] = s * vx + c * vy
            rec[rows, 2] = wz
            w._setbuf.set_float_buf(rec.ravel())
            pb.set_space_bodies(space, VELOCITY, w._setbuf)
        if _cp is None or space.threaded or space._add_later or space._remove_later \
                or space._post_step_callbacks or space._bodies_to_check:
            space.step(w.dt)
        else:
            _cp.cpSpaceStep(space._space, w.dt)
        w.time += w.dt
        w._getbuf.clear()
        pb.get_space_bodies(w.space, STATE, w._getbuf)
        w._state = np.frombuffer(w._getbuf.float_buf(), dtype=np.float64).reshape(w._n_bodies, 6).copy()
        _record_contacts(w)
    w._derive_state()


def _position_control(w):
    kp, kp_yaw, turn = w._gains
    c, s = np.cos(w.robot_yaw), np.sin(w.robot_yaw)
    dx, dy = w._targets[:, 0] - w.robot_pos[:, 0], w._targets[:, 1] - w.robot_pos[:, 1]
    ex, ey = c * dx + s * dy, c * dy - s * dx
    vx, vy = kp * ex, kp * ey
    scale = np.minimum(np.minimum(CMD_HIGH[0] / (np.abs(vx) + 1e-12),
                                  CMD_HIGH[1] / (np.abs(vy) + 1e-12)), 1.0)
    wz = np.clip(kp_yaw * np.arctan2(ey, ex), CMD_LOW[2], CMD_HIGH[2])
    wz[ex * ex + ey * ey <= turn * turn] = 0.0
    cmd = w._cmd
    cmd[:, 0], cmd[:, 1], cmd[:, 2] = vx * scale, vy * scale, wz
    return cmd


def _record_contacts(w):
    w._arbbuf.clear()
    pb.get_space_arbiters(w.space, ARBITER, w._arbbuf)
    ints = memoryview(w._arbbuf.int_buf()).cast("P")
    for k in range(0, len(ints), 3):
        if ints[k + 2] == 0:
            continue
        (ka, ia), (kb, ib) = w._kind.get(ints[k], ("?", 0)), w._kind.get(ints[k + 1], ("?", 0))
        if kb == "robot":
            (ka, ia), (kb, ib) = (kb, ib), (ka, ia)
        if ka != "robot":
            continue
        if kb == "wall":
            w.contact_robot_wall[ia] = True
        elif kb == "robot":
            w.contact_robot_robot[ia, ib] = w.contact_robot_robot[ib, ia] = True
        elif kb == "box":
            w.contact_robot_box[ia, ib] = True
        elif kb == "ball":
            w.contact_robot_ball[ia] = True


def reference_distance(field, points):
    """``GeodesicField.distance`` as it was: one field, (N, 2) points -> (N, P) m."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    nx, ny = field.shape
    u = np.clip((pts[:, 0] - field.x0) / field.cell - 0.5, 0.0, nx - 1.0)
    v = np.clip((pts[:, 1] - field.y0) / field.cell - 0.5, 0.0, ny - 1.0)
    i0 = np.minimum(u.astype(np.intp), nx - 2) if nx > 1 else np.zeros(len(u), np.intp)
    j0 = np.minimum(v.astype(np.intp), ny - 2) if ny > 1 else np.zeros(len(v), np.intp)
    fu, fv = (u - i0)[None], (v - j0)[None]
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    F = field._filled
    corners = ((F[:, i0, j0], (1 - fu) * (1 - fv)), (F[:, i1, j0], fu * (1 - fv)),
               (F[:, i0, j1], (1 - fu) * fv), (F[:, i1, j1], fu * fv))
    if not field._any_unreachable:
        d = sum(w * f for f, w in corners)
    else:
        num = sum(np.where(np.isnan(f), 0.0, w * f) for f, w in corners)
        den = sum(np.where(np.isnan(f), 0.0, w + 0.0 * f) for f, w in corners)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    d = d.T
    if np.isnan(d).any():
        euclid = np.hypot(*(pts[:, None, :] - field.targets[None, :, :]).transpose(2, 0, 1))
        d = np.where(np.isnan(d), 1e3 + euclid, d)
    return d


def reference_greedy_matching(dist, robot_live, goal_open):
    """``greedy_matching`` as it was: env by env, one pair per argmin."""
    E, R, G = dist.shape
    out = np.full((E, R), -1, dtype=np.intp)
    for e in range(E):
        D = np.where(robot_live[e][:, None] & goal_open[e][None, :], dist[e], np.inf)
        if not np.isfinite(D).any():
            continue
        Dm = D.copy()
        for _ in range(min(int(robot_live[e].sum()), int(goal_open[e].sum()))):
            r, g = np.unravel_index(np.argmin(Dm), Dm.shape)
            out[e, r] = g
            Dm[r, :], Dm[:, g] = np.inf, np.inf
        for r in np.flatnonzero((out[e] < 0) & robot_live[e]):
            out[e, r] = int(np.argmin(D[r]))
    return out


def reference_observation(env):
    """``NavigationEnv._obs`` as it was: one env's own observation dict, its own world's local map."""
    w, A, G = env.world, env.n_agents, env.n_goals
    p, yaw, v = w.robot_pos, w.robot_yaw, w.robot_vel
    c, s = np.cos(yaw), np.sin(yaw)

    def to_body(out, vec):
        write_in_body_frames(out, vec, c, s)

    local = np.empty((A, env.local_dim))
    to_body(local[:, 0:2], v)
    local[:, 2] = w.robot_omega
    to_body(local[:, 3:5], env.short_goal_w - p)
    local[:, 5] = 1.0 - env.steps / env.max_steps
    if env.n_map:
        local[:, 6:] = w.local_map(env.map_stride).reshape(A, -1)
    states = env.robot_states()                                 # (A, 7 + 2H) world frame
    nb, nb_mask = neighbor_features(states, states[others_index(A)], env.H, env.comm_radius)
    gl = np.empty((A, G, 6))
    to_body(gl[..., 0:2], env.goals[None, :, :] - p[:, None, :])
    dist = np.hypot(gl[..., 0], gl[..., 1])
    gl[..., 2] = dist
    gl[..., 3:5] = gl[..., 0:2] / np.maximum(dist, 1e-9)[..., None]
    gl[..., 5] = env.reached[None, :]
    return {"local": local, "neighbors": nb, "neighbors_mask": nb_mask,
            "goals": gl, "goals_mask": np.ones((A, G), dtype=bool)}
