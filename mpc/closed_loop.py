"""Reference closed loop for the centroid MPC: the plant is the MPC's own model.

Each control step (dt = the MPC's dt, 1/30 s by default) the controller sees
the true states, returns accelerations u (R, 3), and the plant advances them
with the same semi-implicit Euler step. There is no model mismatch, so this
loop tests the optimiser, not robustness; the pymunk centroid task replaces
``step`` by physics later (drive each control body with
``info["v_body_next"]``, the planned body-frame velocity at step 1).

    from mpc.closed_loop import spawn, run_closed_loop
    states, goal = spawn(4, seed=0)          # robots 5-15 m from the goal
    log = run_closed_loop(CentroidMPC(4), states, goal, duration_s=8.0)
"""

from __future__ import annotations

import numpy as np

from mpc.centroid_mpc import CentroidMPC
from mpc.condensed import body_velocity, pairwise_distances, step


def spawn(n_robots: int, seed: int, r_min: float = 5.0, r_max: float = 15.0, min_sep: float = 2.0,
          goal=(0.0, 0.0), cluster_radius: float | None = None):
    """A group of robots at rest, random yaw, to be brought to ``goal`` (2,) m.

    The group's centre is r_min..r_max m from the goal (uniform distance and angle); robots are
    spread uniformly in a disk of ``cluster_radius`` (default 1 + 0.6 R m) around it, every pair
    at least ``min_sep`` m apart (rejection sampling). So the centroid travels about r_min..r_max,
    as in the paper's Table (centroid travel 10.4 +- 1.9 m). Returns states (R, 6), goal (2,).
    """
    rng = np.random.default_rng(seed)
    goal = np.asarray(goal, float)
    rad = 1.0 + 0.6 * n_robots if cluster_radius is None else float(cluster_radius)
    r, a = rng.uniform(r_min, r_max), rng.uniform(-np.pi, np.pi)
    centre = goal + r * np.array([np.cos(a), np.sin(a)])
    pos = np.zeros((0, 2))
    for _ in range(100000):
        rr, aa = rad * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
        cand = centre + rr * np.array([np.cos(aa), np.sin(aa)])
        if len(pos) == 0 or np.min(np.linalg.norm(pos - cand, axis=1)) >= min_sep:
            pos = np.vstack([pos, cand])
            if len(pos) == n_robots:
                break
    else:
        raise ValueError(f"could not place {n_robots} robots {min_sep} m apart within {rad} m")
    states = np.zeros((n_robots, 6))
    states[:, :2] = pos
    states[:, 2] = rng.uniform(-np.pi, np.pi, n_robots)
    return states, goal


def run_closed_loop(ctrl: CentroidMPC, states, goal, duration_s: float = 8.0, settle_tol: float = 0.1,
                    progress: bool = False, plant=None) -> dict:
    """Run the MPC in closed loop, by default on the Euler plant.

    ``plant(states (R, 6), u (R, 3), info) -> next states (R, 6)`` replaces the plant, e.g. a
    pymunk world driven by ``info["v_body_next"]``, or a model with tracking lag and noise.

    Returns a log with arrays over control steps t = 0..T: ``states`` (T+1, R, 6), ``u`` (T, R, 3),
    ``centroid_error`` (T+1,) m, ``min_distance`` (T+1,) m (true states), ``body_velocity``
    (T+1, R, 3), ``solve_ms`` (T,) wall, ``solve_cpu_ms`` (T,) process CPU, ``iterations`` (T,), ``status`` (list of T str),
    ``max_violation`` (T,), and scalars ``settling_time_s`` (first time after which the centroid
    error stays <= settle_tol; nan if never), ``tracking_error`` (mean error over the last second, m),
    ``centroid_travel`` (m).
    """
    ctrl.reset()
    x = np.asarray(states, float).copy()
    n = int(round(duration_s / ctrl.dt))
    xs, us, ms, cpu, its, stat, viol = [x], [], [], [], [], [], []
    for t in range(n):
        u, info = ctrl.solve(x, goal)
        x = step(x, u, ctrl.dt) if plant is None else np.asarray(plant(x, u, info), float)
        xs.append(x)
        us.append(u)
        ms.append(info["solve_ms"])
        cpu.append(info["solve_cpu_ms"])
        its.append(info["iterations"])
        stat.append(info["status"])
        viol.append(info["max_violation"])
        if progress and t % 30 == 0:
            eta = np.mean(ms) * (n - t) / 1e3
            print(f"  step {t}/{n}  err {np.linalg.norm(x[:, :2].mean(0) - goal):.3f} m  "
                  f"{info['solve_ms']:.1f} ms  ETA {eta:.0f} s", flush=True)
    xs = np.stack(xs)
    c = xs[:, :, :2].mean(1)
    err = np.linalg.norm(c - np.asarray(goal), axis=1)
    outside = np.nonzero(err > settle_tol)[0]
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(err) - 1:
        settle = np.nan
    else:
        settle = (outside[-1] + 1) * ctrl.dt
    last = max(1, int(round(1.0 / ctrl.dt)))
    mind = pairwise_distances(xs[:, :, :2]).min(1) if ctrl.R > 1 else np.full(len(xs), np.inf)
    return dict(states=xs, u=np.stack(us), centroid_error=err, min_distance=mind,
                body_velocity=body_velocity(xs), solve_ms=np.array(ms), solve_cpu_ms=np.array(cpu), iterations=np.array(its),
                status=stat, max_violation=np.array(viol), settling_time_s=float(settle),
                tracking_error=float(err[-last:].mean()),
                centroid_travel=float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1))))
