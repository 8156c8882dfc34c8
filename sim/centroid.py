"""Centroid control (paper §IV-D, docs/translation.md "Centroid control"): bring the team's centroid to a goal.

R cuboids -- the navigation robot (0.8 m x 0.5 m, 50 kg, force-limited
control-body tracking, :mod:`sim.world`) -- must move so that the *centroid*
of their centres reaches a goal point and stays there, while every pair of
robot centres stays at least ``min_distance`` = 1.6 m apart (the MPC's
``2 rho``). This is the task on which the paper compares its RL policy with a
centralized MPC (:mod:`multientity.mpc_driver` drives the same bodies
with :class:`mpc.CentroidMPC`; ``sim`` itself imports nothing of ``mpc``).

Spawn. The goal is the world origin (every observation is relative, so its
place does not matter). The robots are placed at random in a disk of radius
``cluster_radius`` (default ``1 + 0.6 R`` m) with every pair at least
``spawn_separation`` (2 m) apart, then the group is shifted so that its
centroid lies exactly ``r ~ U(spawn_distance)`` = 5-15 m from the goal in a
uniform direction. (The paper's robots are "spawned 5-15 m from the goal";
its table's centroid travel of about 10 m for both 4 and 10 robots says the
*group* starts that far away, not each robot independently.) Headings are
uniform in [-pi, pi); the robots start at rest.

Action, per robot: body-frame velocity ``(vx, vy, yaw_rate)`` in
``[-2, 2] x [-1, 1] x [-1.5, 1.5]`` (m/s, m/s, rad/s); out-of-range values
are clipped, a wrong shape or a non-finite value is a ValueError. The command
is held for 5 physics steps of 0.02 s (a decision every 0.1 s, 10 Hz) and
tracked by the world's control bodies -- the same low-level loop for the RL
policy, the scripted controller and the MPC.

Observation (ego body frame: x forward, y left; m, m/s, rad/s):

- ``local (A, 10)``: own body velocity (2), own yaw rate (1), goal minus team
  centroid (2), team centroid minus own position (2) (the robot's place in
  the formation), team centroid velocity (2), fraction of the time limit left
  (1). Every robot knows the team centroid: the paper shares all states
  through the hub.
- ``neighbors (A, A-1, 6)`` (others in index order, ego left out): relative
  position (2), relative heading (cos, sin) (2), relative velocity
  ``R_i^T (v_j - v_i)`` (2) -- navigation's neighbour features without the
  history and the short goal (this task has no position targets). With
  ``comm_radius`` set, farther neighbours are masked and zeroed.

Reward: the paper gives no table for this task; this is ours. Team reward,
the same for every robot (but see ``collision_credit`` below), per decision
(``dt = 0.1`` s), each term already times its scale in ``info["reward_terms"]``
(scales in :data:`DEFAULT_SCALES`):

- ``progress`` [1 per m]: ``d_before - d_after``, the decrease of the
  centroid's distance ``d`` to the goal (potential-based: an episode sums to
  ``d_0 - d_end``; it teaches at any distance, unlike ``exp(-d^2)`` at 15 m),
- ``tracking`` [2]: ``dt * exp(-(d / tracking_sigma)^2)``, ``tracking_sigma``
  = 0.25 m: rewards holding the centroid on the goal (0.85 at 0.1 m),
- ``termination`` [10]: +1 on the last decision of a successful episode,
- ``collision`` [-5]: ``dt *`` fraction of robots that came closer than
  ``min_distance + collision_margin`` to another robot at any physics step of
  the decision (``collision_margin`` = 0 m by default; a margin makes the
  penalty start before the constraint is broken, as the MPC plans with a
  larger distance than it is judged by; success and the metrics still use
  ``min_distance``). With ``collision_shape="ramp"`` a robot's share grows
  linearly as it closes in instead of jumping: it counts
  ``clip((min_distance + collision_margin - d) / collision_margin, 0, 1)``
  of a robot, ``d`` its smallest distance to another robot over the
  decision's physics steps (0 at the margin's edge, 1 at ``min_distance``
  and below; needs a margin > 0; the shipped policy trained with a 0.4 m
  ramp). With ``collision_credit="own"`` this term is not shared: robot i
  pays ``scale * dt`` (times its ramp share) for a decision in which *it*
  came too close, and
  ``info["reward_terms"]["collision"]`` is the mean over robots, which equals
  the team form's value -- the team total is unchanged, only who pays
  differs (the paper's navigation reward table charges the robot that
  collides),
- ``action`` [-0.01]: ``dt *`` mean over robots of ``|a / a_max|^2``
  (normalised command, squared): a small effort penalty.

Episode end and success. An episode runs to ``time_limit_s`` (45 s,
*truncated*) -- the centroid must *stay* on the goal, so reaching it does
not end the episode -- unless ``settle_hold_s`` is set: then it ends
(*terminated*) as soon as the centroid has been within ``success_radius``
(0.1 m) for ``settle_hold_s`` seconds without any collision. With
``terminate_on_collision`` a decision with a pair closer than
``min_distance`` ends it (terminated, failure). ``success``: the centroid is
within 0.1 m of the goal at the end and no pair ever came closer than
``min_distance`` (``info["success"]`` during the episode: the same test now).

Metrics (``info`` every step, ``episode_metrics()`` for the batch): ``success``,
``tracking_error_m`` (mean centroid error over the last ``tracking_window_s``
= 1 s of the episode: the paper's "final tracking error"), ``settling_time_s``
(first decision time after which the centroid error stays <= 0.1 m to the end
of the episode; 0 if always inside, nan if outside at the end),
``centroid_travel_m`` (path length of the centroid, summed over physics steps),
``min_distance_m`` (smallest centre distance of any pair over all physics
steps; inf for one robot), ``collisions`` (decisions with a pair closer than
``min_distance``), ``contacts`` (decisions with a physical robot-robot
contact), ``initial_error_m``, ``final_error_m``, ``n_robots``, ``time_s``.
``info`` also has ``reward_terms``, ``centroid_error_m`` (now), ``too_close (A,)``
and ``step_min_distance_m`` (smallest pair distance over this decision's physics steps).
"""

from __future__ import annotations

import numpy as np

from .frames import write_in_body_frames
from .navigation import _checked_actions, _comm_radius, _count_range
from .navigation_obs import others_index
from .render import draw, save_gif
from .world import CMD_HIGH, CMD_LOW, World

DEFAULT_SCALES = {"progress": 1.0, "tracking": 2.0, "termination": 10.0, "collision": -5.0,
                  "action": -0.01}
COLLISION_CREDITS = ("team", "own")                     # who pays the collision term (see the module docstring)
COLLISION_SHAPES = ("step", "ramp")                     # how a robot's collision share depends on its distance


def spawn(rng, n_robots, spawn_distance=(5.0, 15.0), separation=2.0, cluster_radius=None, goal=(0.0, 0.0)):
    """Random start: robot positions (R, 2) m and yaws (R,) rad, world frame.

    Positions are rejection-sampled in a disk of ``cluster_radius`` (default
    ``1 + 0.6 R`` m) with pairwise distances >= ``separation`` m, then shifted
    so the centroid is exactly ``U(spawn_distance)`` m from ``goal`` (uniform
    direction). ValueError if the disk cannot hold them.
    """
    R = int(n_robots)
    rad = 1.0 + 0.6 * R if cluster_radius is None else float(cluster_radius)
    r, a = rng.uniform(*spawn_distance), rng.uniform(-np.pi, np.pi)
    centre = np.asarray(goal, dtype=np.float64) + r * np.array([np.cos(a), np.sin(a)])
    for _ in range(20):                                 # restarts of the whole placement
        pos = np.empty((0, 2))
        for _ in range(100 * R):
            rr, aa = rad * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
            cand = np.array([rr * np.cos(aa), rr * np.sin(aa)])
            if len(pos) == 0 or np.min(np.sum((pos - cand) ** 2, 1)) >= separation ** 2:
                pos = np.vstack([pos, cand])
                if len(pos) == R:
                    yaw = rng.uniform(-np.pi, np.pi, R)
                    return pos - pos.mean(0) + centre, yaw
    raise ValueError(f"cluster_radius={rad} m cannot hold {R} robots {separation} m apart")


def pair_sq_distances(pos):
    """Squared centre distances (R, R) m^2 with +inf on the diagonal; pos (R, 2) m."""
    d = pos[:, None, :] - pos[None, :, :]
    dd = (d * d).sum(-1)
    dd[np.diag_indices(len(pos))] = np.inf
    return dd


def reward_terms(d_before, d_after, too_close, actions, success, dt=0.1, scales=None, tracking_sigma=0.25):
    """Team reward terms of one decision, already multiplied by their scales.

    d_before, d_after: centroid-goal distance (m) before/after the decision;
    too_close (R,): each robot's share of the collision term -- bool (step form: it came within
    min_distance + collision_margin m of another robot) or float in [0, 1] (ramp form);
    actions (R, 3) the body-frame commands after clipping; success: bool, True
    only on the last decision of a successful episode. Returns dict term -> float.
    """
    sc = DEFAULT_SCALES if not scales else dict(DEFAULT_SCALES, **scales)
    R = len(actions)
    a = actions / CMD_HIGH
    return {"progress": sc["progress"] * float(d_before - d_after),
            "tracking": sc["tracking"] * dt * float(np.exp(-(d_after / tracking_sigma) ** 2)),
            "termination": sc["termination"] * float(success),
            "collision": sc["collision"] * dt * float(np.sum(too_close)) / R,
            "action": sc["action"] * dt * float((a * a).sum()) / R}


class CentroidEnv:
    """The centroid-control task; see the module docstring for spaces, reward and metrics.

    Options: ``n_robots`` int or inclusive (min, max) drawn per episode (1-6 by
    default, up to 16 allowed for evaluation), ``spawn_distance`` (min, max) m
    of the centroid from the goal, ``spawn_separation`` m (>= ``min_distance``),
    ``cluster_radius`` m (None: 1 + 0.6 R), ``min_distance`` m (1.6),
    ``success_radius`` m (0.1), ``time_limit_s`` (45), ``settle_hold_s`` (None:
    run to the time limit), ``tracking_window_s`` (1.0), ``terminate_on_collision``,
    ``collision_margin`` m (0: how far beyond ``min_distance`` the collision
    penalty starts), ``collision_credit`` ("team": the collision cost shared
    by all robots, as shipped; "own": each robot pays for its own close
    approaches), ``collision_shape`` ("step", the default: a robot inside the
    margin counts fully; "ramp": its share grows linearly from 0 at the
    margin's edge to 1 at ``min_distance``; needs ``collision_margin`` > 0),
    ``comm_radius`` m (None = all neighbours), ``reward_scales`` dict,
    ``tracking_sigma`` m, ``record`` (keep snapshots for :meth:`render`).
    """

    task = "centroid"
    decimation = 5                                   # physics steps per decision

    def __init__(self, n_robots=(1, 6), seed=None, spawn_distance=(5.0, 15.0), spawn_separation=2.0,
                 cluster_radius=None, min_distance=1.6, success_radius=0.1, time_limit_s=45.0,
                 settle_hold_s=None, tracking_window_s=1.0, terminate_on_collision=False,
                 collision_margin=0.0, collision_credit="team", collision_shape="step", comm_radius=None,
                 reward_scales=None, tracking_sigma=0.25, record=True):
        self.robot_range = _count_range("n_robots", n_robots, 1, 16)
        try:
            lo, hi = float(spawn_distance[0]), float(spawn_distance[1])
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"spawn_distance must be a (min, max) pair in m, got {spawn_distance!r}") from None
        if not 0.0 <= lo <= hi:
            raise ValueError(f"spawn_distance must satisfy 0 <= min <= max, got {spawn_distance!r}")
        for name, v in (("min_distance", min_distance), ("success_radius", success_radius),
                        ("time_limit_s", time_limit_s), ("tracking_window_s", tracking_window_s),
                        ("tracking_sigma", tracking_sigma)):
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(collision_margin, (int, float, np.floating, np.integer))
                and np.isfinite(collision_margin) and collision_margin >= 0):
            raise ValueError(f"collision_margin must be a finite number >= 0 (m), got {collision_margin!r}")
        if collision_credit not in COLLISION_CREDITS:
            raise ValueError(f"collision_credit must be one of {COLLISION_CREDITS}, got {collision_credit!r}")
        if collision_shape not in COLLISION_SHAPES:
            raise ValueError(f"collision_shape must be one of {COLLISION_SHAPES}, got {collision_shape!r}")
        if collision_shape == "ramp" and not collision_margin > 0:
            raise ValueError("collision_shape='ramp' needs collision_margin > 0 (m): the ramp's width")
        if not float(spawn_separation) >= float(min_distance):
            raise ValueError(f"spawn_separation must be >= min_distance={min_distance}, got {spawn_separation!r}")
        if settle_hold_s is not None and not float(settle_hold_s) > 0:
            raise ValueError(f"settle_hold_s must be None or > 0, got {settle_hold_s!r}")
        if cluster_radius is not None and not float(cluster_radius) > 0:
            raise ValueError(f"cluster_radius must be None or > 0, got {cluster_radius!r}")
        unknown = set(reward_scales or {}) - set(DEFAULT_SCALES)
        if unknown:
            raise ValueError(f"reward_scales: unknown terms {sorted(unknown)}; known: {list(DEFAULT_SCALES)}")
        self.spawn_distance, self.spawn_separation = (lo, hi), float(spawn_separation)
        self.cluster_radius = None if cluster_radius is None else float(cluster_radius)
        self.min_distance, self.success_radius = float(min_distance), float(success_radius)
        self.time_limit_s = float(time_limit_s)
        self.settle_hold_s = None if settle_hold_s is None else float(settle_hold_s)
        self.tracking_window_s, self.terminate_on_collision = float(tracking_window_s), bool(terminate_on_collision)
        self.collision_margin, self.collision_credit = float(collision_margin), collision_credit
        self.collision_shape = collision_shape
        self.comm_radius = _comm_radius(comm_radius)
        self.scales = dict(DEFAULT_SCALES, **(reward_scales or {}))
        self.tracking_sigma, self.record = float(tracking_sigma), bool(record)
        self.dt = 0.02 * self.decimation
        self.max_steps = int(round(self.time_limit_s / self.dt))
        self.hold_steps = None if self.settle_hold_s is None else max(1, int(round(self.settle_hold_s / self.dt)))
        self.window_steps = max(1, int(round(self.tracking_window_s / self.dt)))
        self.max_agents = self.robot_range[1]
        self.local_dim = 10
        self.entity_dims = {"neighbors": 6}
        self.action_dim = 3
        self.action_low, self.action_high = CMD_LOW.copy(), CMD_HIGH.copy()
        self._rng = np.random.default_rng(seed)
        self.world = None

    # ---- episode ---------------------------------------------------------------
    def reset(self, seed=None):
        """Start an episode (a fresh World); ``seed`` re-seeds the episode stream. Returns obs."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = np.random.default_rng(self._rng.integers(2 ** 63))
        R = int(rng.integers(self.robot_range[0], self.robot_range[1] + 1))
        pos, yaw = spawn(rng, R, self.spawn_distance, self.spawn_separation, self.cluster_radius)
        return self._start(pos, yaw, np.zeros(2))

    def reset_to(self, robot_pos, robot_yaw, goal):
        """Start an episode in a constructed situation (tests, notebooks). Returns obs.

        robot_pos (R, 2) m, robot_yaw (R,) rad, goal (2,) m, world frame; robots
        start at rest. R may lie outside ``n_robots`` (not the observation layout).
        """
        p = np.asarray(robot_pos, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 1 or not np.all(np.isfinite(p)):
            raise ValueError(f"robot_pos must be finite with shape (R >= 1, 2), got {p.shape}")
        yaw = np.asarray(robot_yaw, dtype=np.float64)
        if yaw.shape != (len(p),) or not np.all(np.isfinite(yaw)):
            raise ValueError(f"robot_yaw must be finite with shape ({len(p)},), got {yaw.shape}")
        g = np.asarray(goal, dtype=np.float64)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(f"goal must be finite with shape (2,), got {g.shape}")
        return self._start(p, yaw, g)

    def _start(self, pos, yaw, goal):
        w = World()
        for p, th in zip(pos, yaw):
            w.add_robot(p[0], p[1], th)
        self.world = w.finalize()
        R = len(pos)
        self.n_agents, self.goal = R, goal.copy()
        self._others = others_index(R)
        self.steps, self.ep_return, self.done = 0, 0.0, False
        c = w.robot_pos.mean(0)
        self.centroid = c.copy()
        self.errors = [float(np.hypot(*(c - goal)))]          # centroid error at decisions t = 0, 0.1, ...
        self.centroid_travel = 0.0
        self.min_dist = float(np.sqrt(pair_sq_distances(w.robot_pos).min())) if R > 1 else np.inf
        self.collisions, self.contacts, self.hold = 0, 0, 0
        self._snaps = [w.snapshot()] if self.record else []
        return self._obs()

    def check_actions(self, actions):
        """Validate an (A, 3) action array; returns it as float64 (ValueError otherwise)."""
        return _checked_actions(actions, self.n_agents, 3)

    def step(self, actions):
        """actions (A, 3) body-frame velocity commands -> obs, reward (A,), terminated (A,), truncated (A,), info."""
        if self.world is None or self.done:
            raise ValueError("episode not started or already ended: call reset()")
        a = np.clip(self.check_actions(actions), self.action_low, self.action_high)
        w, R = self.world, self.n_agents
        w.set_velocity_commands(a)
        w.clear_contacts()
        d_before = self.errors[-1]
        too_close = np.zeros(R, dtype=bool)
        near2 = np.full(R, np.inf)                      # each robot's smallest squared distance to another, m^2
        c_prev, lim2, dmin = self.centroid, self.min_distance ** 2, np.inf
        for _ in range(self.decimation):                # physics steps one by one: distances at 50 Hz
            w.step(1)
            c = w.robot_pos.mean(0)
            self.centroid_travel += float(np.hypot(*(c - c_prev)))
            c_prev = c
            if R > 1:
                dd = pair_sq_distances(w.robot_pos)
                too_close |= (dd < lim2).any(1)
                near2 = np.minimum(near2, dd.min(1))
                dmin = min(dmin, float(dd.min()))
        dmin = float(np.sqrt(dmin))
        self.min_dist = min(self.min_dist, dmin)
        edge = self.min_distance + self.collision_margin
        if self.collision_shape == "ramp":              # each robot's share of the collision term, in [0, 1]
            penalised = np.clip((edge - np.sqrt(near2)) / self.collision_margin, 0.0, 1.0)
        else:                                           # closer than min_distance + collision_margin
            penalised = near2 < edge ** 2
        self.centroid = c_prev
        self.steps += 1
        d = float(np.hypot(*(c_prev - self.goal)))
        self.errors.append(d)
        collided = bool(too_close.any())
        self.collisions += int(collided)
        self.contacts += int(w.contact_robot_robot.any())
        inside = d <= self.success_radius
        self.hold = self.hold + 1 if inside else 0
        clean = self.collisions == 0
        failed = self.terminate_on_collision and collided
        settled = self.hold_steps is not None and clean and self.hold >= self.hold_steps
        terminated = failed or settled
        truncated = (not terminated) and self.steps >= self.max_steps
        self.done = terminated or truncated
        success = inside and clean
        terms = reward_terms(d_before, d, penalised, a, success and self.done, self.dt, self.scales,
                             self.tracking_sigma)
        r = float(sum(terms.values()))
        self.ep_return += r                             # the mean over robots for either credit
        rewards = np.full(R, r)
        if self.collision_credit == "own":              # the shared term out, each robot's own in
            rewards += self.scales["collision"] * self.dt * penalised - terms["collision"]
        if self.record:
            self._snaps.append(w.snapshot())
        info = dict(self.episode_metrics(), reward_terms=terms, centroid_error_m=d, too_close=too_close,
                    step_min_distance_m=dmin)
        return (self._obs(), rewards, np.full(R, terminated), np.full(R, truncated), info)

    def episode_metrics(self):
        """Metrics of the episode so far (for ``info["episodes"]`` of the batch); see the module docstring."""
        e = np.asarray(self.errors)
        outside = np.nonzero(e > self.success_radius)[0]
        if len(outside) == 0:
            settle = 0.0
        elif outside[-1] == len(e) - 1:
            settle = float("nan")
        else:
            settle = (outside[-1] + 1) * self.dt
        return {"return": self.ep_return, "length": self.steps,
                "success": bool(e[-1] <= self.success_radius and self.collisions == 0),
                "tracking_error_m": float(e[-self.window_steps:].mean()), "settling_time_s": float(settle),
                "centroid_travel_m": self.centroid_travel, "min_distance_m": self.min_dist,
                "collisions": self.collisions, "contacts": self.contacts, "initial_error_m": float(e[0]),
                "final_error_m": float(e[-1]), "n_robots": self.n_agents, "time_s": self.steps * self.dt}

    # ---- observation -----------------------------------------------------------
    def _obs(self):
        w, A = self.world, self.n_agents
        p, yaw, v = w.robot_pos, w.robot_yaw, w.robot_vel
        c, s = np.cos(yaw), np.sin(yaw)

        def to_body(out, vec):
            write_in_body_frames(out, vec, c, s)

        cen = p.mean(0)
        local = np.empty((A, self.local_dim))
        to_body(local[:, 0:2], v)
        local[:, 2] = w.robot_omega
        to_body(local[:, 3:5], np.broadcast_to(self.goal - cen, (A, 2)))
        to_body(local[:, 5:7], cen[None, :] - p)
        to_body(local[:, 7:9], np.broadcast_to(v.mean(0), (A, 2)))
        local[:, 9] = 1.0 - self.steps / self.max_steps
        nb = np.empty((A, A - 1, 6))
        nb_mask = np.ones((A, A - 1), dtype=bool)
        if A > 1:
            o = self._others
            rel = p[o] - p[:, None, :]
            to_body(nb[..., 0:2], rel)
            dyaw = yaw[o] - yaw[:, None]
            nb[..., 2], nb[..., 3] = np.cos(dyaw), np.sin(dyaw)
            to_body(nb[..., 4:6], v[o] - v[:, None, :])
            if self.comm_radius is not None:
                nb_mask = np.hypot(rel[..., 0], rel[..., 1]) <= self.comm_radius
                nb[~nb_mask] = 0.0
        return {"local": local, "neighbors": nb, "neighbors_mask": nb_mask}

    # ---- rendering ---------------------------------------------------------------
    def render(self, path=None):
        """GIF of the recorded episode at ``path`` (returns the path), or a figure of now when None.

        The goal is drawn as a disk (the world's goal marker), the centroid trail in red.
        """
        if self.world is None:
            raise ValueError("call reset() before render()")
        if path is not None:
            if not self._snaps:
                raise ValueError("nothing recorded: create the env with record=True")
            return save_gif(self.world, self._snaps, path, self.goal[None, :], None,
                            fps=int(round(1 / self.dt)), title="centroid", marks="centroid")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 6))
        draw(self.world, ax, goals=self.goal[None, :])
        if self._snaps:
            trail = np.stack([sn["robot_pos"].mean(0) for sn in self._snaps])
            ax.plot(trail[:, 0], trail[:, 1], color="red", lw=1)
        ax.plot(*self.centroid, "o", color="red", ms=4)
        ax.set_title(f"centroid: t = {self.steps * self.dt:.1f} s, error {self.errors[-1]:.3f} m")
        return fig
