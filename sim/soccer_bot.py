"""The scripted soccer team (``opponent="bot"``): the fixed yardstick of training progress.

A :class:`SoccerBot` maps one team's world state (the dict of
:meth:`sim.soccer.SoccerEnv.world_state`: world-frame ``team (n, 6)``,
``opponents (m, 6)`` rows ``[x, y, yaw, vx, vy, yaw_rate]``, ``ball (4,)``,
``attack_goal (2,)``, ``defend_goal (2,)``) to body-frame velocity commands
``(n, 3)``. It reads nothing else, so it plays on either side, as the
opponents inside the env or as the learning team
(``bot(env.world_state())``), and can be rewritten outside the package.

Roles, chosen every decision:

- the *striker*, the player nearest the ball (it keeps the role while
  within 0.5 m of the nearest), gets behind the ball -- on the line from its
  aim point through the ball, extended -- and drives through it towards the
  aim. The aim is the centre of the attacked goal, or, when a robot stands
  within 0.7 m of that line, a point 1.3 m beside the first such robot (one
  step of dribbling around it). Standing beside or ahead of the ball, it
  first walks around it on its own side, so it does not push the ball back.
  Near a wall the point behind the ball can lie beyond it; the push
  direction then loses its component into that wall (the ball is pushed
  along the wall instead).
- the *keeper*, of the others the one nearest its own goal, stands 1.6 m
  from the goal's centre on the line towards the ball, facing the ball;
- the rest hold fixed spots in their own half, facing the ball.

Each target point becomes a command by a proportional controller: world
velocity ``2 (target - p)`` in the body frame, scaled down uniformly to fit
``speed * (2, 1)`` m/s, and a yaw rate ``2 * heading error`` within
``speed * 1.5`` rad/s. ``strength`` in [0, 1] sets ``speed = 0.5 + 0.5 *
strength`` and adds Gaussian noise of ``1 - strength`` m to every target,
drawn from the bot's seeded generator (:meth:`SoccerBot.reset`; the env
re-seeds it from the episode seed at every reset).
"""

from __future__ import annotations

import numpy as np

from .world import CMD_HIGH

BEHIND = 0.75                    # m, robot centre behind the ball's centre when pushing (0.25 + 0.4 + margin)
PUSH_AHEAD = 1.5                 # m, target beyond the ball while pushing
CLEAR, PASS = 0.7, 1.3           # m, a robot this close to the ball's line blocks it; waypoint beside it
KEEP = 1.6                       # m, keeper's distance from its goal's centre
REACH = (8.55, 5.55)             # m, |x|, |y| a robot centre can reach (field half sizes - 0.45)
HOLD = ((0.35, 3.0), (0.35, -3.0), (0.6, 0.0), (0.6, 4.5), (0.6, -4.5))   # (fraction to the attacked goal, y m)
KP, KP_YAW, HYSTERESIS = 2.0, 2.0, 0.5


def _unit(v):
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.maximum(n, 1e-9)[..., None]


def _aim(ball, goal, obstacles):
    """Where the striker sends the ball: the goal, or a point beside the first robot near the line (2,) m."""
    u = _unit(goal - ball)
    n = np.array([-u[1], u[0]])                                   # left of the line
    rel = obstacles - ball
    along, lat = rel @ u, rel @ n
    block = (along > 0.3) & (along < np.hypot(*(goal - ball))) & (np.abs(lat) < CLEAR)
    if not block.any():
        return goal
    k = np.flatnonzero(block)[np.argmin(along[block])]
    side = -1.0 if lat[k] > 0 else 1.0                            # pass on the side the line is nearer
    return np.clip(obstacles[k] + side * PASS * n, -np.array(REACH), REACH)


def striker_target(p, ball, aim):
    """Target point (2,) m and heading (rad) of the striker at p (2,) sending the ball (2,) to aim (2,)."""
    u = _unit(aim - ball)
    behind = ball - BEHIND * u
    out = np.abs(behind) > REACH                                  # beyond a wall: push along it instead
    if out.any() and not out.all():
        u = _unit(np.where(out, 0.0, u))
        behind = ball - BEHIND * u
    behind = np.clip(behind, -np.array(REACH), REACH)
    rel = p - ball
    along = rel @ u
    lat = rel - along * u
    lat_n = np.hypot(*lat)
    if along < -0.3 and lat_n < 0.3:                              # behind the ball: push through it
        target = ball + PUSH_AHEAD * u
    elif along > -0.5 and lat_n < 0.9:                            # beside or ahead: walk around on its side
        side = lat / lat_n if lat_n > 1e-6 else np.array([-u[1], u[0]])
        target = np.clip(ball + PASS * side - BEHIND * u, -np.array(REACH), REACH)
    else:
        target = behind
    e = target - p
    heading = np.arctan2(u[1], u[0]) if np.hypot(*e) < 1.5 else np.arctan2(e[1], e[0])
    return target, heading


class SoccerBot:
    """Scripted team: ``bot(state) -> (n, 3)`` body-frame commands; see the module docstring.

    ``strength`` in [0, 1] (1 = full speed, no noise), ``seed`` for the noise.
    """

    def __init__(self, strength=1.0, seed=None):
        if not (isinstance(strength, (int, float, np.integer, np.floating)) and 0.0 <= strength <= 1.0):
            raise ValueError(f"strength must be a number in [0, 1], got {strength!r}")
        self.strength = float(strength)
        self.reset(seed)

    def __repr__(self):
        return f"SoccerBot(strength={self.strength})"

    def reset(self, seed=None):
        """Re-seed the noise and forget the striker (call at every kick-off)."""
        self._rng = np.random.default_rng(seed)
        self._striker = None

    def roles(self, state):
        """(striker, keeper or None, [holders]) robot indices of ``state["team"]`` now."""
        team, ball = state["team"], state["ball"][:2]
        d = np.hypot(*(team[:, :2] - ball).T)
        s = int(np.argmin(d))
        if self._striker is not None and self._striker < len(team) and d[self._striker] < d[s] + HYSTERESIS:
            s = self._striker
        self._striker = s
        rest = [k for k in range(len(team)) if k != s]
        if not rest:
            return s, None, []
        g = np.hypot(*(team[rest, :2] - state["defend_goal"]).T)
        keeper = rest[int(np.argmin(g))]
        return s, keeper, [k for k in rest if k != keeper]

    def __call__(self, state):
        team = np.asarray(state["team"], dtype=np.float64).reshape(-1, 6)
        n = len(team)
        if n == 0:
            return np.zeros((0, 3))
        ball, attack, defend = state["ball"][:2], state["attack_goal"], state["defend_goal"]
        pos, yaw = team[:, :2], team[:, 2]
        targets, heading = np.empty((n, 2)), np.empty(n)
        s, keeper, holders = self.roles(state)
        others = np.vstack([np.delete(pos, s, axis=0), np.asarray(state["opponents"]).reshape(-1, 6)[:, :2]])
        targets[s], heading[s] = striker_target(pos[s], ball, _aim(ball, attack, others))
        if keeper is not None:
            targets[keeper] = defend + KEEP * _unit(ball - defend)
        for k, r in zip(holders, HOLD):
            targets[k] = defend + r[0] * (attack - defend) + np.array([0.0, r[1]])
        watch = [k for k in range(n) if k != s]
        to_ball = ball - pos[watch]
        heading[watch] = np.arctan2(to_ball[:, 1], to_ball[:, 0])
        targets += self._rng.normal(0.0, 1.0 - self.strength, (n, 2))
        return drive(pos, yaw, targets, heading, 0.5 + 0.5 * self.strength)


def drive(pos, yaw, targets, heading, speed=1.0):
    """Body-frame commands (n, 3) taking robots at pos (n, 2), yaw (n,) to targets (n, 2), facing heading (n,)."""
    c, s = np.cos(yaw), np.sin(yaw)
    e = KP * (targets - pos)
    vx, vy = c * e[:, 0] + s * e[:, 1], c * e[:, 1] - s * e[:, 0]
    scale = np.minimum(1.0, np.minimum(speed * CMD_HIGH[0] / (np.abs(vx) + 1e-12),
                                       speed * CMD_HIGH[1] / (np.abs(vy) + 1e-12)))
    err = np.angle(np.exp(1j * (heading - yaw)))                  # wrapped to (-pi, pi]
    wz = np.clip(KP_YAW * err, -speed * CMD_HIGH[2], speed * CMD_HIGH[2])
    return np.stack([vx * scale, vy * scale, wz], -1)


def play_match(env, team="bot", seed=None, max_decisions=None):
    """Play one match of ``env`` with the learning team driven by ``team`` (a SoccerBot, "bot", "still" or a
    callable ``fn(world_state) -> (n, 3)``); returns the last step's info (``info["outcome"]``)."""
    if team == "bot":
        team = SoccerBot()
    env.reset(seed)
    if isinstance(team, SoccerBot):
        team.reset(None if seed is None else seed + 1)
    info, k = None, 0
    while not env.done and (max_decisions is None or k < max_decisions):
        a = np.zeros((env.n_agents, 3)) if team == "still" else team(env.world_state())
        _, _, _, _, info = env.step(a, observe=False)
        k += 1
    return info
