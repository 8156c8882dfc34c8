"""The soccer task's team reward (paper §III-D, Table "Rewards", row "Soccer"), from one team's side.

Used by :func:`sim.soccer.step_batch` for the learning team (``reward``,
``info["reward_terms"]``) and, with the roles swapped, for the opponents
(``info["opponent_reward"]``). Scales (:data:`DEFAULT_SCALES`), dense terms
times the decision period ``dt = 0.1 s``; how each 2D term reads the paper's:

- ``termination`` [5]: +1 if the team wins, -1 if it loses, 0 otherwise (not
  times dt). The paper's "+1.0 if wins, -1.0 if loses". A win for one team is
  a loss for the other, so this term is zero-sum: the opponents' termination
  is minus the learning team's.
- ``ball_velocity`` [1]: ``v_ball . u``, ``u`` the unit vector from the ball
  to the centre of the goal the team attacks, ``v_ball`` (m/s, world frame)
  at the end of the decision. The paper's "v_ball . direction to goal"; the
  goal is the opponents' goal (the one a team scores in).
- ``ball_position`` [0.25]: ``exp(-d^2)``, ``d`` (m) from the ball's centre to
  the centre of the attacked goal. The paper's ``exp(-(p_ball - goal)^2)``
  with the square read as the squared Euclidean distance in the plane.
- ``neighbor`` [-1]: fraction of the team's robots with a *teammate* centre
  closer than 1 m (as navigation and packing read "-1.0 if too close",
  averaged over the team so the team reward is one number). Opponents do not
  count: closing in on an opponent is part of the game.

Finishing beats lingering with these scales. A team that keeps the ball at
rest just outside the goal disk (``d`` = 1 m, a scored ball is within 1 m)
earns at most ``0.25 * 0.1 * exp(-1)`` = 0.0092 per decision (the velocity
term is zero at rest, and on average zero while circling or shuffling: it
integrates to the change of ``-d``), so over the 450 decisions of a whole
45 s match it earns at most 4.14 < 5, the win. With discount ``gamma``,
scoring now also beats lingering first and scoring later as long as
``0.0092 / (1 - gamma) < 5``, i.e. for ``gamma`` below about 0.998 (at PPO's
0.99 the discounted wage of lingering forever is 0.92).
``tests/test_sim_soccer.py`` checks both on a constructed state for every
number of decisions left, so no loophole-closing reward form is needed here
(navigation's and packing's exist because their per-decision wages are about
25 times larger relative to their termination rewards).
"""

from __future__ import annotations

import numpy as np

DEFAULT_SCALES = {"termination": 5.0, "ball_velocity": 1.0, "ball_position": 0.25, "neighbor": -1.0}
NEIGHBOR_DISTANCE = 1.0                               # m, "too close"


def reward_terms_batch(robot_pos, robot_live, ball_pos, ball_vel, attack_goal, outcome, dt=0.1, scales=None):
    """One team's reward terms of one decision for E envs at once: each term (E,), times its scale.

    robot_pos (E, R, 2) m with robot_live (E, R) bool (padded rows anything
    finite; a team of 0 robots has no neighbour term), ball_pos (E, 2) m,
    ball_vel (E, 2) m/s, attack_goal (E, 2) m (the centre of the goal this
    team scores in), all world frame; outcome (E,) +1 win, -1 loss, 0 neither,
    from this team's side. The reward is the sum of the terms' values.
    """
    sc = DEFAULT_SCALES if not scales else dict(DEFAULT_SCALES, **scales)
    to_goal = attack_goal - ball_pos
    d = np.hypot(to_goal[:, 0], to_goal[:, 1])
    dn = np.maximum(d, 1e-9)
    v_to = ball_vel[:, 0] * (to_goal[:, 0] / dn) + ball_vel[:, 1] * (to_goal[:, 1] / dn)
    R = robot_pos.shape[1]
    dr = robot_pos[:, :, None, :] - robot_pos[:, None, :, :]
    dd = (dr * dr).sum(-1)
    dd[:, np.arange(R), np.arange(R)] = np.inf
    close = (np.where(robot_live[:, None, :], dd, np.inf).min(2, initial=np.inf)
             < NEIGHBOR_DISTANCE ** 2) & robot_live
    n_r = np.maximum(robot_live.sum(1), 1)
    return {"termination": sc["termination"] * np.asarray(outcome, dtype=np.float64),
            "ball_velocity": sc["ball_velocity"] * dt * v_to,
            "ball_position": sc["ball_position"] * dt * np.exp(-d * d),
            "neighbor": sc["neighbor"] * dt * np.count_nonzero(close, axis=1) / n_r}


def reward_terms(robot_pos, ball_pos, ball_vel, attack_goal, outcome, dt=0.1, scales=None):
    """One env of :func:`reward_terms_batch`: robot_pos (R, 2), ball_pos/ball_vel/attack_goal (2,),
    outcome +1/-1/0 -> dict term -> float."""
    rp = np.asarray(robot_pos, dtype=np.float64).reshape(1, -1, 2)
    one = lambda x: np.asarray(x, dtype=np.float64).reshape(1, 2)      # noqa: E731
    t = reward_terms_batch(rp, np.ones(rp.shape[:2], bool), one(ball_pos), one(ball_vel), one(attack_goal),
                           np.array([float(outcome)]), dt, scales)
    return {k: float(v[0]) for k, v in t.items()}
