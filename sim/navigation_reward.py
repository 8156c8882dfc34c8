"""The team reward of the navigation task (paper §III-D, Table "Rewards"), and the shaping added to it.

Used by :func:`sim.navigation.step_batch`; every name here is also importable
from :mod:`sim.navigation`. All functions work on padded batches of envs
(:func:`reward_terms_batch`); :func:`reward_terms` is the one-env case.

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

``reward_form="complete"`` keeps the table's per-decision wage and closes the
loophole at its end instead:

- ``distance`` [5]: sum over goals of ``exp(-d^2)`` for unreached goals and 1
  (as at ``d = 0``) for reached ones, so touching a goal never lowers it;
- ``motion`` [1]: the table's ``mean clip(|v|, 0, 1)``;
- ``completion`` (on success only): what the two terms' maximum,
  ``dt * (5 * n_goals + 1)`` per decision, would pay over the decisions left
  in the episode, discounted with ``gamma``:
  ``dt (5 n_goals + 1) * gamma (1 - gamma^N) / (1 - gamma)``, ``N`` decisions
  left after this one. Success is then the best way to spend the time left,
  and the wage early in an episode (all that exploration sees) is the table's.

``reward_form="capped"`` keeps the table's wage and bounds it instead: each
goal pays at most ``distance_cap_s`` seconds' worth of it (the env keeps, per
goal, what it has paid so far), and touching the goal pays what is left of that
budget at once:

- ``distance`` [5]: per open goal ``min(dt exp(-d^2), cap - paid)``; on the
  decision a goal is reached, ``cap - paid``; afterwards nothing. Every goal
  pays ``cap`` in total if it is reached, less if not, so lingering near a goal
  can only delay its pay, and until the budget runs out (1 s on the goal, about
  the whole of a straight 1 m/s approach from 2 m with the default
  ``cap = 1 s``) the pay per decision is the table's;
- ``motion`` [1]: the table's ``mean clip(|v|, 0, 1)``, whose discounted sum
  over any time left is below ``0.1 gamma / (1 - gamma)`` (9.9 at
  ``gamma = 0.99``), less than the termination bonus (10) that finishing pays.

The paid-so-far amounts are not in the observation: the reward depends on the
episode's history through them, by at most ``5 cap`` per goal.

In the potential, offset and complete forms every other term is already a
one-off or <= 0, and in the capped form the one wage left (``motion``) is worth
less than the termination bonus, so with time-outs treated as terminal, ending
an episode by success is worth more than any way of lingering, for any time
left (``tests/test_sim_navigation.py`` checks each form). The environment's
default stays the table as written. With 16 envs, the first three forms
learned far more slowly than the table's (0-4 % cross-corridor validation
after 200-400 iterations where the table's form had 62-92 %,
``reports/navigation/learner.md``). With 64 envs and 16 minibatches the
potential form learns later than the table's (first 90 % validation at
4.0-5.5 M agent-steps against 2.5 M) but holds to 20 M, where the table's
form learns the loophole; the capped form learns as early as the table's
(1.5-2.0 M, three seeds) and holds too (rounds 19-20), so it is the
default of ``multientity train navigation`` (``multientity/cmd_train.py``).

``time`` [0, off by default; per second, e.g. ``--reward-scale time=-1``]: ``dt`` every
decision, in every form; with a negative scale each second the episode runs costs the same,
so finishing sooner pays and lingering costs. Not in the paper's table: the ``motion`` cost
of the fixed forms is zero for a robot driving at 1 m/s or faster, so apart from the
discount nothing charges a team that drives the long way round. Measured, a cost of 1 per
second in round 10's second stage made the team slower, not faster
(``reports/navigation/learner.md``, round 11); no shipped policy uses it.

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
  open before the decision), ``"matching"`` (towards the goal the greedy
  robot-goal matching of :func:`greedy_matching` gives the robot, recomputed
  every decision) or ``"matching_held"`` (the same matching, but each robot
  keeps its goal until that goal is reached, by any robot: the matching is
  computed on the episode's first decision and again, for the whole team,
  on the first decision after a robot's goal closes; the env holds it). With
  the per-decision matching, robots that start side by side swap targets
  as they move (the diagonal goal's robot of the cross-corridor test 1.4-2.8
  times before the team's first goal, ``reports/navigation/learner.md``,
  round 22); the held matching pays each robot for one goal until it is
  taken. Measured with the own credit (round 23): as steady in training,
  no faster at the test, so no shipped policy uses it. With
  ``"goals"``, a robot that is nearest to several goals in different
  directions gains nothing by heading for any one of them (the sum of its
  distances is smallest between them); the per-robot targets have no such
  stationary point.
  ``shaping_credit``: ``"team"`` (the default; every robot gets the mean
  over robots of the per-robot progress) or ``"own"`` (per-robot targets
  only: each robot gets its own progress, so the mean over the team, and so
  the team's total, is unchanged; the term, and the reward, is then one value
  per robot). With the team credit a robot's own progress reaches it divided
  by the team size and mixed with its teammates'.
- ``shaping_goal`` [1]: +1 per goal newly reached.
"""

from __future__ import annotations

import numpy as np

DEFAULT_SCALES = {"termination": 10.0, "distance": 5.0, "motion": 1.0, "neighbor": -1.0,
                  "collision": -2.0, "shaping_progress": 1.0, "shaping_goal": 1.0, "time": 0.0}
FAITHFUL = ("termination", "distance", "motion", "neighbor", "collision")
SHAPING_METRICS = ("euclidean", "geodesic")
# m, wall inflation of the geodesic shaping grid: 0, not sim.geodesic's INFLATE (0.45 m, the baseline's),
# so the 1.4 m doors of the hardest rooms stay open (sim/geodesic.py; the door test reads this value)
SHAPING_INFLATE = 0.0
SHAPING_TARGETS = ("goals", "nearest", "matching", "matching_held")
SHAPING_CREDITS = ("team", "own")
REWARD_FORMS = ("paper", "potential", "offset", "complete", "capped")


def ordered_sum(x):
    """Sum over the last axis, left to right: ``(..., n) -> (...)``.

    Padded entries are 0.0, and adding 0.0 leaves a float unchanged, so a
    row's sum does not depend on how much padding follows it (numpy's
    pairwise ``sum`` regroups from 8 elements on). It stays instead of
    ``np.sum`` for bit-reproduction: an env's reward is the same alone and in
    any padded batch.
    """
    out = np.zeros(x.shape[:-1])
    for k in range(x.shape[-1]):
        out = out + x[..., k]
    return out


def discounted_rest(gamma, decisions_left):
    """``sum_{k=1}^{N} gamma^k`` for ``N = decisions_left`` (array, clipped at 0): what 1 per decision
    would pay over the decisions left after this one -- the complete forms' success payment per unit."""
    left = np.maximum(np.asarray(decisions_left, dtype=np.float64), 0.0)
    return gamma * (1.0 - gamma ** left) / (1.0 - gamma) if gamma < 1.0 else left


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


def _nearest(D, robot_live):
    """(E, G) distance from each goal to its nearest live robot; D (E, R, G), robot_live (E, R)."""
    return np.where(robot_live[:, :, None], D, np.inf).min(1)


def reward_terms_batch(robot_pos, robot_vel, robot_live, goals, goal_live, reached_before, reached_now,
                       collided, success, dt=0.1, scales=None, shaping=True, robot_pos_before=None,
                       robot_goal_dist=None, shaping_target="goals", reward_form="paper", gamma=0.99,
                       decisions_left=None, distance_paid=None, distance_cap_s=1.0, shaping_credit="team",
                       held_matching=None):
    """Team reward terms of one decision for E envs at once, padded: each term (E,), but
    ``shaping_progress`` (E, R) with ``shaping_credit="own"`` (0 for padded robots).

    robot_pos, robot_vel, robot_pos_before (E, R, 2) world frame (m, m/s) with
    robot_live (E, R) bool marking real robots; goals (E, G, 2) m with
    goal_live (E, G); reached_before/reached_now (E, G) bool; collided (E, R)
    bool; success (E,) bool; robot_goal_dist None (straight-line distances)
    or ``(before (E, R, G), now (E, R, G))`` robot-to-goal distances (m), e.g.
    geodesic; decisions_left (E,) int, the decisions an env has left after
    this one (needed for ``reward_form="complete"``); distance_paid (E, G)
    float, the ``distance`` pay (s, before its scale) each goal has given so
    far, needed for ``reward_form="capped"`` and **updated in place** by this
    decision's pay, with distance_cap_s (s) its budget per goal; held_matching (E, R)
    int, each robot's held goal (-1: none yet), needed for
    ``shaping_target="matching_held"`` and **updated in place**. Padded robots and goals may hold anything. See
    :func:`reward_terms` for the terms, ``shaping_target``, ``reward_form``,
    ``gamma`` and ``shaping_credit``.
    """
    if reward_form not in REWARD_FORMS:
        raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
    check_shaping_credit(shaping_credit, shaping_target)
    sc = DEFAULT_SCALES if not scales else dict(DEFAULT_SCALES, **scales)
    n_robots = robot_live.sum(1)                                       # (E,)

    def euclid(p):         # (E, R, G) distance from each robot centre to each goal
        d = goals[:, None, :, :] - p[:, :, None, :]
        return np.sqrt((d * d).sum(-1))
    E1 = euclid(robot_pos)                                             # (E, R, G), used twice below
    dist = _nearest(E1, robot_live)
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
    elif reward_form == "complete":  # reached goals pay as at d = 0; success pays the discounted rest
        if decisions_left is None:
            raise ValueError("decisions_left is required when reward_form='complete'")
        distance = dt * ordered_sum(np.where(goal_live, np.where(reached_now, 1.0, np.exp(-dist ** 2)), 0.0))
        wage = dt * (sc["distance"] * goal_live.sum(1) + sc["motion"])             # (E,) the maximum per decision
        completion = np.where(success, wage * discounted_rest(gamma, decisions_left), 0.0)
    elif reward_form == "capped":   # the table's wage, at most distance_cap_s per goal; a touch pays the rest
        if distance_paid is None:
            raise ValueError("distance_paid is required when reward_form='capped'")
        rest = np.maximum(distance_cap_s - distance_paid, 0.0)                       # (E, G) s
        newly = reached_now & ~reached_before & goal_live
        pay = np.where(open_now, np.minimum(dt * np.exp(-dist ** 2), rest), np.where(newly, rest, 0.0))
        distance_paid += pay
        distance = ordered_sum(pay)
    else:   # "potential": gamma Phi(s') - Phi(s), Phi = sum over goals of (1 if reached else exp(-d^2))
        if robot_pos_before is None:
            raise ValueError("robot_pos_before is required when reward_form='potential'")
        dist0 = _nearest(euclid(robot_pos_before), robot_live)
        phi0 = ordered_sum(np.where(goal_live, np.where(reached_before, 1.0, np.exp(-dist0 ** 2)), 0.0))
        phi1 = ordered_sum(np.where(goal_live, np.where(reached_now, 1.0, np.exp(-dist ** 2)), 0.0))
        distance = gamma * phi1 - phi0
        motion = motion - 1.0                  # <= 0: slowness costs, moving earns nothing to keep
    t = {"termination": sc["termination"] * success.astype(np.float64),
         "distance": sc["distance"] * distance,
         "motion": sc["motion"] * dt * motion,
         "neighbor": sc["neighbor"] * dt * (np.count_nonzero(close, axis=1) / n_robots),
         "collision": sc["collision"] * dt * np.count_nonzero(collided & robot_live, axis=1) / n_robots}
    if reward_form == "complete":
        t["completion"] = completion
    if sc["time"]:        # a cost per second of the episode (off by default): only success ends one early
        t["time"] = np.full(len(success), sc["time"] * dt)
    if shaping:
        if robot_pos_before is None:
            raise ValueError("robot_pos_before is required when shaping=True")
        D0, D1 = (euclid(robot_pos_before), E1) if robot_goal_dist is None else robot_goal_dist
        t["shaping_progress"] = sc["shaping_progress"] * _progress(D0, D1, robot_live, goal_live & ~reached_before,
                                                                   open_now, shaping_target, shaping_credit,
                                                                   held_matching)
        t["shaping_goal"] = sc["shaping_goal"] * np.count_nonzero(reached_now & ~reached_before & goal_live,
                                                                  axis=1).astype(np.float64)
    return t


def check_shaping_credit(shaping_credit, shaping_target):
    """ValueError unless ``shaping_credit`` is one of :data:`SHAPING_CREDITS` and fits ``shaping_target``."""
    if shaping_credit not in SHAPING_CREDITS:
        raise ValueError(f"shaping_credit must be one of {SHAPING_CREDITS}, got {shaping_credit!r}")
    if shaping_credit == "own" and shaping_target == "goals":
        raise ValueError("shaping_credit='own' needs a per-robot shaping_target ('nearest', 'matching' or "
                         "'matching_held'): the 'goals' potential is the team's")


def hold_matching(held, dist, robot_live, goal_open):
    """Update ``held (E, R)`` int in place: the goal each robot keeps (``shaping_target="matching_held"``).

    An env's row is recomputed with :func:`greedy_matching` on dist (E, R, G) m
    when one of its live robots has no goal yet (-1) or its goal is no longer
    open (goal_open (E, G) bool); other rows stay. Returns ``held``.
    """
    live_goal = np.take_along_axis(goal_open, np.maximum(held, 0), 1)              # (E, R) its goal still open
    redo = (robot_live & ((held < 0) | ~live_goal)).any(1)                         # (E,)
    if redo.any():
        held[redo] = greedy_matching(dist[redo], robot_live[redo], goal_open[redo])
    return held


def _progress(D0, D1, robot_live, open_before, open_now, shaping_target, shaping_credit="team", held=None):
    """The ``shaping_progress`` term before its scale: (E,) m, or (E, R) m with ``shaping_credit="own"``.

    D0, D1 (E, R, G) robot-to-goal distances (m) before / after the decision;
    robot_live (E, R), open_before / open_now (E, G) bool (real and unreached);
    held (E, R) int, the held matching (``"matching_held"`` only; updated in place).
    """
    if shaping_target not in SHAPING_TARGETS:
        raise ValueError(f"shaping_target must be one of {SHAPING_TARGETS}, got {shaping_target!r}")
    if shaping_target == "goals":       # Phi = -sum over open goals of the nearest robot's distance
        phi0 = -ordered_sum(np.where(open_before, _nearest(D0, robot_live), 0.0))
        phi1 = -ordered_sum(np.where(open_now, _nearest(D1, robot_live), 0.0))
        return phi1 - phi0
    # per robot, towards one goal open before the decision
    if shaping_target == "nearest":
        target = np.where(open_before[:, None, :], D0, np.inf).argmin(2)          # (E, R)
    elif shaping_target == "matching":
        target = greedy_matching(D0, robot_live, open_before)
    else:
        if held is None:
            raise ValueError("held_matching is required when shaping_target='matching_held'")
        target = hold_matching(held, D0, robot_live, open_before)
    target = np.maximum(target, 0)
    d0 = np.take_along_axis(D0, target[..., None], 2)[..., 0]
    d1 = np.take_along_axis(D1, target[..., None], 2)[..., 0]
    own = np.where(robot_live, d0 - d1, 0.0)                                          # (E, R)
    return own if shaping_credit == "own" else ordered_sum(own) / robot_live.sum(1)


def reward_terms(robot_pos, robot_vel, goals, reached_before, reached_now, collided, success, dt=0.1,
                 scales=None, shaping=True, robot_pos_before=None, robot_goal_dist=None, shaping_target="goals",
                 reward_form="paper", gamma=0.99, decisions_left=None, distance_paid=None, distance_cap_s=1.0,
                 shaping_credit="team", held_matching=None):
    """Team reward terms of one decision, already multiplied by their scales.

    robot_pos (R, 2) m and robot_vel (R, 2) m/s world frame after the decision,
    goals (G, 2) m, reached_before/reached_now (G,) bool, collided (R,) bool,
    success bool, robot_pos_before (R, 2) m (needed for the progress shaping).
    ``robot_goal_dist``: None for straight-line progress shaping, or a pair
    ``(before (R, G), now (R, G))`` of robot-to-goal path lengths (m) -- the
    geodesic field of ``shaping_metric="geodesic"``. ``shaping_target``: what
    ``shaping_progress`` measures progress towards (module docstring).
    ``reward_form``: ``"paper"`` (the table's per-decision terms),
    ``"potential"``, ``"offset"``, ``"complete"`` or ``"capped"`` (the same terms without the reward for
    lingering; module docstring); ``gamma``: the discount the potential form
    and the complete form are written for; ``decisions_left`` (int) the
    decisions left in the episode after this one (complete form);
    ``distance_paid`` a float array (G,) of what each goal's ``distance`` term
    has paid so far (s, before its scale), updated in place, and
    ``distance_cap_s`` its budget per goal (capped form); ``shaping_credit``
    ``"team"`` or ``"own"`` (module docstring); ``held_matching`` an int array
    (R,) of each robot's held goal (-1: none yet), updated in place
    (``shaping_target="matching_held"``).
    Returns a dict term -> float, but ``shaping_progress`` an (R,) array with
    ``shaping_credit="own"``; the reward is the sum of its values (per robot
    with the own credit). (One env of :func:`reward_terms_batch`.)
    """
    robot_pos = np.asarray(robot_pos, dtype=np.float64)
    R, G = len(robot_pos), len(goals)
    one = lambda x: None if x is None else np.asarray(x)[None]         # noqa: E731  add the env axis
    paid = None if distance_paid is None else np.array(distance_paid, dtype=np.float64)[None]
    held = None if held_matching is None else np.array(held_matching, dtype=np.intp)[None]
    t = reward_terms_batch(one(robot_pos), one(robot_vel), np.ones((1, R), bool), one(goals),
                           np.ones((1, G), bool), one(reached_before), one(reached_now), one(collided),
                           np.array([bool(success)]), dt, scales, shaping, one(robot_pos_before),
                           None if robot_goal_dist is None else tuple(one(x) for x in robot_goal_dist),
                           shaping_target, reward_form, gamma,
                           None if decisions_left is None else np.array([decisions_left]), paid, distance_cap_s,
                           shaping_credit, held)
    if distance_paid is not None:
        distance_paid[...] = paid[0]
    if held_matching is not None:
        held_matching[...] = held[0]
    return {k: float(v[0]) if v.ndim == 1 else v[0].copy() for k, v in t.items()}


