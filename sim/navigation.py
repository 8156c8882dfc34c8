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
  (``comms/deploy.py``, which fetches the others' states from the hub) call
  the same function, so both see bit-identical neighbour entities.
- ``goals (A, G, 6)``: relative position (2), distance (1, m), unit direction
  (2), reached flag (1). A reached goal stays an entity (mask True) with its
  flag set, per the paper.

Reward (team reward, same for every robot; ``info["reward_terms"]`` gives each
term). Faithful terms (paper table, scale in brackets), dense terms times the
decision period ``dt = 0.1 s``:

- ``termination`` [10]: +1 on success (not multiplied by dt),
- ``distance`` [5]: sum over unreached goals of ``exp(-d^2)``, ``d`` = distance
  (m) from the goal to the nearest robot centre,
- ``motion`` [1]: mean over robots of ``clip(|v|, 0, 1)``,
- ``neighbor`` [-1]: fraction of robots with another robot centre closer than 1 m,
- ``collision`` [-2]: fraction of robots that touched a wall or robot in the decision.

The table's reward pays for lingering (``reward_form="paper"``): ``distance``
pays every decision while a goal is *unreached*, ``motion`` every decision
while robots move, and both stop when the last goal is touched and the
episode ends. Circling 0.8-0.9 m from the last goal earns 0.3-0.36 per
decision, which is worth more discounted return than touching it whenever
more than about 4 s remain (``tests/test_sim_navigation.py`` computes it), and
late in long training runs return rose while success fell.
``reward_form="potential"`` keeps each term's scale and slope but removes the
incentive:

- ``distance`` [5]: ``gamma * Phi(s') - Phi(s)`` with
  ``Phi = sum over goals of (1 if reached else exp(-d^2))`` (potential-based
  shaping, Ng, Harada & Russell 1999, with ``gamma = reward_gamma``, PPO's
  discount): approaching a goal pays what ``exp(-d^2)`` rises by, touching it
  pays the rest up to 1, and staying anywhere pays nothing (slightly less
  than nothing: ``(gamma - 1) Phi``);
- ``motion`` [1]: ``mean clip(|v|, 0, 1) - 1`` (<= 0): the same slope in the
  speed, but a cost of being slow instead of a wage for moving.

``reward_form="offset"`` subtracts each per-decision term's maximum instead,
which keeps the table's terms, their slopes and their persistent pull near
every unreached goal, and makes them costs:

- ``distance`` [5]: sum over unreached goals of ``exp(-d^2) - 1`` (<= 0; 0 only
  on the goal): an open goal costs up to 5 per second until it is reached;
- ``motion`` [1]: ``mean clip(|v|, 0, 1) - 1`` (<= 0), as in the potential form.

In both fixed forms every other term is already a one-off or <= 0, so with
time-outs treated as terminal, ending an episode by success is worth more than
any way of lingering, for any time left. It is not the default: trained with it, the
recipe of the shipped policy learned far more slowly (0-4 % cross-corridor
validation after 200-400 iterations where the table's form had 62-92 %,
``reports/navigation/learner.md``), so the table's form stays the default
until a loophole-free reward learns at least as well.

Added shaping (``shaping=True``, the default; clearly labelled, set
``shaping=False`` for the paper's reward only), because ``exp(-d^2)`` is zero at
15-30 m and teaches nothing within this machine's budget:

- ``shaping_progress`` [1 per m]: ``Phi(s') - Phi(s)`` with
  ``Phi = -sum_{unreached g} min_r d(p_r, g)`` (potential-based, gamma = 1 form);
  ``d`` is the straight-line distance (``shaping_metric="euclidean"``, the
  default) or the shortest-path length around the walls
  (``shaping_metric="geodesic"``, :class:`sim.geodesic.GeodesicField`, 0.5 m
  grid computed at reset, a cell blocked when a wall lies inside it). The
  straight-line form rewards driving into a wall that stands between a
  robot and its goal; the geodesic form rewards heading for the door instead. Both read the map, which the policy does not.
  ``shaping_target`` says what the progress is towards: ``"goals"`` (the
  default, the potential above: each open goal's nearest robot), ``"nearest"``
  (the mean over robots of the progress towards the robot's nearest goal
  open before the decision) or ``"matching"`` (towards the goal the greedy
  robot-goal matching of :func:`greedy_matching` gives the robot). With
  ``"goals"``, a robot that is nearest to several goals in different
  directions gains nothing by heading for any one of them (the sum of its
  distances is smallest between them); the per-robot targets have no such
  stationary point.
- ``shaping_goal`` [1]: +1 per goal newly reached.
"""

from __future__ import annotations

import functools
from itertools import accumulate

import numpy as np

from .geodesic import GeodesicField, distances
from .render import draw, save_gif
from .terrains import BUILDERS, CURRICULUM
from .world import ROBOT_SIZE, World, body_to_world, local_map_offsets, write_in_body_frames
from .world import local_maps, step_worlds

TERRAINS = tuple(BUILDERS)
MAP_MODES = {"coarse": 2, "full": 1, "none": 0}
DEFAULT_SCALES = {"termination": 10.0, "distance": 5.0, "motion": 1.0, "neighbor": -1.0,
                  "collision": -2.0, "shaping_progress": 1.0, "shaping_goal": 1.0}
FAITHFUL = ("termination", "distance", "motion", "neighbor", "collision")
SHAPING_METRICS = ("euclidean", "geodesic")
SHAPING_INFLATE = 0.0     # m, wall inflation of the geodesic shaping grid (sim/geodesic.py: keeps 1.4 m doors open)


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


def goal_touch_distance(robot_pos, robot_yaw, goals):
    """Distance (m) from each goal centre to each robot's rectangle: (R, 2), (R,), (G, 2) -> (R, G).

    Leading batch axes broadcast: (E, R, 2), (E, R), (E, G, 2) -> (E, R, G).
    """
    d = goals[..., None, :, :] - robot_pos[..., :, None, :]
    c, s = np.cos(robot_yaw)[..., None], np.sin(robot_yaw)[..., None]
    qx, qy = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    return np.hypot(np.maximum(np.abs(qx) - ROBOT_SIZE[0] / 2, 0.0),
                    np.maximum(np.abs(qy) - ROBOT_SIZE[1] / 2, 0.0))


def ordered_sum(x):
    """Sum over the last axis, left to right: ``(..., n) -> (...)``.

    Padded entries are 0.0, and adding 0.0 leaves a float unchanged, so a
    row's sum does not depend on how much padding follows it (numpy's
    pairwise ``sum`` regroups from 8 elements on). The batched and single-env
    rewards agree bit for bit because both sum with this. (Below 8 elements
    it equals ``np.sum``, so rewards with at most 7 robots or goals are
    those of the code before the batched path.)
    """
    out = np.zeros(x.shape[:-1])
    for k in range(x.shape[-1]):
        out = out + x[..., k]
    return out


def greedy_matching(dist, robot_live, goal_open):
    """Goal index per robot from the greedy matching of robots to open goals: (E, R) int, -1 none.

    dist (E, R, G) m; repeatedly pair the closest unpaired (robot, open goal);
    robots left over when goals run out take their nearest open goal (the
    assignment of the scripted baseline, ``sim/baseline.py``).
    """
    E, R, G = dist.shape
    out = np.full((E, R), -1, dtype=np.intp)
    D = np.where(robot_live[:, :, None] & goal_open[:, None, :], dist, np.inf)
    has = np.isfinite(D).reshape(E, -1).any(1)                  # envs with something to match
    pairs = np.where(has, np.minimum(robot_live.sum(1), goal_open.sum(1)), 0)
    Dm, envs = D.copy(), np.arange(E)
    for k in range(int(pairs.max(initial=0))):                  # round k pairs one robot in each env
        e = envs[k < pairs]
        rg = np.argmin(Dm[e].reshape(len(e), -1), axis=1)       # first minimum, row-major
        r, g = rg // G, rg % G
        out[e, r] = g
        Dm[e, r, :], Dm[e, :, g] = np.inf, np.inf
    left = (out < 0) & robot_live & has[:, None]
    out[left] = np.argmin(D, axis=2)[left]
    return out


SHAPING_TARGETS = ("goals", "nearest", "matching")
REWARD_FORMS = ("paper", "potential", "offset")


def reward_terms_batch(robot_pos, robot_vel, robot_live, goals, goal_live, reached_before, reached_now,
                       collided, success, dt=0.1, scales=None, shaping=True, robot_pos_before=None,
                       robot_goal_dist=None, shaping_target="goals", reward_form="paper", gamma=0.99):
    """Team reward terms of one decision for E envs at once, padded: each term (E,).

    robot_pos, robot_vel, robot_pos_before (E, R, 2) world frame (m, m/s) with
    robot_live (E, R) bool marking real robots; goals (E, G, 2) m with
    goal_live (E, G); reached_before/reached_now (E, G) bool; collided (E, R)
    bool; success (E,) bool; robot_goal_dist None (straight-line distances)
    or ``(before (E, R, G), now (E, R, G))`` robot-to-goal distances (m), e.g.
    geodesic. Padded robots and goals may hold anything. See
    :func:`reward_terms` for the terms, ``shaping_target``, ``reward_form``
    and ``gamma``.
    """
    if reward_form not in REWARD_FORMS:
        raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
    sc = DEFAULT_SCALES if not scales else dict(DEFAULT_SCALES, **scales)
    n_robots = robot_live.sum(1)                                       # (E,)

    def euclid(p):         # (E, R, G) distance from each robot centre to each goal
        d = goals[:, None, :, :] - p[:, :, None, :]
        return np.sqrt((d * d).sum(-1))

    def nearest(D):        # (E, G) distance from each goal to its nearest live robot
        return np.where(robot_live[:, :, None], D, np.inf).min(1)
    E1 = euclid(robot_pos)                                             # (E, R, G), used twice below
    dist = nearest(E1)
    R = robot_pos.shape[1]
    d = robot_pos[:, :, None, :] - robot_pos[:, None, :, :]
    dd = (d * d).sum(-1)                                               # (E, R, R)
    dd[:, np.arange(R), np.arange(R)] = np.inf
    dd = np.where(robot_live[:, None, :], dd, np.inf)
    close = (dd.min(2) < 1.0) & robot_live
    speed = np.sqrt((robot_vel * robot_vel).sum(-1))
    open_now = goal_live & ~reached_now
    motion = ordered_sum(np.where(robot_live, np.minimum(speed, 1.0), 0.0)) / n_robots        # in [0, 1]
    if reward_form == "paper":
        distance = dt * ordered_sum(np.where(open_now, np.exp(-dist ** 2), 0.0))
    elif reward_form == "offset":   # the table's terms minus their maximum: <= 0, same slopes
        distance = dt * ordered_sum(np.where(open_now, np.exp(-dist ** 2) - 1.0, 0.0))
        motion = motion - 1.0
    else:   # "potential": gamma Phi(s') - Phi(s), Phi = sum over goals of (1 if reached else exp(-d^2))
        if robot_pos_before is None:
            raise ValueError("robot_pos_before is required when reward_form='potential'")
        dist0 = nearest(euclid(robot_pos_before))
        phi0 = ordered_sum(np.where(goal_live, np.where(reached_before, 1.0, np.exp(-dist0 ** 2)), 0.0))
        phi1 = ordered_sum(np.where(goal_live, np.where(reached_now, 1.0, np.exp(-dist ** 2)), 0.0))
        distance = gamma * phi1 - phi0
        motion = motion - 1.0                  # <= 0: slowness costs, moving earns nothing to keep
    t = {"termination": sc["termination"] * success.astype(np.float64),
         "distance": sc["distance"] * distance,
         "motion": sc["motion"] * dt * motion,
         "neighbor": sc["neighbor"] * dt * (np.count_nonzero(close, axis=1) / n_robots),
         "collision": sc["collision"] * dt * np.count_nonzero(collided & robot_live, axis=1) / n_robots}
    if shaping:
        if robot_pos_before is None:
            raise ValueError("robot_pos_before is required when shaping=True")
        if shaping_target not in SHAPING_TARGETS:
            raise ValueError(f"shaping_target must be one of {SHAPING_TARGETS}, got {shaping_target!r}")
        D0, D1 = (euclid(robot_pos_before), E1) if robot_goal_dist is None else robot_goal_dist
        open_before = goal_live & ~reached_before
        if shaping_target == "goals":       # Phi = -sum over open goals of the nearest robot's distance
            phi0 = -ordered_sum(np.where(open_before, nearest(D0), 0.0))
            phi1 = -ordered_sum(np.where(open_now, nearest(D1), 0.0))
            progress = phi1 - phi0
        else:                               # per robot, towards one goal open before the decision
            if shaping_target == "nearest":
                target = np.where(open_before[:, None, :], D0, np.inf).argmin(2)          # (E, R)
            else:
                target = greedy_matching(D0, robot_live, open_before)
            target = np.maximum(target, 0)
            d0 = np.take_along_axis(D0, target[..., None], 2)[..., 0]
            d1 = np.take_along_axis(D1, target[..., None], 2)[..., 0]
            progress = ordered_sum(np.where(robot_live, d0 - d1, 0.0)) / n_robots
        t["shaping_progress"] = sc["shaping_progress"] * progress
        t["shaping_goal"] = sc["shaping_goal"] * np.count_nonzero(reached_now & ~reached_before & goal_live,
                                                                  axis=1).astype(np.float64)
    return t


def reward_terms(robot_pos, robot_vel, goals, reached_before, reached_now, collided, success, dt=0.1,
                 scales=None, shaping=True, robot_pos_before=None, robot_goal_dist=None, shaping_target="goals",
                 reward_form="paper", gamma=0.99):
    """Team reward terms of one decision, already multiplied by their scales.

    robot_pos (R, 2) m and robot_vel (R, 2) m/s world frame after the decision,
    goals (G, 2) m, reached_before/reached_now (G,) bool, collided (R,) bool,
    success bool, robot_pos_before (R, 2) m (needed for the progress shaping).
    ``robot_goal_dist``: None for straight-line progress shaping, or a pair
    ``(before (R, G), now (R, G))`` of robot-to-goal path lengths (m) -- the
    geodesic field of ``shaping_metric="geodesic"``. ``shaping_target``: what
    ``shaping_progress`` measures progress towards (module docstring).
    ``reward_form``: ``"paper"`` (the table's per-decision terms),
    ``"potential"`` or ``"offset"`` (the same terms without the reward for
    lingering; module docstring); ``gamma``: the discount the potential form
    is written for.
    Returns a dict term -> float; the reward is the sum of its values. (One
    env of :func:`reward_terms_batch`.)
    """
    robot_pos = np.asarray(robot_pos, dtype=np.float64)
    R, G = len(robot_pos), len(goals)
    one = lambda x: None if x is None else np.asarray(x)[None]         # noqa: E731  add the env axis
    t = reward_terms_batch(one(robot_pos), one(robot_vel), np.ones((1, R), bool), one(goals),
                           np.ones((1, G), bool), one(reached_before), one(reached_now), one(collided),
                           np.array([bool(success)]), dt, scales, shaping, one(robot_pos_before),
                           None if robot_goal_dist is None else tuple(one(x) for x in robot_goal_dist),
                           shaping_target, reward_form, gamma)
    return {k: float(v[0]) for k, v in t.items()}


def state_dim(history_steps=3):
    """Length of one robot's shared state vector: 7 + 2 * history_steps."""
    return 7 + 2 * int(history_steps)


def state_slices(history_steps=3):
    """Field -> slice of a shared state vector (layout of :func:`robot_states`)."""
    H = int(history_steps)
    return {"pos": slice(0, 2), "yaw": slice(2, 3), "vel": slice(3, 5),
            "past_pos": slice(5, 5 + 2 * H), "short_goal": slice(5 + 2 * H, 7 + 2 * H)}


def robot_states(pos, yaw, vel, hist, short_goal_w, history_steps, history_stride):
    """The state vector each robot shares (what a deployed robot publishes to the hub).

    pos (R, 2) m, yaw (R,) rad, vel (R, 2) m/s, short_goal_w (R, 2) m, all world
    frame; hist (T, R, 2) m the position history of the robots, one row per
    decision, newest last, T >= H * stride + 1. Returns (R, 7 + 2H) float64:
    ``[x, y, yaw, vx, vy, past_1 (2), ..., past_H (2), goal_x, goal_y]`` with
    ``past_k`` the position ``k * history_stride`` decisions ago (see
    :func:`state_slices`). Values are copied, never recomputed, so a state
    carries exactly the env's numbers.
    """
    H, stride = int(history_steps), int(history_stride)
    pos = np.asarray(pos, dtype=np.float64)
    R = len(pos)
    out = np.empty((R, state_dim(H)))
    out[:, 0:2], out[:, 2], out[:, 3:5] = pos, yaw, vel
    if H:
        past = np.asarray(hist)[-1 - stride * np.arange(1, H + 1)]          # (H, R, 2)
        out[:, 5:5 + 2 * H] = past.transpose(1, 0, 2).reshape(R, 2 * H)
    out[:, 5 + 2 * H:7 + 2 * H] = short_goal_w
    return out


def neighbor_features(ego, others, history_steps, comm_radius=None):
    """Neighbour entities from shared states: the ``neighbors`` rows of the observation.

    ego (A, S) each ego robot's own state, others (A, K, S) the states of the
    K robots ego ``a`` sees (S = 7 + 2H, layout :func:`robot_states`, world
    frame). Returns ``features (A, K, 8 + 2H)`` in each ego's body frame --
    relative position (2, m), relative heading (cos, sin) (2), relative
    velocity ``R_a^T (v_j - v_a)`` (2, m/s), the neighbour's past positions
    relative to the ego's *current* pose (2H, m), the neighbour's short goal
    relative to the ego (2, m) -- and ``mask (A, K)`` bool: with
    ``comm_radius`` (m) set, neighbours farther away are False and their rows
    zero. Element-wise arithmetic only, so a row does not depend on the other
    rows (one robot computing its own row gets the env's numbers bit for bit).
    """
    H = int(history_steps)
    ego, others = np.asarray(ego, dtype=np.float64), np.asarray(others, dtype=np.float64)
    A, K = others.shape[0], others.shape[1]
    S = state_dim(H)
    if ego.shape != (A, S) or others.shape != (A, K, S):
        raise ValueError(f"neighbor_features: ego must be (A, {S}) and others (A, K, {S}) for "
                         f"history_steps={H}, got {ego.shape} and {others.shape}")
    p, yaw, v = ego[:, 0:2], ego[:, 2], ego[:, 3:5]
    c, s = np.cos(yaw), np.sin(yaw)

    def to_body(out, vec):
        write_in_body_frames(out, vec, c, s)

    nb = np.empty((A, K, 8 + 2 * H))
    mask = np.ones((A, K), dtype=bool)
    if K == 0:
        return nb, mask
    rel = others[..., 0:2] - p[:, None, :]
    to_body(nb[..., 0:2], rel)
    dyaw = others[..., 2] - yaw[:, None]
    nb[..., 2], nb[..., 3] = np.cos(dyaw), np.sin(dyaw)
    to_body(nb[..., 4:6], others[..., 3:5] - v[:, None, :])
    if H:        # positions k * stride decisions ago, relative to the ego's current pose
        rel_h = others[..., 5:5 + 2 * H].reshape(A, K, H, 2) - p[:, None, None, :]   # (A, K, H, 2)
        to_body(nb[..., 6:6 + 2 * H].reshape(A, K, H, 2), rel_h)
    to_body(nb[..., 6 + 2 * H:8 + 2 * H], others[..., 5 + 2 * H:7 + 2 * H] - p[:, None, :])
    if comm_radius is not None:
        mask = np.hypot(rel[..., 0], rel[..., 1]) <= comm_radius
        nb[~mask] = 0.0
    return nb, mask


class NavigationEnv:
    """The MRMG navigation task; see the module docstring for spaces and rewards.

    Options: ``n_robots``/``n_goals`` int or inclusive (min, max) range drawn per
    episode (1-4 by default; up to 10 allowed at evaluation), ``terrain`` one of
    :data:`TERRAINS` or ``"curriculum"`` (levels of :data:`sim.terrains.CURRICULUM`),
    ``difficulty`` in [0, 1], ``local_map`` in ``{"coarse", "full", "none"}``,
    ``history_steps``/``history_stride`` for neighbour history, ``comm_radius``
    (m, None = all), ``time_limit_s``, ``shaping`` bool, ``reward_scales`` dict,
    ``record`` (keep snapshots for :meth:`render`), ``curriculum_level`` start,
    ``shaping_metric`` ``"euclidean"`` or ``"geodesic"`` (progress shaping distance),
    ``shaping_target`` ``"goals"``, ``"nearest"`` or ``"matching"`` (what it measures
    progress towards; module docstring).
    """

    task = "navigation"
    decimation = 5                                   # physics steps per decision
    goal_radius = 0.5

    def __init__(self, n_robots=(1, 4), n_goals=(1, 4), terrain="open", seed=None, difficulty=0.5,
                 local_map="coarse", history_steps=3, history_stride=5, comm_radius=None,
                 time_limit_s=45.0, shaping=True, reward_scales=None, record=True,
                 curriculum_level=0, shaping_metric="euclidean", shaping_target="goals",
                 reward_form="paper", reward_gamma=0.99):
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
        if shaping_metric not in SHAPING_METRICS:
            raise ValueError(f"shaping_metric must be one of {SHAPING_METRICS}, got {shaping_metric!r}")
        if reward_form not in REWARD_FORMS:
            raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
        if not 0.0 < float(reward_gamma) <= 1.0:
            raise ValueError(f"reward_gamma must be in (0, 1], got {reward_gamma!r}")
        if not 0 <= int(curriculum_level) < len(CURRICULUM):
            raise ValueError(f"curriculum_level must be in [0, {len(CURRICULUM) - 1}], got {curriculum_level!r}")
        self.terrain, self.difficulty = terrain, float(difficulty)
        self.map_stride = MAP_MODES[local_map]
        self.H, self.stride = int(history_steps), int(history_stride)
        self.comm_radius = None if comm_radius is None else float(comm_radius)
        self.time_limit_s, self.shaping = float(time_limit_s), bool(shaping)
        self.shaping_metric, self.shaping_target = shaping_metric, shaping_target
        self.reward_form, self.reward_gamma = reward_form, float(reward_gamma)
        self._field = None                       # GeodesicField of the episode (geodesic shaping only)
        self.scales = dict(DEFAULT_SCALES, **(reward_scales or {}))
        self.record, self.level = bool(record), int(curriculum_level)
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
        self._others = others_index(R)
        self.reached = np.zeros(G, dtype=bool)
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
        a = np.asarray(actions, dtype=np.float64) if not isinstance(actions, np.ndarray) else actions
        if a.shape != (self.n_agents, 2):
            raise ValueError(f"actions must have shape ({self.n_agents}, 2) (n_agents, action_dim), "
                             f"got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, got {a!r}")
        return a.astype(np.float64, copy=False)

    def step(self, actions, observe=True):
        """actions (A, 2) base-frame target positions (m) -> obs, reward (A,), terminated (A,), truncated (A,), info.

        ``observe=False`` returns ``None`` for obs (a batch computes the
        observations of all its envs at once with :func:`observe_batch`).
        One env of :func:`step_batch`, so a batch and a lone env step alike.
        """
        level = self.level
        r, success, truncated, terms = step_batch([self], [actions])
        r, success, truncated = float(r[0]), bool(success[0]), bool(truncated[0])
        info = {"success": success, "completion_time_s": self.completion_time_s,
                "goals_reached": int(self.reached.sum()), "n_goals": self.n_goals,
                "n_robots": self.n_agents, "time_s": self.steps * self.dt, "terrain": self.current_terrain,
                "level": level, "collisions": self.collisions,
                "reward_terms": {k: float(v[0]) for k, v in terms.items()}}
        A = self.n_agents
        return (self._obs() if observe else None, np.full(A, r), np.full(A, success), np.full(A, truncated), info)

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
            if success:
                self.level = min(self.level + 1, len(CURRICULUM) - 1)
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
        w, A, G = self.world, self.n_agents, self.n_goals
        p, yaw, v = w.robot_pos, w.robot_yaw, w.robot_vel
        c, s = np.cos(yaw), np.sin(yaw)

        def to_body(out, vec):
            write_in_body_frames(out, vec, c, s)

        local = np.empty((A, self.local_dim))
        to_body(local[:, 0:2], v)
        local[:, 2] = w.robot_omega
        to_body(local[:, 3:5], self.short_goal_w - p)
        local[:, 5] = 1.0 - self.steps / self.max_steps
        if self.n_map:
            local[:, 6:] = w.local_map(self.map_stride).reshape(A, -1)
        states = self.robot_states()                                 # (A, 7 + 2H) world frame
        nb, nb_mask = neighbor_features(states, states[self._others], self.H, self.comm_radius)
        gl = np.empty((A, G, 6))
        to_body(gl[..., 0:2], self.goals[None, :, :] - p[:, None, :])
        dist = np.hypot(gl[..., 0], gl[..., 1])
        gl[..., 2] = dist
        gl[..., 3:5] = gl[..., 0:2] / np.maximum(dist, 1e-9)[..., None]
        gl[..., 5] = self.reached[None, :]
        return {"local": local, "neighbors": nb, "neighbors_mask": nb_mask,
                "goals": gl, "goals_mask": np.ones((A, G), dtype=bool)}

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


@functools.lru_cache(maxsize=None)
def others_index(n):
    """(n, n - 1) int: row i lists the robots other than i, in index order (the neighbour order)."""
    out = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.intp).reshape(n, n - 1)
    out.flags.writeable = False                    # shared between calls
    return out


def observe_batch(envs, slots, n_neighbors, n_goals):
    """The observations of several envs at once, in the slot layout of :class:`sim.vec.VecEnv`.

    ``envs`` NavigationEnvs with the same observation layout, each with at
    most ``slots`` robots; env ``e`` owns rows ``e * slots ...``. Entity axes
    are padded to ``n_neighbors`` (>= max robots - 1) and ``n_goals`` (>= max
    goals). Returns the batch dict (``local (E*slots, L)``, ``agent_mask``,
    ``neighbors (E*slots, n_neighbors, 8 + 2H)`` + mask, ``goals (E*slots,
    n_goals, 6)`` + mask), zeros in every padded row and entity.

    Bit for bit the rows of :meth:`NavigationEnv._obs`: every quantity is the
    same element-wise arithmetic on the same numbers, only laid out over all
    envs' robots at once (the test ``test_observe_batch_matches_per_env_obs``).
    """
    E, M = len(envs), int(slots)
    e0 = envs[0]
    H, stride, L = e0.H, e0.stride, e0.local_dim
    T = H * stride + 1
    worlds = [env.world for env in envs]
    live = np.arange(M) < np.array([env.n_agents for env in envs])[:, None]             # (E, M)
    goal_live = np.arange(n_goals) < np.array([env.n_goals for env in envs])[:, None]   # (E, n_goals)
    pos, yaw, vel, omega = (_padded(live, [getattr(w, k) for w in worlds])
                            for k in ("robot_pos", "robot_yaw", "robot_vel", "robot_omega"))
    short = _padded(live, [env.short_goal_w for env in envs])
    hist = _padded(live, [env.hist[-T:].transpose(1, 0, 2) for env in envs]).transpose(2, 0, 1, 3)  # (T, E, M, 2)
    frac = _padded(live, [np.full(env.n_agents, 1.0 - env.steps / env.max_steps) for env in envs])
    goals, reached = _padded(goal_live, [env.goals for env in envs]), _padded(goal_live, [env.reached for env in envs])
    local = np.zeros((E, M, L))
    if e0.n_map:
        local[live, 6:] = local_maps(worlds, e0.map_stride).reshape(-1, e0.n_map)
    N = E * M
    c, s = np.cos(yaw).reshape(N), np.sin(yaw).reshape(N)
    local = local.reshape(N, L)
    write_in_body_frames(local[:, 0:2], vel.reshape(N, 2), c, s)
    local[:, 2] = omega.reshape(N)
    write_in_body_frames(local[:, 3:5], (short - pos).reshape(N, 2), c, s)
    local[:, 5] = frac.reshape(N)
    states = robot_states(pos.reshape(N, 2), yaw.reshape(N), vel.reshape(N, 2), hist.reshape(T, N, 2),
                          short.reshape(N, 2), H, stride).reshape(E, M, -1)
    others = others_index(M)
    S = states.shape[2]
    nb, nb_mask = neighbor_features(states.reshape(N, S), states[:, others].reshape(N, M - 1, S), H,
                                    e0.comm_radius)
    # neighbour k of a live ego is live iff k < (robots of its env) - 1: others are in index order
    real = (np.arange(M - 1)[None, None, :] < (live.sum(1) - 1)[:, None, None]) & live[:, :, None]
    nb_mask &= real.reshape(N, M - 1)
    nb[~nb_mask] = 0.0
    K = int(n_neighbors)
    if K > M - 1:
        nb = np.concatenate([nb, np.zeros((N, K - (M - 1), nb.shape[2]))], 1)
        nb_mask = np.concatenate([nb_mask, np.zeros((N, K - (M - 1)), dtype=bool)], 1)
    nb, nb_mask = nb[:, :K], nb_mask[:, :K]
    gl = np.empty((E, M, n_goals, 6))
    gl_flat = gl.reshape(N, n_goals, 6)
    write_in_body_frames(gl_flat[..., 0:2], (goals[:, None, :, :] - pos[:, :, None, :]).reshape(N, n_goals, 2), c, s)
    dist = np.hypot(gl[..., 0], gl[..., 1])
    gl[..., 2] = dist
    gl[..., 3:5] = gl[..., 0:2] / np.maximum(dist, 1e-9)[..., None]
    gl[..., 5] = reached[:, None, :]
    gl_mask = (live[:, :, None] & goal_live[:, None, :]).reshape(N, n_goals)
    gl_flat[~gl_mask] = 0.0
    local[~live.reshape(N)] = 0.0
    return {"local": local, "agent_mask": live.reshape(N), "neighbors": nb, "neighbors_mask": nb_mask,
            "goals": gl_flat, "goals_mask": gl_mask}


def _padded(mask, rows):
    """Per-env arrays ``rows[e] (n_e, ...)`` zero-padded into one ``(E, K, ...)`` array.

    ``mask (E, K)`` bool (or ``(E, K, K2)`` for rows raveled from ``(n_e, n2_e)``)
    is True at the entries env ``e`` fills, in C order.
    """
    cat = np.concatenate(rows)
    if len(cat) == mask.size:                   # no padding: the stacked rows are the array
        return cat.reshape(mask.shape + cat.shape[1:])
    out = np.zeros(mask.shape + cat.shape[1:], dtype=cat.dtype)
    out[mask] = cat
    return out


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
    same = (e0.dt, e0.scales, e0.shaping, e0.shaping_metric, e0.shaping_target, e0.reward_form, e0.reward_gamma)
    for env, a in zip(envs, actions):
        if env.world is None or env.done:
            raise ValueError("episode not started or already ended: call reset()")
        if (env.dt, env.scales, env.shaping, env.shaping_metric, env.shaping_target, env.reward_form,
                env.reward_gamma) != same:
            raise ValueError("step_batch: the envs must share dt, reward scales and shaping options")
        env.check_actions(a)
    E = len(envs)
    R, G = max(env.n_agents for env in envs), max(env.n_goals for env in envs)
    live = np.arange(R) < np.array([env.n_agents for env in envs])[:, None]             # (E, R) real robots
    goal_live = np.arange(G) < np.array([env.n_goals for env in envs])[:, None]         # (E, G) real goals
    worlds = [env.world for env in envs]
    pos0 = _padded(live, [w.robot_pos for w in worlds])                                 # before the decision
    goals, reached0 = _padded(goal_live, [env.goals for env in envs]), _padded(goal_live, [env.reached for env in envs])
    collided = _padded(live, _begin_steps(envs, actions))
    pos, vel, yaw = (_padded(live, [getattr(w, k) for w in worlds]) for k in ("robot_pos", "robot_vel", "robot_yaw"))
    touched = (goal_touch_distance(pos, yaw, goals) <= NavigationEnv.goal_radius) & live[:, :, None]
    reached = (reached0 | touched.any(1)) & goal_live
    success = (reached | ~goal_live).all(1)
    robot_goal_dist = None
    if e0._field is not None:                 # robot-to-goal path lengths, before / now
        pairs = live[:, :, None] & goal_live[:, None, :]
        before = _padded(pairs, [env._path_d.ravel() for env in envs])
        for env, d in zip(envs, distances([env._field for env in envs], [w.robot_pos for w in worlds])):
            env._path_d = d
        now = _padded(pairs, [env._path_d.ravel() for env in envs])
        robot_goal_dist = (before, now)
    terms = reward_terms_batch(pos, vel, live, goals, goal_live, reached0, reached, collided, success,
                               e0.dt, e0.scales, e0.shaping, pos0, robot_goal_dist, e0.shaping_target,
                               e0.reward_form, e0.reward_gamma)
    reward = sum(terms.values())
    truncated = np.zeros(E, bool)
    for e, env in enumerate(envs):
        env.reached = reached[e, :env.n_goals].copy()
        truncated[e] = env._end_step(float(reward[e]), bool(success[e]))
    return reward, success, truncated, terms
