"""Box packing (paper §III-D, Tables "Rewards" and "Robot Observation"): push every box into the site.

1-4 robots must push 1-4 boxes (0.5 m squares, 5 kg, ground friction 0.5,
:meth:`sim.world.World.add_box`) into the packing site, a 1.5 m-radius disk at
the world origin. A box is *in the site* while its centre is at most
``site_radius`` from the origin; the episode succeeds (``terminated``) as soon
as every box is in, and is truncated at ``time_limit_s`` (45 s) otherwise.

Spawn. Robots and boxes are placed in uniformly random directions at
distances drawn uniformly from ``robot_distance`` (2-10 m) and
``box_distance`` (1.5-10 m) from the site's centre, every box strictly
outside the site, with uniform headings and no two bodies overlapping (their
bounding circles at least :data:`SPAWN_GAP` apart). With ``curriculum=True``
the upper bounds of both ranges are the level's ``2 + level`` m (level 0-8,
so 2-10 m): a success raises the level by one (1 m), anything else lowers it
by one, per environment; ``level`` is in ``info`` and survives a resume
(``VecEnv.progress_state``).

Action, per robot: body-frame velocity ``(vx, vy, yaw_rate)`` in
``[-2, 2] x [-1, 1] x [-1.5, 1.5]`` (m/s, m/s, rad/s), as in
:mod:`sim.centroid`: clipped, held for 5 physics steps (a 0.1 s decision).

Observation (ego body frame: x forward, y left; m, m/s, rad/s; ``H`` =
``history_steps`` = 3 positions ``history_stride`` = 5 decisions apart):

- ``local (A, 9 + map)``: own body velocity (2), yaw rate (1), last command
  ``(vx, vy, yaw_rate)`` after clipping (3), the site's centre in the body
  frame (2), fraction of the time limit left (1), then the flattened local
  occupancy map of :func:`sim.world.local_maps` (``local_map``: ``"none"``
  the default -- the packing floor has no walls, so the map is all zeros --
  or ``"coarse"`` 150 / ``"full"`` 551 points as in navigation).
- ``neighbors (A, A-1, 8 + 2H)``: :func:`sim.navigation.neighbor_features` of
  :func:`sim.navigation.robot_states`, whose short-goal slot here carries the
  neighbour's *velocity command* as the point it leads to: its position plus
  its last linear command rotated into the world frame, times 1 s.
- ``boxes (A, B, 5 + 2H)``: relative position (2), the box's positions ``k *
  history_stride`` decisions ago relative to the ego's current pose (2H), the
  box-to-site vector (2), in-site flag (1). A packed box stays an entity
  (mask True) with its flag set.

Reward: team reward (:func:`sim.packing_reward.reward_terms_batch`; each term times its scale in
``info["reward_terms"]``, scales :data:`DEFAULT_SCALES`, per-decision terms
times ``dt`` = 0.1 s). ``reward_form="paper"``, the table as written:

- ``termination`` [5]: +1 on success (not times dt),
- ``progress`` [0.25]: ``N_in / N``, the fraction of boxes in the site,
- ``box_velocity`` [0.1]: sum over boxes of ``v_box . u``, ``u`` the unit vector
  from the box to the site's centre (m/s),
- ``box_position`` [0.5]: sum over boxes of ``exp(-d^2)``, ``d`` (m) from the
  box to the site's centre,
- ``neighbor`` [-1]: fraction of robots with another robot centre closer than 1 m.

``progress`` and ``box_position`` pay every decision while boxes sit in or near
the site and stop when the episode succeeds: keeping three of four boxes on
the centre and the last 1.6 m out earns about 0.16 per decision, more
discounted return than packing it whenever more than about 4 s remain (the test
``test_finishing_beats_lingering_for_any_time_left_only_without_the_loophole``).
``reward_form="offset"`` subtracts each per-decision term's maximum (same
slopes, every term <= 0): ``progress`` ``N_in / N - 1``, ``box_position``
``sum (exp(-d^2) - 1)``, ``box_velocity`` ``sum (min(v . u, v_max) - v_max)`` with
``v_max`` = :data:`BOX_SPEED_MAX` = 2 m/s (the robots' top speed; faster is not
paid more); ``neighbor`` is already <= 0. Then, with time-outs terminal,
finishing beats lingering for any time left.

Added shaping (``shaping=True``, the default; not in the paper, set
``shaping=False`` for the paper's reward only), because ``exp(-d^2)`` is zero
10 m out and nothing pays a robot for walking to a box:

- ``shaping_approach`` [1 per m]: ``Phi(s') - Phi(s)`` with ``Phi = -mean over
  robots of the distance to the nearest box outside the site`` (the set of
  boxes outside the site taken before the decision, for both states),
- ``shaping_box`` [1 per m]: ``Phi(s') - Phi(s)`` with ``Phi = -sum over boxes of
  max(d - site_radius, 0)``, the boxes' distances to the site's edge.

Both are potential differences (gamma = 1 form): standing still pays nothing.
"""

from __future__ import annotations

import numpy as np

from .navigation import MAP_MODES, _checked_actions, _comm_radius, _count_range
from .navigation_obs import neighbors_batch, robot_states
from .packing_reward import (BOX_SPEED_MAX, DEFAULT_SCALES, FAITHFUL, REWARD_FORMS, SITE_RADIUS,  # noqa: F401
                             reward_terms, reward_terms_batch)
from .padding import padded
from .render import draw, save_gif
from .world import CMD_HIGH, CMD_LOW, ROBOT_SIZE, World, body_to_world, local_map_offsets, local_maps
from .world import step_worlds, write_in_body_frames

BOX_SIZE, BOX_MASS, BOX_MU = 0.5, 5.0, 0.5               # m, kg, ground friction coefficient
ROBOT_RADIUS = float(np.hypot(*ROBOT_SIZE) / 2)           # bounding circles for the spawn (m)
BOX_RADIUS = float(BOX_SIZE / np.sqrt(2.0))
SPAWN_GAP = 0.1                                           # m between bounding circles at spawn
DISTANCE_MAX = 10.0                                       # m, the ranges' cap
CURRICULUM_MIN_UPPER = 2.0                                # m, the upper bound at level 0
LOCAL_DIM = 9                                             # local without the map


def _range(name, v, lo, hi):
    try:
        a, b = float(v[0]), float(v[1])
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{name} must be a (min, max) pair in m, got {v!r}") from None
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{name} must satisfy {lo} <= min <= max <= {hi} (m), got {v!r}")
    return a, b


def spawn(rng, n_robots, n_boxes, robot_distance=(2.0, 10.0), box_distance=(1.5, 10.0),
          site_radius=SITE_RADIUS, tries=50):
    """Random start: robot_pos (R, 2), robot_yaw (R,), box_pos (B, 2), box_yaw (B,), world frame (m, rad).

    Each body in a uniform direction at a distance ``U(range)`` from the origin,
    boxes strictly outside ``site_radius``; bounding circles (robots
    :data:`ROBOT_RADIUS`, boxes :data:`BOX_RADIUS`) at least :data:`SPAWN_GAP`
    apart. Robots first, then boxes, each redrawn up to ``tries`` times;
    ValueError if the ranges cannot hold them.
    """
    R, B = int(n_robots), int(n_boxes)
    radii = np.r_[np.full(R, ROBOT_RADIUS), np.full(B, BOX_RADIUS)]
    lims = [robot_distance] * R + [box_distance] * B
    for _ in range(20):                                  # restarts of the whole placement
        pos = np.empty((0, 2))
        for k in range(R + B):
            for _ in range(tries):
                r, a = rng.uniform(*lims[k]), rng.uniform(-np.pi, np.pi)
                p = np.array([r * np.cos(a), r * np.sin(a)])
                if k >= R and not np.hypot(*p) > site_radius:
                    continue
                gap = np.hypot(*(pos - p).T) - radii[:k] - radii[k]
                if len(pos) == 0 or gap.min() >= SPAWN_GAP:
                    pos = np.vstack([pos, p])
                    break
            else:
                break
        if len(pos) == R + B:
            yaw = rng.uniform(-np.pi, np.pi, R + B)
            return pos[:R], yaw[:R], pos[R:], yaw[R:]
    raise ValueError(f"robot_distance={robot_distance} m and box_distance={box_distance} m cannot hold "
                     f"n_robots={R} and n_boxes={B} without overlaps")


class PackingEnv:
    """The box-packing task; see the module docstring for spaces, reward and curriculum.

    Options: ``n_robots``/``n_boxes`` int or inclusive (min, max) drawn per
    episode (1-4 by default, up to 10 allowed at evaluation), ``time_limit_s``
    (45), ``robot_distance`` (2, 10) and ``box_distance`` (1.5, 10) m spawn
    ranges from the site's centre, ``curriculum`` bool (the distance
    curriculum) with ``curriculum_level`` its start (0-8), ``site_radius`` m
    (1.5), ``local_map`` in ``{"none", "coarse", "full"}``,
    ``history_steps``/``history_stride`` (neighbour and box history),
    ``comm_radius`` (m, None = all neighbours), ``reward_form`` ``"paper"``,
    ``"offset"``, ``"complete"`` or ``"potential"`` with ``reward_gamma`` the discount the
    complete form is written for (PPO's), ``shaping`` bool (added, not the paper's), ``reward_scales``
    dict, ``record`` (keep snapshots for :meth:`render`).
    """

    task = "packing"
    decimation = 5                                   # physics steps per decision

    def __init__(self, n_robots=(1, 4), n_boxes=(1, 4), seed=None, time_limit_s=45.0,
                 robot_distance=(2.0, DISTANCE_MAX), box_distance=(1.5, DISTANCE_MAX), curriculum=False,
                 curriculum_level=0, site_radius=SITE_RADIUS, local_map="none", history_steps=3,
                 history_stride=5, comm_radius=None, reward_form="paper", shaping=True, reward_scales=None,
                 record=True, reward_gamma=0.99):
        self.robot_range = _count_range("n_robots", n_robots, 1, 10)
        self.box_range = _count_range("n_boxes", n_boxes, 1, 10)
        if not (isinstance(site_radius, (int, float, np.integer, np.floating)) and 0 < float(site_radius) < 10):
            raise ValueError(f"site_radius must be a number in (0, 10) m, got {site_radius!r}")
        self.site_radius = float(site_radius)
        self.robot_distance = _range("robot_distance", robot_distance, 0.0, DISTANCE_MAX)
        self.box_distance = _range("box_distance", box_distance, self.site_radius, DISTANCE_MAX)
        if not (isinstance(time_limit_s, (int, float, np.integer, np.floating)) and float(time_limit_s) > 0):
            raise ValueError(f"time_limit_s must be a number > 0, got {time_limit_s!r}")
        if local_map not in MAP_MODES:
            raise ValueError(f"local_map must be one of {tuple(MAP_MODES)}, got {local_map!r}")
        if int(history_steps) < 0 or int(history_stride) < 1:
            raise ValueError(f"history_steps >= 0 and history_stride >= 1 required, "
                             f"got {history_steps!r}, {history_stride!r}")
        if reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
        if not (isinstance(reward_gamma, (int, float, np.integer, np.floating)) and 0 < float(reward_gamma) <= 1):
            raise ValueError(f"reward_gamma must be a number in (0, 1], got {reward_gamma!r}")
        unknown = set(reward_scales or {}) - set(DEFAULT_SCALES)
        if unknown:
            raise ValueError(f"reward_scales: unknown terms {sorted(unknown)}; known: {list(DEFAULT_SCALES)}")
        if comm_radius is not None and not float(comm_radius) > 0:
            raise ValueError(f"comm_radius must be None or > 0 (m), got {comm_radius!r}")
        self.curriculum = bool(curriculum)
        top = max(self.robot_distance[1], self.box_distance[1])
        self.min_upper = max(CURRICULUM_MIN_UPPER, self.robot_distance[0], self.box_distance[0])
        self.max_level = max(int(np.ceil(top - self.min_upper)), 0)
        if not (isinstance(curriculum_level, (int, np.integer)) and 0 <= curriculum_level <= self.max_level):
            raise ValueError(f"curriculum_level must be an int in [0, {self.max_level}], got {curriculum_level!r}")
        self.level = int(curriculum_level)
        self.time_limit_s, self.map_stride = float(time_limit_s), MAP_MODES[local_map]
        self.H, self.stride = int(history_steps), int(history_stride)
        self.comm_radius = _comm_radius(comm_radius)
        self.reward_form, self.shaping, self.record = reward_form, bool(shaping), bool(record)
        self.reward_gamma = float(reward_gamma)
        self.scales = dict(DEFAULT_SCALES, **(reward_scales or {}))
        self.dt = 0.02 * self.decimation
        self.max_steps = int(round(self.time_limit_s / self.dt))
        self.max_agents, self.max_boxes = self.robot_range[1], self.box_range[1]
        self.max_goals = self.max_boxes              # what VecEnv(fixed_entity_pad=True) pads non-neighbour categories to
        self.n_map = 0 if self.map_stride == 0 else local_map_offsets(self.map_stride)[..., 0].size
        self.local_dim = LOCAL_DIM + self.n_map
        self.entity_dims = {"neighbors": 8 + 2 * self.H, "boxes": 5 + 2 * self.H}
        self.action_dim = 3
        self.action_low, self.action_high = CMD_LOW.copy(), CMD_HIGH.copy()
        self._rng = np.random.default_rng(seed)
        self.world = None

    # ---- episode ---------------------------------------------------------------
    def spawn_ranges(self, level=None):
        """(robot_distance, box_distance) (min, max) m the next episode draws from (the curriculum's at ``level``)."""
        if not self.curriculum:
            return self.robot_distance, self.box_distance
        u = min(self.min_upper + (self.level if level is None else int(level)), DISTANCE_MAX)
        return ((self.robot_distance[0], min(u, self.robot_distance[1])),
                (self.box_distance[0], min(u, self.box_distance[1])))

    def reset(self, seed=None):
        """Start an episode (a fresh World); ``seed`` re-seeds the episode stream. Returns obs."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = np.random.default_rng(self._rng.integers(2 ** 63))
        R = int(rng.integers(self.robot_range[0], self.robot_range[1] + 1))
        B = int(rng.integers(self.box_range[0], self.box_range[1] + 1))
        return self._start(*spawn(rng, R, B, *self.spawn_ranges(), self.site_radius))

    def reset_to(self, robot_pos, robot_yaw, box_pos, box_yaw=None):
        """Start an episode in a constructed situation (tests, notebooks). Returns obs.

        robot_pos (R, 2) m, robot_yaw (R,) rad, box_pos (B, 2) m, box_yaw (B,) rad
        (default 0), world frame, everything at rest; boxes may start in the site.
        The counts may lie outside the configured ranges (not the observation layout).
        """
        arrays = []
        for name, v, shape in (("robot_pos", robot_pos, (-1, 2)), ("robot_yaw", robot_yaw, (-1,)),
                               ("box_pos", box_pos, (-1, 2)), ("box_yaw", np.zeros(len(box_pos)) if box_yaw is None
                                                               else box_yaw, (-1,))):
            a = np.asarray(v, dtype=np.float64)
            if a.ndim != len(shape) or (len(shape) == 2 and a.shape[1] != 2) or len(a) < 1 or not np.isfinite(a).all():
                raise ValueError(f"{name} must be finite with shape {('N', 2) if len(shape) == 2 else ('N',)}, "
                                 f"N >= 1, got {a.shape}")
            arrays.append(a)
        if len(arrays[1]) != len(arrays[0]) or len(arrays[3]) != len(arrays[2]):
            raise ValueError(f"robot_yaw must have one entry per robot and box_yaw one per box, got "
                             f"{arrays[1].shape} for {len(arrays[0])} robots and {arrays[3].shape} for {len(arrays[2])} boxes")
        return self._start(*arrays)

    def _start(self, robot_pos, robot_yaw, box_pos, box_yaw):
        w = World()
        for p, th in zip(robot_pos, robot_yaw):
            w.add_robot(p[0], p[1], th)
        for p, th in zip(box_pos, box_yaw):
            w.add_box(p[0], p[1], th, size=BOX_SIZE, mass=BOX_MASS, mu=BOX_MU)
        self.world = w.finalize()
        R, B = len(robot_pos), len(box_pos)
        self.n_agents, self.n_boxes = R, B
        self.episode_level = self.level if self.curriculum else float("nan")
        T = self.H * self.stride + 1
        self.hist = np.repeat(w.robot_pos[None], T, axis=0)            # (T, R, 2) world, newest last
        self.box_hist = np.repeat(w.box_pos[None], T, axis=0)          # (T, B, 2)
        self.cmd = np.zeros((R, 3))                                    # last command, body frame
        self.in_site = np.hypot(w.box_pos[:, 0], w.box_pos[:, 1]) <= self.site_radius
        self.steps, self.ep_return, self.done = 0, 0.0, False
        self.completion_time_s = float("nan")
        self._snaps = [w.snapshot()] if self.record else []
        return self._obs()

    def check_actions(self, actions):
        """Validate an (A, 3) action array; returns it as float64 (ValueError otherwise)."""
        return _checked_actions(actions, self.n_agents, 3)

    def step(self, actions, observe=True):
        """actions (A, 3) body-frame (vx, vy, yaw_rate) -> obs, reward (A,), terminated (A,), truncated (A,), info.

        One env of :func:`step_batch` (``observe=False`` returns None for obs).
        """
        r, success, truncated, terms = step_batch([self], [actions])
        r, success, truncated = float(r[0]), bool(success[0]), bool(truncated[0])
        info = {"success": success, "completion_time_s": self.completion_time_s,
                "boxes_in_site": int(self.in_site.sum()), "n_boxes": self.n_boxes,
                "goals_reached": int(self.in_site.sum()), "n_goals": self.n_boxes, "n_robots": self.n_agents,
                "time_s": self.steps * self.dt, "level": self.episode_level,
                "reward_terms": {k: float(v[0]) for k, v in terms.items()}}
        A = self.n_agents
        return (self._obs() if observe else None, np.full(A, r), np.full(A, success), np.full(A, truncated), info)

    def _end_step(self, reward, success):
        """Book the decision's reward; end on success or time-out, move the curriculum; returns truncated."""
        self.ep_return += reward
        truncated = (not success) and self.steps >= self.max_steps
        if success:
            self.completion_time_s = self.steps * self.dt
        self.done = success or truncated
        if self.record:
            self._snaps.append(self.world.snapshot())
        if self.done and self.curriculum:                 # the distance curriculum: +-1 m per episode
            self.level = min(self.level + 1, self.max_level) if success else max(self.level - 1, 0)
        return truncated

    def episode_metrics(self):
        """Metrics of the episode so far (for ``info["episodes"]`` of the batch)."""
        n_in = int(self.in_site.sum())
        return {"return": self.ep_return, "length": self.steps, "success": bool(self.in_site.all()),
                "completion_time_s": self.completion_time_s, "boxes_in_site": n_in, "n_boxes": self.n_boxes,
                "goals_reached": n_in, "n_goals": self.n_boxes, "n_robots": self.n_agents,
                "level": self.episode_level}

    # ---- observation -----------------------------------------------------------
    def entity_counts(self):
        """Entities per category in the observation now: {"neighbors": A - 1, "boxes": B}."""
        return {"neighbors": self.n_agents - 1, "boxes": self.n_boxes}

    @staticmethod
    def step_batch(envs, actions):
        """Step several envs at once: :func:`step_batch`."""
        return step_batch(envs, actions)

    @staticmethod
    def observe_batch(envs, slots, counts):
        """Observations of several envs in slot layout: :func:`observe_batch`, ``counts`` the padded
        entity counts {"neighbors": K_n, "boxes": K_b}."""
        return observe_batch(envs, slots, counts["neighbors"], counts["boxes"])

    def _obs(self):
        obs = observe_batch([self], self.n_agents, self.n_agents - 1, self.n_boxes)
        del obs["agent_mask"]
        return obs

    # ---- rendering ---------------------------------------------------------------
    def render(self, path=None):
        """GIF of the recorded episode at ``path`` (returns the path), or a figure of now when None;
        both draw the site as a ``site_radius`` m green disk and count the boxes inside it."""
        if self.world is None:
            raise ValueError("call reset() before render()")
        if path is not None:
            if not self._snaps:
                raise ValueError("nothing recorded: create the env with record=True")
            return save_gif(self.world, self._snaps, path, np.zeros((1, 2)), fps=int(round(1 / self.dt)),
                            title="packing", marks="packing", goal_radius=self.site_radius)
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.add_patch(plt.Circle((0.0, 0.0), self.site_radius, color="tab:green", alpha=0.3))
        draw(self.world, ax)
        ax.autoscale_view()
        ax.set_title(f"packing: t = {self.steps * self.dt:.1f} s, {int(self.in_site.sum())}/{self.n_boxes} boxes")
        return fig


def observe_batch(envs, slots, n_neighbors, n_boxes):
    """The observations of several PackingEnvs (same layout) in the slot layout of :class:`sim.vec.VecEnv`.

    Env ``e`` owns rows ``e * slots ...``; entity axes padded to ``n_neighbors``
    (>= max robots - 1) and ``n_boxes`` (>= max boxes). Returns ``local (E*slots,
    L)``, ``agent_mask``, ``neighbors (E*slots, n_neighbors, 8 + 2H)`` + mask,
    ``boxes (E*slots, n_boxes, 5 + 2H)`` + mask; zeros in every padded row and
    entity. A lone env's observation is the one-env case, so both agree bit for bit.
    """
    E, M, Kb = len(envs), int(slots), int(n_boxes)
    e0 = envs[0]
    H, stride, L = e0.H, e0.stride, e0.local_dim
    T, N = H * stride + 1, E * M
    worlds = [env.world for env in envs]
    live = np.arange(M) < np.array([env.n_agents for env in envs])[:, None]              # (E, M)
    blive = np.arange(Kb) < np.array([env.n_boxes for env in envs])[:, None]             # (E, Kb)
    pos, yaw, vel, omega = (padded(live, [getattr(w, k) for w in worlds])
                            for k in ("robot_pos", "robot_yaw", "robot_vel", "robot_omega"))
    cmd = padded(live, [env.cmd for env in envs])
    hist = padded(live, [env.hist[-T:].transpose(1, 0, 2) for env in envs]).transpose(2, 0, 1, 3)  # (T, E, M, 2)
    frac = padded(live, [np.full(env.n_agents, 1.0 - env.steps / env.max_steps) for env in envs])
    bpos = padded(blive, [w.box_pos for w in worlds])                                    # (E, Kb, 2)
    bhist = padded(blive, [env.box_hist[-T:].transpose(1, 0, 2) for env in envs])        # (E, Kb, T, 2)
    flag = padded(blive, [env.in_site.astype(np.float64) for env in envs])
    local = np.zeros((E, M, L))
    if e0.n_map:
        local[live, LOCAL_DIM:] = local_maps(worlds, e0.map_stride).reshape(-1, e0.n_map)
    c, s = np.cos(yaw).reshape(N), np.sin(yaw).reshape(N)
    local = local.reshape(N, L)
    write_in_body_frames(local[:, 0:2], vel.reshape(N, 2), c, s)
    local[:, 2] = omega.reshape(N)
    local[:, 3:6] = cmd.reshape(N, 3)
    write_in_body_frames(local[:, 6:8], -pos.reshape(N, 2), c, s)                        # site centre (origin)
    local[:, 8] = frac.reshape(N)
    aim = pos + body_to_world(cmd[..., :2], yaw)                 # where the last command leads in 1 s (world)
    states = robot_states(pos.reshape(N, 2), yaw.reshape(N), vel.reshape(N, 2), hist.reshape(T, N, 2),
                          aim.reshape(N, 2), H, stride).reshape(E, M, -1)
    nb, nb_mask = neighbors_batch(states, live, n_neighbors, H, e0.comm_radius)
    bx = np.empty((E, M, Kb, 5 + 2 * H))
    flat = bx.reshape(N, Kb, 5 + 2 * H)
    write_in_body_frames(flat[..., 0:2], (bpos[:, None] - pos[:, :, None]).reshape(N, Kb, 2), c, s)
    if H:        # positions k * stride decisions ago, relative to the ego's current pose
        past = bhist[:, :, T - 1 - stride * np.arange(1, H + 1)]                         # (E, Kb, H, 2)
        rel = (past[:, None] - pos[:, :, None, None]).reshape(N, Kb, H, 2)
        write_in_body_frames(flat[..., 2:2 + 2 * H].reshape(N, Kb, H, 2), rel, c, s)
    write_in_body_frames(flat[..., 2 + 2 * H:4 + 2 * H], np.broadcast_to(-bpos[:, None], (E, M, Kb, 2)).reshape(N, Kb, 2),
                         c, s)
    bx[..., 4 + 2 * H] = flag[:, None, :]
    bx_mask = (live[:, :, None] & blive[:, None, :]).reshape(N, Kb)
    flat[~bx_mask] = 0.0
    local[~live.reshape(N)] = 0.0
    return {"local": local, "agent_mask": live.reshape(N), "neighbors": nb, "neighbors_mask": nb_mask,
            "boxes": flat, "boxes_mask": bx_mask}


def step_batch(envs, actions):
    """Step several PackingEnvs (same options) by one decision; rewards computed at once.

    ``actions`` one (A_e, 3) array per env; all are validated before any env
    moves (a bad one raises ValueError and changes nothing). The worlds run
    their 5 physics steps together (:func:`sim.world.step_worlds`). Returns
    ``reward (E,)``, ``success (E,)``, ``truncated (E,)`` and ``{term: (E,)}``.
    """
    e0 = envs[0]
    same = (e0.dt, e0.scales, e0.shaping, e0.reward_form, e0.site_radius, e0.reward_gamma)
    for env, a in zip(envs, actions):
        if env.world is None or env.done:
            raise ValueError("episode not started or already ended: call reset()")
        if (env.dt, env.scales, env.shaping, env.reward_form, env.site_radius, env.reward_gamma) != same:
            raise ValueError("step_batch: the envs must share dt, reward scales, reward_form, shaping, "
                             "site_radius and reward_gamma")
        env.check_actions(a)
    E = len(envs)
    worlds = [env.world for env in envs]
    live = np.arange(max(env.n_agents for env in envs)) < np.array([env.n_agents for env in envs])[:, None]
    blive = np.arange(max(env.n_boxes for env in envs)) < np.array([env.n_boxes for env in envs])[:, None]
    pos0, box0 = padded(live, [w.robot_pos for w in worlds]), padded(blive, [w.box_pos for w in worlds])
    for env, w, a in zip(envs, worlds, actions):
        env.cmd = w.set_velocity_commands(np.clip(np.asarray(a, dtype=np.float64), e0.action_low,
                                                  e0.action_high)).copy()
        w.clear_contacts()
    step_worlds(worlds, e0.decimation)
    for env, w in zip(envs, worlds):
        env.steps += 1
        env.hist[:-1], env.box_hist[:-1] = env.hist[1:].copy(), env.box_hist[1:].copy()
        env.hist[-1], env.box_hist[-1] = w.robot_pos, w.box_pos
    pos, bpos = padded(live, [w.robot_pos for w in worlds]), padded(blive, [w.box_pos for w in worlds])
    bvel = padded(blive, [w.box_vel for w in worlds])
    inside = (np.hypot(bpos[..., 0], bpos[..., 1]) <= e0.site_radius) & blive
    success = (inside | ~blive).all(1)
    terms = reward_terms_batch(pos, live, bpos, bvel, blive, success, e0.dt, e0.scales, e0.reward_form,
                               e0.shaping, pos0, box0, e0.site_radius, e0.reward_gamma,
                               np.array([env.max_steps - env.steps for env in envs]))
    reward = sum(terms.values())
    truncated = np.zeros(E, bool)
    for e, env in enumerate(envs):
        env.in_site = inside[e, :env.n_boxes].copy()
        truncated[e] = env._end_step(float(reward[e]), bool(success[e]))
    return reward, success, truncated, terms
