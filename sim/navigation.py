"""Multi-robot multi-goal (MRMG) navigation (paper §III-D, Tables "Rewards" and "Robot Observation").

1-4 robots must touch 1-4 goals (0.5 m disks, 15-30 m from the robots'
centroid); a goal is reached once *any* robot's footprint touches it; the
episode succeeds when all goals are reached and ends at 45 s otherwise.

Action, per robot: a target position ``(x, y)`` in the robot's base frame
(m), inside ``[-2, 2]^2`` and shortened to at most 2 m; it is fixed in the
world at decision time and tracked by the simple position controller of
:meth:`sim.world.World.set_position_targets` for 5 physics steps (10 Hz).

Observation (all entity states in the ego body frame: x forward, y left):

- ``local (A, L)``: own body velocity ``(vx, vy)`` m/s and yaw rate rad/s (3),
  own current short goal in the body frame (2, m), fraction of the time limit
  left (1), then the flattened local occupancy map (``local_map``:
  ``"coarse"`` 15 x 10 = 150 points at 0.30 m -- the default, chosen to keep
  ``L = 156`` modest for a NumPy learner; ``"full"`` the paper's 29 x 19 = 551
  at 0.15 m; ``"none"`` no map). Map index order ``[i, j]`` = (forward, left),
  C-order flattened, 1.0 = wall.
- ``neighbors (A, A-1, 8 + 2H)`` (others in index order, ego left out):
  relative position (2), relative heading (cos, sin) (2), relative velocity
  ``R_i^T (v_j - v_i)`` (2), the neighbour's positions ``H`` = 3 earlier
  decisions apart by ``history_stride`` = 5 (0.5 s) relative to the ego's
  *current* pose (2H), the neighbour's current short goal (2). With
  ``comm_radius`` set, neighbours farther away are masked (rows zeroed).
  These rows are a pure function of the robots' shared state vectors
  (:func:`robot_states`, layout :func:`state_slices`) computed by
  :func:`neighbor_features`; the env and a deployed robot process
  (``multientity/deploy_robot.py``, which fetches the others' states from the hub) call
  the same function, so both see bit-identical neighbour entities.
- ``goals (A, G, 6)``: relative position (2), distance (1, m), unit direction
  (2), reached flag (1). A reached goal stays an entity (mask True) with its
  flag set, per the paper.

Reward: a team reward, the same for every robot (``info["reward_terms"]`` gives
each term): the paper's terms, an optional potential-based or offset form
without their reward for lingering, and clearly labelled added shaping
(``shaping=True`` by default), whose progress term each robot may get for itself
(``shaping_credit="own"``; the reward then differs between robots). The terms,
their scales and why the forms exist are documented in
:mod:`sim.navigation_reward`, which computes them.

Layout: this file holds the env, the reset and the batched step
(:func:`step_batch`; a lone :meth:`NavigationEnv.step` is its one-env case);
the observation is built in :mod:`sim.navigation_obs` (:func:`observe_batch`;
a lone env's observation is its one-env case), the reward in
:mod:`sim.navigation_reward`. Every public name of both is importable from
here.
"""

from __future__ import annotations

from itertools import accumulate

import numpy as np

from .frames import body_to_world
from .geodesic import GeodesicField, distances
from .navigation_obs import (ENTITY_ORDERS, neighbor_features, observe_batch, others_index, robot_states,
                             sort_by_distance, state_dim, state_slices)
from .navigation_reward import (DEFAULT_SCALES, FAITHFUL, REWARD_FORMS, SHAPING_CREDITS, SHAPING_INFLATE,
                                SHAPING_METRICS, SHAPING_TARGETS, check_shaping_credit, greedy_matching, ordered_sum,
                                reward_terms, reward_terms_batch)
from .padding import padded
from .render import draw, save_gif
from .terrains import BUILDERS, CURRICULUM
from .world import ROBOT_SIZE, World, local_map_offsets, step_worlds

__all__ = ["NavigationEnv", "TERRAINS", "MAP_MODES", "goal_touch_distance", "step_batch", "observe_batch",
           # sim.navigation_obs
           "robot_states", "state_slices", "state_dim", "neighbor_features", "others_index", "ENTITY_ORDERS",
           "sort_by_distance",
           # sim.navigation_reward
           "DEFAULT_SCALES", "FAITHFUL", "REWARD_FORMS", "SHAPING_CREDITS", "SHAPING_INFLATE", "SHAPING_METRICS",
           "SHAPING_TARGETS", "check_shaping_credit",
           "greedy_matching", "ordered_sum", "reward_terms", "reward_terms_batch"]

TERRAINS = tuple(BUILDERS)
MAP_MODES = {"coarse": 2, "full": 1, "none": 0}


def _count_range(name, v, lo, hi):
    if isinstance(v, (int, np.integer)):
        v = (int(v), int(v))
    try:
        a, b = (int(v[0]), int(v[1]))
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{name} must be an int or a (min, max) pair, got {v!r}") from None
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{name} must lie in [{lo}, {hi}] with min <= max, got {v!r}")
    return a, b


def _comm_radius(v):
    """``comm_radius`` (m) as a float, or None for no radius; anything but a finite number > 0 is a ValueError."""
    if v is None:
        return None
    try:
        r = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"comm_radius must be None or a number of metres > 0, got {v!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"comm_radius must be None or a finite number of metres > 0, got {v!r}")
    return r


def _checked_actions(actions, n_agents, action_dim):
    """``actions`` as a float64 ``(n_agents, action_dim)`` array, or ValueError (shape, NaN/inf).

    Every task's ``check_actions`` (navigation, packing, centroid, soccer)."""
    a = np.asarray(actions, dtype=np.float64)
    if a.shape != (n_agents, action_dim):
        raise ValueError(f"actions must have shape ({n_agents}, {action_dim}) (n_agents, action_dim), "
                         f"got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"actions must be finite, got {a!r}")
    return a


def goal_touch_distance(robot_pos, robot_yaw, goals):
    """Distance (m) from each goal centre to each robot's rectangle: (R, 2), (R,), (G, 2) -> (R, G).

    Leading batch axes broadcast: (E, R, 2), (E, R), (E, G, 2) -> (E, R, G).
    """
    d = goals[..., None, :, :] - robot_pos[..., :, None, :]
    c, s = np.cos(robot_yaw)[..., None], np.sin(robot_yaw)[..., None]
    qx, qy = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    return np.hypot(np.maximum(np.abs(qx) - ROBOT_SIZE[0] / 2, 0.0),
                    np.maximum(np.abs(qy) - ROBOT_SIZE[1] / 2, 0.0))



class NavigationEnv:
    """The MRMG navigation task; see the module docstring for spaces and rewards.

    Options: ``n_robots``/``n_goals`` int or inclusive (min, max) range drawn per
    episode (1-4 by default; up to 10 allowed at evaluation), ``terrain`` one of
    :data:`TERRAINS` or ``"curriculum"`` (levels of :data:`sim.terrains.CURRICULUM`),
    ``difficulty`` in [0, 1], ``local_map`` in ``{"coarse", "full", "none"}``,
    ``history_steps``/``history_stride`` for neighbour history, ``comm_radius``
    (m, None = all), ``time_limit_s``, ``shaping`` bool, ``reward_scales`` dict,
    ``record`` (keep snapshots for :meth:`render`), ``curriculum_level`` start,
    ``curriculum_replay`` (a success at the top level sends the env to a level drawn
    uniformly from all levels, so the easy terrains stay in the training mix),
    ``shaping_metric`` ``"euclidean"`` or ``"geodesic"`` (progress shaping distance),
    ``shaping_target`` ``"goals"``, ``"nearest"``, ``"matching"`` or ``"matching_held"``
    (what it measures progress towards; :mod:`sim.navigation_reward`), ``entity_order`` ``"index"`` (entities in
    robot / goal index order) or ``"distance"`` (nearest first, per robot; only
    the concatenation encoder can tell, :func:`sim.navigation_obs.sort_by_distance`),
    ``reward_form`` and ``reward_gamma`` (the reward's form and the discount it is
    written for, :mod:`sim.navigation_reward`), ``distance_cap_s`` (s, > 0: the
    capped form's budget of ``distance`` pay per goal), ``shaping_credit``
    ``"team"`` or ``"own"`` (who gets a robot's progress shaping; ``"own"``
    makes the reward one value per robot; module docstring of
    :mod:`sim.navigation_reward`).
    """

    task = "navigation"
    decimation = 5                                   # physics steps per decision
    goal_radius = 0.5

    def __init__(self, n_robots=(1, 4), n_goals=(1, 4), terrain="open", seed=None, difficulty=0.5,
                 local_map="coarse", history_steps=3, history_stride=5, comm_radius=None,
                 time_limit_s=45.0, shaping=True, reward_scales=None, record=True,
                 curriculum_level=0, shaping_metric="euclidean", shaping_target="goals",
                 reward_form="paper", reward_gamma=0.99, entity_order="index", curriculum_replay=False,
                 distance_cap_s=1.0, shaping_credit="team"):
        self.robot_range = _count_range("n_robots", n_robots, 1, 10)
        self.goal_range = _count_range("n_goals", n_goals, 1, 10)
        if terrain not in TERRAINS and terrain != "curriculum":
            raise ValueError(f"terrain must be one of {TERRAINS + ('curriculum',)}, got {terrain!r}")
        if local_map not in MAP_MODES:
            raise ValueError(f"local_map must be one of {tuple(MAP_MODES)}, got {local_map!r}")
        if not 0.0 <= float(difficulty) <= 1.0:
            raise ValueError(f"difficulty must be in [0, 1], got {difficulty!r}")
        if int(history_steps) < 0 or int(history_stride) < 1:
            raise ValueError(f"history_steps >= 0 and history_stride >= 1 required, "
                             f"got {history_steps!r}, {history_stride!r}")
        if not float(time_limit_s) > 0:
            raise ValueError(f"time_limit_s must be > 0, got {time_limit_s!r}")
        unknown = set(reward_scales or {}) - set(DEFAULT_SCALES)
        if unknown:
            raise ValueError(f"reward_scales: unknown terms {sorted(unknown)}; known: {list(DEFAULT_SCALES)}")
        if shaping_target not in SHAPING_TARGETS:
            raise ValueError(f"shaping_target must be one of {SHAPING_TARGETS}, got {shaping_target!r}")
        check_shaping_credit(shaping_credit, shaping_target)
        if shaping_metric not in SHAPING_METRICS:
            raise ValueError(f"shaping_metric must be one of {SHAPING_METRICS}, got {shaping_metric!r}")
        if reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
        if not float(distance_cap_s) > 0.0:
            raise ValueError(f"distance_cap_s must be > 0, got {distance_cap_s!r}")
        if not 0.0 < float(reward_gamma) <= 1.0:
            raise ValueError(f"reward_gamma must be in (0, 1], got {reward_gamma!r}")
        if entity_order not in ENTITY_ORDERS:
            raise ValueError(f"entity_order must be one of {ENTITY_ORDERS}, got {entity_order!r}")
        if not 0 <= int(curriculum_level) < len(CURRICULUM):
            raise ValueError(f"curriculum_level must be in [0, {len(CURRICULUM) - 1}], got {curriculum_level!r}")
        self.terrain, self.difficulty = terrain, float(difficulty)
        self.map_stride = MAP_MODES[local_map]
        self.H, self.stride = int(history_steps), int(history_stride)
        self.comm_radius = _comm_radius(comm_radius)
        self.time_limit_s, self.shaping = float(time_limit_s), bool(shaping)
        self.shaping_metric, self.shaping_target = shaping_metric, shaping_target
        self.shaping_credit = shaping_credit
        self.reward_form, self.reward_gamma = reward_form, float(reward_gamma)
        self.distance_cap_s = float(distance_cap_s)   # s, per goal; used by reward_form="capped" only
        self.entity_order = entity_order
        self._field = None                       # GeodesicField of the episode (geodesic shaping only)
        self.scales = dict(DEFAULT_SCALES, **(reward_scales or {}))
        self.record, self.level = bool(record), int(curriculum_level)
        self.curriculum_replay = bool(curriculum_replay)
        self.dt = 0.02 * self.decimation
        self.max_steps = int(round(self.time_limit_s / self.dt))
        self.max_agents, self.max_goals = self.robot_range[1], self.goal_range[1]
        self.n_map = 0 if self.map_stride == 0 else local_map_offsets(self.map_stride)[..., 0].size
        self.local_dim = 6 + self.n_map
        self.entity_dims = {"neighbors": 8 + 2 * self.H, "goals": 6}
        self.action_dim = 2
        self.action_low, self.action_high = np.full(2, -2.0), np.full(2, 2.0)
        self._rng = np.random.default_rng(seed)
        self.world = None

    # ---- episode ---------------------------------------------------------------
    def reset(self, seed=None):
        """Start an episode (a fresh World); ``seed`` re-seeds the episode stream. Returns obs."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = np.random.default_rng(self._rng.integers(2 ** 63))
        R = int(rng.integers(self.robot_range[0], self.robot_range[1] + 1))
        G = int(rng.integers(self.goal_range[0], self.goal_range[1] + 1))
        terrain, difficulty = (CURRICULUM[self.level] if self.terrain == "curriculum"
                               else (self.terrain, self.difficulty))
        spec = BUILDERS[terrain](rng, R, G, difficulty)
        return self._start(spec, terrain)

    def reset_to(self, robot_pos, robot_yaw, goals, walls=(), bounds=(-40.0, -40.0, 40.0, 40.0)):
        """Start an episode in a constructed situation (tests, notebooks). Returns obs.

        robot_pos (R, 2) m, robot_yaw (R,) rad, goals (G, 2) m, walls a list of
        (xmin, ymin, xmax, ymax) rectangles, all world frame. The counts may lie
        outside the configured ranges (not the observation layout).
        """
        p = np.asarray(robot_pos, dtype=np.float64).reshape(-1, 2)
        spec = dict(bounds=bounds, walls=list(walls), robot_pos=p,
                    robot_yaw=np.asarray(robot_yaw, dtype=np.float64).reshape(len(p)),
                    goals=np.asarray(goals, dtype=np.float64).reshape(-1, 2))
        if len(p) < 1 or len(spec["goals"]) < 1:
            raise ValueError("reset_to needs at least one robot and one goal")
        return self._start(spec, "custom")

    def _start(self, spec, terrain):
        w = World(bounds=spec["bounds"])
        for rect in spec["walls"]:
            w.add_wall(*rect)
        for p, th in zip(spec["robot_pos"], spec["robot_yaw"]):
            w.add_robot(p[0], p[1], th)
        self.world = w.finalize()
        R, G = len(spec["robot_pos"]), len(spec["goals"])
        self._field = (GeodesicField(w, spec["goals"], inflate=SHAPING_INFLATE)
                       if self.shaping and self.shaping_metric == "geodesic" else None)
        self._path_d = None if self._field is None else self._field.distance(w.robot_pos)      # (R, G) m
        self.current_terrain, self.goals = terrain, spec["goals"].astype(np.float64)
        self.episode_level = self.level if self.terrain == "curriculum" else float("nan")
        self.n_agents, self.n_goals = R, G
        self.reached = np.zeros(G, dtype=bool)
        self.distance_paid = np.zeros(G)                             # (G,) s, the capped form's pay so far
        self.held_matching = np.full(R, -1, dtype=np.intp)           # (R,) goal per robot, "matching_held"; -1 none
        self.short_goal_w = w.robot_pos.copy()                       # (R, 2) world
        self.hist = np.repeat(w.robot_pos[None], self.H * self.stride + 1, axis=0)  # (T, R, 2), newest last
        self.steps, self.ep_return, self.done = 0, 0.0, False
        self.collisions, self.completion_time_s = 0, float("nan")
        self._snaps = [w.snapshot()] if self.record else []
        self._reached_seq = [self.reached.copy()] if self.record else []
        self._update_reached()
        return self._obs()

    def _update_reached(self):
        touch = goal_touch_distance(self.world.robot_pos, self.world.robot_yaw, self.goals)
        self.reached |= (touch <= self.goal_radius).any(0)

    def check_actions(self, actions):
        """Validate an (A, 2) action array; returns it as float64 (ValueError otherwise)."""
        return _checked_actions(actions, self.n_agents, 2)

    def step(self, actions, observe=True):
        """actions (A, 2) base-frame target positions (m) -> obs, reward (A,), terminated (A,), truncated (A,), info.

        ``observe=False`` returns ``None`` for obs (a batch computes the
        observations of all its envs at once with :func:`observe_batch`).
        One env of :func:`step_batch`, so a batch and a lone env step alike.
        """
        level = self.level
        r, success, truncated, terms = step_batch([self], [actions])
        A = self.n_agents
        r = np.full(A, float(r[0])) if r.ndim == 1 else r[0, :A].copy()     # (A,) the reward of each robot
        success, truncated = bool(success[0]), bool(truncated[0])
        info = {"success": success, "completion_time_s": self.completion_time_s,
                "goals_reached": int(self.reached.sum()), "n_goals": self.n_goals,
                "n_robots": self.n_agents, "time_s": self.steps * self.dt, "terrain": self.current_terrain,
                "level": level, "collisions": self.collisions,
                "reward_terms": {k: float(v[0]) for k, v in terms.items()}}
        return (self._obs() if observe else None, r, np.full(A, success), np.full(A, truncated), info)

    def _end_step(self, reward, success):
        """Book the decision's reward, end the episode on success or time-out; returns truncated."""
        self.ep_return += reward
        truncated = (not success) and self.steps >= self.max_steps
        if success:
            self.completion_time_s = self.steps * self.dt
        self.done = success or truncated
        if self.record:
            self._snaps.append(self.world.snapshot())
            self._reached_seq.append(self.reached.copy())
        if self.done and self.terrain == "curriculum":            # the terrain curriculum
            top = len(CURRICULUM) - 1
            if success and self.curriculum_replay and self.level == top:
                # Without this an env that masters the top level trains on it alone and the policy
                # forgets the open terrains (legged_gym sends such robots to a random level too).
                self.level = int(self._rng.integers(top + 1))
            elif success:
                self.level = min(self.level + 1, top)
            elif not self.reached.any():
                self.level = max(self.level - 1, 0)
        return truncated

    def episode_metrics(self):
        """Metrics of the episode so far (for ``info["episodes"]`` of the batch)."""
        return {"return": self.ep_return, "length": self.steps, "success": bool(self.reached.all()),
                "completion_time_s": self.completion_time_s, "goals_reached": int(self.reached.sum()),
                "n_goals": self.n_goals, "n_robots": self.n_agents, "terrain": self.current_terrain,
                "collisions": self.collisions, "level": self.episode_level}

    # ---- observation -----------------------------------------------------------
    def entity_counts(self):
        """Entities per category in the observation now: {"neighbors": A - 1, "goals": G}."""
        return {"neighbors": self.n_agents - 1, "goals": self.n_goals}

    @staticmethod
    def step_batch(envs, actions):
        """Step several envs at once: :func:`step_batch`."""
        return step_batch(envs, actions)

    @staticmethod
    def observe_batch(envs, slots, counts):
        """Observations of several envs in slot layout: :func:`observe_batch` with ``counts``
        {"neighbors": K_n, "goals": K_g} the padded entity counts."""
        return observe_batch(envs, slots, counts["neighbors"], counts["goals"])

    def robot_states(self):
        """Every robot's shared state vector now: (A, 7 + 2H), see :func:`robot_states`."""
        w = self.world
        return robot_states(w.robot_pos, w.robot_yaw, w.robot_vel, self.hist, self.short_goal_w,
                            self.H, self.stride)

    def _obs(self):
        """The observation now (module docstring): :func:`observe_batch` of this env alone, minus ``agent_mask``."""
        obs = observe_batch([self], self.n_agents, self.n_agents - 1, self.n_goals)
        del obs["agent_mask"]
        return obs

    # ---- rendering ---------------------------------------------------------------
    def render(self, path=None, show_map=None):
        """GIF of the recorded episode at ``path`` (returns the path), or a figure of now when None."""
        if self.world is None:
            raise ValueError("call reset() before render()")
        if path is not None:
            if not self._snaps:
                raise ValueError("nothing recorded: create the env with record=True")
            return save_gif(self.world, self._snaps, path, self.goals, self._reached_seq,
                            fps=int(round(1 / self.dt)), title=self.current_terrain)
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 6))
        draw(self.world, ax, goals=self.goals, reached=self.reached, show_map=show_map,
             stride=max(self.map_stride, 1))
        if self._snaps:
            trail = np.stack([sn["robot_pos"] for sn in self._snaps])
            for r in range(self.n_agents):
                ax.plot(trail[:, r, 0], trail[:, r, 1], lw=0.8, color=f"C{r % 10}")
        ax.set_title(f"{self.current_terrain}: t = {self.steps * self.dt:.1f} s, "
                     f"{int(self.reached.sum())}/{self.n_goals} goals")
        return fig


def _begin_steps(envs, actions):
    """Apply validated actions (one (A_e, 2) per env) and run the physics of one decision.

    Each robot's action, clipped and shortened to at most 2 m, becomes its
    world-frame short goal, tracked for ``decimation`` physics steps of all
    envs' worlds at once (:func:`sim.world.step_worlds`). Returns one
    ``collided (A_e,)`` bool per env: touched a wall or a robot.
    """
    e0, worlds = envs[0], [env.world for env in envs]
    a = np.clip(np.concatenate(actions, dtype=np.float64), e0.action_low, e0.action_high)
    n = np.hypot(a[:, 0], a[:, 1])
    a = a * np.minimum(1.0, 2.0 / np.maximum(n, 1e-12))[:, None]          # at most 2 m
    short = (np.concatenate([w.robot_pos for w in worlds])
             + body_to_world(a, np.concatenate([w.robot_yaw for w in worlds])))
    r0 = list(accumulate([env.n_agents for env in envs], initial=0))
    for env, w, lo, hi in zip(envs, worlds, r0, r0[1:]):
        env.short_goal_w = short[lo:hi]                                   # (A, 2) world frame
        w.set_position_targets(env.short_goal_w)
        w.clear_contacts()
    step_worlds(worlds, e0.decimation)
    collided = []
    for env, w in zip(envs, worlds):
        env.steps += 1
        env.hist[:-1] = env.hist[1:].copy()                      # shift the position history
        env.hist[-1] = w.robot_pos
        collided.append(w.contact_robot_wall | w.contact_robot_robot.any(1))
        env.collisions += int(collided[-1].sum())
    return collided


def step_batch(envs, actions):
    """Step several NavigationEnvs (same options) by one decision; rewards computed at once.

    ``actions`` one (A_e, 2) array per env (see :meth:`NavigationEnv.step`);
    all are validated before any env moves, so a bad one raises ValueError
    and changes nothing. Returns ``reward (E,)``, ``success (E,)`` bool,
    ``truncated (E,)`` bool and the reward terms ``{term: (E,)}``.
    """
    e0 = envs[0]
    same = (e0.dt, e0.scales, e0.shaping, e0.shaping_metric, e0.shaping_target, e0.reward_form, e0.reward_gamma,
            e0.distance_cap_s, e0.shaping_credit)
    for env, a in zip(envs, actions):
        if env.world is None or env.done:
            raise ValueError("episode not started or already ended: call reset()")
        if (env.dt, env.scales, env.shaping, env.shaping_metric, env.shaping_target, env.reward_form,
                env.reward_gamma, env.distance_cap_s, env.shaping_credit) != same:
            raise ValueError("step_batch: the envs must share dt, reward scales and shaping options")
        env.check_actions(a)
    E = len(envs)
    R, G = max(env.n_agents for env in envs), max(env.n_goals for env in envs)
    live = np.arange(R) < np.array([env.n_agents for env in envs])[:, None]             # (E, R) real robots
    goal_live = np.arange(G) < np.array([env.n_goals for env in envs])[:, None]         # (E, G) real goals
    worlds = [env.world for env in envs]
    pos0 = padded(live, [w.robot_pos for w in worlds])                                 # before the decision
    goals, reached0 = padded(goal_live, [env.goals for env in envs]), padded(goal_live, [env.reached for env in envs])
    capped = e0.reward_form == "capped"          # only that form keeps per-goal state, so only it pays for it
    paid = padded(goal_live, [env.distance_paid for env in envs]) if capped else None    # (E, G) s, updated in place
    held = (padded(live, [env.held_matching for env in envs])                           # (E, R), updated in place
            if e0.shaping_target == "matching_held" else None)
    collided = padded(live, _begin_steps(envs, actions))
    pos, vel, yaw = (padded(live, [getattr(w, k) for w in worlds]) for k in ("robot_pos", "robot_vel", "robot_yaw"))
    touched = (goal_touch_distance(pos, yaw, goals) <= NavigationEnv.goal_radius) & live[:, :, None]
    reached = (reached0 | touched.any(1)) & goal_live
    success = (reached | ~goal_live).all(1)
    robot_goal_dist = None
    if e0._field is not None:                 # robot-to-goal path lengths, before / now
        pairs = live[:, :, None] & goal_live[:, None, :]
        before = padded(pairs, [env._path_d.ravel() for env in envs])
        for env, d in zip(envs, distances([env._field for env in envs], [w.robot_pos for w in worlds])):
            env._path_d = d
        now = padded(pairs, [env._path_d.ravel() for env in envs])
        robot_goal_dist = (before, now)
    terms = reward_terms_batch(pos, vel, live, goals, goal_live, reached0, reached, collided, success,
                               e0.dt, e0.scales, e0.shaping, pos0, robot_goal_dist, e0.shaping_target,
                               e0.reward_form, e0.reward_gamma,
                               np.array([env.max_steps - env.steps for env in envs]), paid, e0.distance_cap_s,
                               e0.shaping_credit, held)
    per_robot = any(v.ndim == 2 for v in terms.values())      # the own shaping credit
    # (E,), or (E, R) with the own shaping credit (0 for padded robots)
    reward = sum(v[:, None] if per_robot and v.ndim == 1 else v for v in terms.values())
    if per_robot:                         # the episode's booked return and the terms of info: the team mean
        reward = np.where(live, reward, 0.0)
        team = ordered_sum(reward) / live.sum(1)      # ordered: the same bits alone and in any padded batch
        terms = {k: ordered_sum(np.where(live, v, 0.0)) / live.sum(1) if v.ndim == 2 else v for k, v in terms.items()}
    else:
        team = reward
    truncated = np.zeros(E, bool)
    for e, env in enumerate(envs):
        env.reached = reached[e, :env.n_goals].copy()
        if capped:
            env.distance_paid = paid[e, :env.n_goals].copy()
        if held is not None:
            env.held_matching = held[e, :env.n_agents].copy()
        truncated[e] = env._end_step(float(team[e]), bool(success[e]))
    return reward, success, truncated, terms
