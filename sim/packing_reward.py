"""The box-packing task's team reward (:mod:`sim.packing`; its module docstring lists the terms).

Paper Table "Rewards", rows "Box Packing": termination 5, progress 0.25,
box velocity 0.1, box position 0.5, neighbour distance -1; per-decision terms
times ``dt``. ``reward_form="paper"`` is the table as written; ``"offset"``
subtracts each per-decision term's maximum so every one is <= 0 (no reward
for lingering); ``"complete"`` keeps the table's per-decision terms and, on
success, adds ``completion``: what every per-decision term at its maximum
(``progress`` 1, ``box_position`` 1 per box, ``box_velocity`` ``v_max`` per
box) would pay over the decisions left, discounted with ``gamma``:
``dt (0.25 + 0.5 B + 0.1 v_max B) gamma (1 - gamma^N) / (1 - gamma)``
(``N`` decisions left after this one). No way of lingering earns more per
decision than that maximum, so with terminal time-outs finishing beats it for
any time left, and the reward before success is the table's.
``"potential"`` writes the two lingering terms as potential-based shaping
(Ng, Harada & Russell 1999) with ``gamma``: ``progress`` ``gamma Phi' - Phi`` with
``Phi = N_in / N`` and ``box_position`` ``gamma Phi' - Phi`` with ``Phi = sum exp(-d^2)``
(each box's whole pull, once, instead of per decision); ``box_velocity`` stays
the table's (its integral is the distance a box moved towards the site, which
pays nothing for standing still). ``shaping=True`` adds two potential differences that are not
the paper's (``shaping_approach``, ``shaping_box``).
"""

from __future__ import annotations

import numpy as np

from .navigation_reward import discounted_rest, ordered_sum
from .world import CMD_HIGH

SITE_RADIUS = 1.5                                         # m, the packing site's radius
BOX_SPEED_MAX = float(CMD_HIGH[0])                        # m/s, the offset form's box-velocity maximum
DEFAULT_SCALES = {"termination": 5.0, "progress": 0.25, "box_velocity": 0.1, "box_position": 0.5,
                  "neighbor": -1.0, "shaping_approach": 1.0, "shaping_box": 1.0}
FAITHFUL = ("termination", "progress", "box_velocity", "box_position", "neighbor")
REWARD_FORMS = ("paper", "offset", "complete", "potential")


def reward_terms_batch(robot_pos, robot_live, box_pos, box_vel, box_live, success, dt=0.1, scales=None,
                       reward_form="paper", shaping=True, robot_pos_before=None, box_pos_before=None,
                       site_radius=SITE_RADIUS, gamma=0.99, decisions_left=None):
    """Team reward terms of one decision for E envs at once, padded: each term (E,), times its scale.

    robot_pos, robot_pos_before (E, R, 2) m with robot_live (E, R) bool; box_pos,
    box_pos_before (E, B, 2) m and box_vel (E, B, 2) m/s with box_live (E, B);
    all world frame, the site's centre at the origin; success (E,) bool. Padded
    entries may hold anything finite; decisions_left (E,) int, the decisions
    each env has left after this one, and gamma (PPO's discount) are needed
    for ``reward_form="complete"`` (gamma also for ``"potential"``). See the module docstring for the terms.
    """
    if reward_form not in REWARD_FORMS:
        raise ValueError(f"reward_form must be one of {REWARD_FORMS}, got {reward_form!r}")
    sc = DEFAULT_SCALES if not scales else dict(DEFAULT_SCALES, **scales)
    n_r, n_b = robot_live.sum(1), box_live.sum(1)
    to_site = -box_pos                                                  # (E, B, 2) box -> site centre
    d = np.hypot(to_site[..., 0], to_site[..., 1])
    inside = (d <= site_radius) & box_live
    dn = np.maximum(d, 1e-9)
    v_to = box_vel[..., 0] * (to_site[..., 0] / dn) + box_vel[..., 1] * (to_site[..., 1] / dn)
    progress = np.count_nonzero(inside, axis=1) / n_b
    position = np.exp(-d * d)
    if reward_form == "offset":                # the table's terms minus their maximum: <= 0, same slopes
        progress, position, v_to = progress - 1.0, position - 1.0, np.minimum(v_to, BOX_SPEED_MAX) - BOX_SPEED_MAX
    R = robot_pos.shape[1]
    dr = robot_pos[:, :, None, :] - robot_pos[:, None, :, :]
    dd = (dr * dr).sum(-1)
    dd[:, np.arange(R), np.arange(R)] = np.inf
    close = (np.where(robot_live[:, None, :], dd, np.inf).min(2) < 1.0) & robot_live
    pay_progress = dt * progress                                      # per decision, times dt
    pay_position = dt * ordered_sum(np.where(box_live, position, 0.0))
    d0 = None if box_pos_before is None else np.hypot(box_pos_before[..., 0], box_pos_before[..., 1])
    if reward_form == "potential":   # gamma Phi(s') - Phi(s), not times dt: each box's pull is paid once in total
        if box_pos_before is None:
            raise ValueError("box_pos_before is required when reward_form='potential'")
        pay_progress = gamma * progress - np.count_nonzero((d0 <= site_radius) & box_live, axis=1) / n_b
        pay_position = (gamma * ordered_sum(np.where(box_live, position, 0.0))
                        - ordered_sum(np.where(box_live, np.exp(-d0 * d0), 0.0)))
    t = {"termination": sc["termination"] * success.astype(np.float64),
         "progress": sc["progress"] * pay_progress,
         "box_velocity": sc["box_velocity"] * dt * ordered_sum(np.where(box_live, v_to, 0.0)),
         "box_position": sc["box_position"] * pay_position,
         "neighbor": sc["neighbor"] * dt * np.count_nonzero(close, axis=1) / n_r}
    if reward_form == "complete":
        if decisions_left is None:
            raise ValueError("decisions_left is required when reward_form='complete'")
        wage = dt * (sc["progress"] + (sc["box_position"] + sc["box_velocity"] * BOX_SPEED_MAX) * n_b)
        t["completion"] = np.where(success, wage * discounted_rest(gamma, decisions_left), 0.0)
    if shaping:
        if robot_pos_before is None or box_pos_before is None:
            raise ValueError("robot_pos_before and box_pos_before are required when shaping=True")
        open0 = (d0 > site_radius) & box_live                          # outside the site before the decision

        def approach(p, b):     # (E,) mean over robots of the distance to the nearest box open before
            q = b[:, None, :, :] - p[:, :, None, :]
            near = np.where(open0[:, None, :], np.hypot(q[..., 0], q[..., 1]), np.inf).min(2)
            return ordered_sum(np.where(robot_live & open0.any(1)[:, None], near, 0.0)) / n_r
        t["shaping_approach"] = sc["shaping_approach"] * (approach(robot_pos_before, box_pos_before)
                                                        - approach(robot_pos, box_pos))
        edge0 = ordered_sum(np.where(box_live, np.maximum(d0 - site_radius, 0.0), 0.0))
        edge1 = ordered_sum(np.where(box_live, np.maximum(d - site_radius, 0.0), 0.0))
        t["shaping_box"] = sc["shaping_box"] * (edge0 - edge1)
    return t


def reward_terms(robot_pos, box_pos, box_vel, success, dt=0.1, scales=None, reward_form="paper",
                 shaping=True, robot_pos_before=None, box_pos_before=None, site_radius=SITE_RADIUS,
                 gamma=0.99, decisions_left=None):
    """One env of :func:`reward_terms_batch`: robot_pos (R, 2), box_pos/box_vel (B, 2), success bool
    -> dict term -> float (the reward is the sum of its values)."""
    one = lambda x: None if x is None else np.asarray(x, dtype=np.float64)[None]      # noqa: E731
    rp, bp = one(robot_pos), one(box_pos)
    t = reward_terms_batch(rp, np.ones(rp.shape[:2], bool), bp, one(box_vel), np.ones(bp.shape[:2], bool),
                           np.array([bool(success)]), dt, scales, reward_form, shaping, one(robot_pos_before),
                           one(box_pos_before), site_radius, gamma,
                           None if decisions_left is None else np.array([decisions_left]))
    return {k: float(v[0]) for k, v in t.items()}
