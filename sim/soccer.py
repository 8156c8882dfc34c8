"""Soccer (paper §III-D, "Soccer"; Tables "Rewards" and "Robot Observation"): push the ball into the other goal.

Two teams on an 18 m x 12 m field (x in [-9, 9], y in [-6, 6], world frame,
centre at the origin) bounded by 2 m thick walls -- the paper's 45° slopes
read as walls in 2D: they keep the ball (and the robots) in, the ball
bouncing off them. With ``field_edge="slope"`` (not the default; see
``docs/soccer.md``, "The paper's slopes for the ball") the 2 m band beyond
each edge is a slope for the ball instead: the walls at the edge stop the
robots only, the ball rolls on into the band and is pulled back towards the
field with ``g sin 45° cos 45° = g / 2`` per axis
(:meth:`sim.world.World.set_ball_slope`; walls at the band's outer edge stop
a ball faster than about 4.4 m/s). A ball pushed into a wall or a corner
then rides up the slope and rolls back instead of being held against a
wall; one that comes to rest at the slope's foot stays there, as on the
paper's field. A goal is a 1 m-radius disk at ``(+-8, 0)``, inside the
field and touching its end wall (no pocket behind a goal where the ball could
rest out of play); robots may drive over it. The ball is the world's
(:meth:`sim.world.World.add_ball`: 0.25 m radius, 0.45 kg, elasticity 0.8).
A robot's elasticity is 0 and pymunk multiplies the two, so by default a
robot-ball contact is perfectly inelastic: a robot pushes the ball and cannot
kick it, and a ball it lets go of rolls on at most at the robot's 2 m/s
(slowing by ``mu g`` = 0.49 m/s^2). ``kick_restitution=e`` (not the default;
not in the paper, whose legged robots strike the ball) gives robot-ball
contacts the restitution ``e``, so a robot driving into the ball at ``v``
sends it off at up to about ``(1 + e) v``: 3.6 m/s at e = 0.8 and 2 m/s.

The learning team (the env's agent slots, ``n_robots``) plays against
``n_opponents`` robots that live inside the env and never occupy an agent
slot; what moves them is the ``opponent`` (below). Which goal the learning
team defends is drawn per episode (``defend_side="random"``; or fixed
``"left"`` = the goal at x = -8, ``"right"``). At the start both teams
stand in a row across the field 2 m in front of their own goal (x = +-6,
2 m apart, facing the other end), and the ball sits at the centre with a
velocity of uniform direction and speed ``U(ball_speed)`` (0.5-2 m/s).

A goal is scored when the ball's centre comes within 1 m of a goal's centre
during a decision (the straight segment between its positions at the start
and the end of the decision, so a fast ball cannot skip the disk between two
decisions). The ball in the goal the learning team attacks is a win, in its
own goal (whoever pushed it) a loss; both end the episode (``terminated``).
At ``time_limit_s`` (45 s) the match is a draw (``truncated``).
``info["outcome"]`` is ``"win"``, ``"loss"`` or ``"draw"`` at the end (None
before), ``info["success"]`` is True on a win.

Action, per robot of the learning team: body-frame velocity ``(vx, vy,
yaw_rate)`` in ``[-2, 2] x [-1, 1] x [-1.5, 1.5]`` (m/s, m/s, rad/s),
clipped, held for 5 physics steps (a 0.1 s decision), as in :mod:`sim.packing`.

Observation (the 2D reading of the paper's "Soccer High-Level" row; ego body
frame: x forward, y left; m, m/s, rad/s; :mod:`sim.soccer_obs` builds it):

- ``local (A, 15)``: own body velocity (2), yaw rate (1), last command after
  clipping (3), the ball's position (2) and velocity (2), the centre of the
  goal the team attacks (2) and of the goal it defends (2), fraction of the
  time limit left (1). (The paper's proprioception and height scan have no
  2D counterpart beyond these; the field has no obstacles to scan.)
- ``teammates (A, A-1, 9 + 2H)``: navigation's neighbour features
  (:func:`sim.navigation.neighbor_features`: relative position, heading
  (cos, sin), relative velocity, positions ``H`` = 3 earlier decisions
  ``history_stride`` = 5 apart relative to the ego's current pose, and the
  point the teammate's last command leads to in 1 s, as in packing), then
  the paper's team flag 0.
- ``opponents (A, O, 9 + 2H)``: the same features of every opponent, flag 1.

Optional, not in the paper (``ball_features=True``; off by default): every
teammate and opponent row gets two more numbers after the flag, the ball's
position relative to that robot (ball minus robot, m, in the *observer's*
body frame), so rows are ``9 + 2H + 2`` long. In the paper's rows a robot's
position is relative to the observer only; the shared per-entity encoder
never sees the ball, so "which teammate is nearest the ball" survives the
max-pool only as a guess (``docs/soccer.md``, "Cloning the bot"). Both
teams' observations get the rows (one env, one layout).

``observe_teammates=False`` / ``observe_opponents=False`` give the paper's
neighbour-unaware variant: the category stays in the dict, with no entities
(``(A, 0, 9 + 2H)``, masks ``(A, 0)``). The opponents' own observation
(:meth:`SoccerEnv.opponent_observation`, what a policy or callable opponent
receives) has the same keys and layout from their side, with their own
awareness flags (``opponent_observe_teammates`` / ``_opponents``, by default
the learning team's).

Opponent (``opponent=`` or :meth:`SoccerEnv.set_opponent`): ``"still"``
(zero commands), ``"bot"`` (:class:`sim.soccer_bot.SoccerBot` with
``bot_strength``, re-seeded from the episode's seed every reset), a
SoccerBot, a loaded policy (anything with ``.act(obs, deterministic=True)``,
e.g. ``rl.load_policy(...)``; sim imports nothing of rl or gee), or a
callable ``fn(obs) -> (n_opponents, 3)``; both receive the opponents' own
observation and must return finite body-frame commands of that shape
(ValueError otherwise, before anything moves).

Reward: the paper's soccer row, a team reward (:mod:`sim.soccer_reward`,
whose docstring reads each term in 2D and shows that finishing beats
lingering with these scales), each term in ``info["reward_terms"]``; the
opponents' reward from their side is ``info["opponent_reward"]`` (its
termination is minus the learning team's). Robot-ball contacts of the
decision: ``info["ball_touch"] (A,)``, ``info["opponent_ball_touch"] (O,)``.

Optional shaping, not in the paper (``ball_shaping`` > 0, per metre; off by
default): the term ``ball_approach = ball_shaping * (gamma Phi' - Phi)`` with
``Phi = -`` the distance (m) from the team's nearest robot to the ball and
``Phi' = 0`` once a goal ends the match (``gamma`` = ``reward_gamma``). Being
potential-based (Ng, Harada & Russell 1999) it changes no policy's ranking;
it only tells robots that have never touched the ball where it is, which the
paper's terms do not (the first self-play run with them alone scored no goal
in 250 matches, ``docs/soccer.md``). ``ball_shaping_point="behind"`` measures
the distance to the point :data:`BEHIND_BALL` m behind the ball instead (on
the line from the attacked goal through the ball): where a robot must stand
to push the ball towards that goal. With ``"ball"`` (the default) a robot
that reaches the ball from the goal's side has nothing telling it to go
round, and pushing the ball backwards costs ``ball_velocity`` reward.
The ranking it keeps is that of the discounted return; undiscounted, each
step adds ``(1 - gamma) |Phi'|``, so a match's plain sum grows with the time
spent away from the ball. ``episode_metrics()["shaping_return"]`` is that
plain sum of ``ball_approach`` (the trainer logs ``return_unshaped_mean``
from it).
"""

from __future__ import annotations

import numpy as np

from .navigation import _checked_actions, _count_range
from .padding import padded
from .render import SOCCER_TEAMS, draw, save_gif
from .soccer_opponent import opponent_commands, resolve
from .soccer_obs import LOCAL_DIM, entity_dim, observe_batch
from .soccer_reward import DEFAULT_SCALES, reward_terms_batch
from .world import CMD_HIGH, CMD_LOW, World, clip_command, step_worlds

FIELD_HALF = (9.0, 6.0)                  # m, half length (x) and half width (y) of the field
WALL_THICKNESS = 2.0                     # m; a ball at 25 m/s moves 0.5 m per physics step
GOAL_X, GOAL_RADIUS = 8.0, 1.0           # m, goal centres at (+-GOAL_X, 0): the disks touch the end walls
LINE_X, LINE_SPACING = 6.0, 2.0          # m, the starting rows at x = +-LINE_X, robots 2 m apart
SIDES = {"left": -1.0, "right": 1.0}     # defend_side -> sign of the defended goal's x
OUTCOMES = {1: "win", -1: "loss", 0: "draw"}
BEHIND_BALL = 0.6                        # m, ball_shaping_point="behind": robot half length 0.4 + ball radius + margin
SHAPING_POINTS = ("ball", "behind")
FIELD_EDGES = ("wall", "slope")          # field_edge: what stops the ball at the field's edge
SLOPE_RUN, SLOPE_ACCEL = 2.0, 9.81 / 2   # m, the slope band beyond the edge; m/s^2, its pull (45 deg)
MAX_TEAM = 5                             # robots per team: five 2 m apart fill the 12 m row


def field_walls(offset=0.0):
    """The four boundary walls (xmin, ymin, xmax, ymax) m, world frame, outside the field; ``offset`` m
    moves each out from the field's edge (the slope's outer walls)."""
    X, Y, t = FIELD_HALF[0] + offset, FIELD_HALF[1] + offset, WALL_THICKNESS
    return [(-X - t, -Y - t, -X, Y + t), (X, -Y - t, X + t, Y + t),
            (-X - t, -Y - t, X + t, -Y), (-X - t, Y, X + t, Y + t)]


def line_up(n, sign):
    """Starting row of ``n`` robots in front of the goal at x = sign * 8: pos (n, 2) m, yaw (n,) rad."""
    y = (np.arange(n) - (n - 1) / 2) * LINE_SPACING
    return np.stack([np.full(n, sign * LINE_X), y], -1), np.full(n, 0.0 if sign < 0 else np.pi)


def _flag(name, v):
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {v!r}")
    return bool(v)


class SoccerEnv:
    """The soccer task; see the module docstring for the field, spaces, opponents and reward.

    Options: ``n_robots`` (learning team) and ``n_opponents`` int or inclusive
    (min, max) drawn per episode (1-3 and 0-3 by default, up to 5 each),
    ``opponent`` (``"still"``, ``"bot"``, a SoccerBot, a policy, a callable),
    ``bot_strength`` in [0, 1], ``observe_teammates`` / ``observe_opponents``
    (False: the unaware variant), ``opponent_observe_teammates`` /
    ``opponent_observe_opponents`` (None: as the learning team),
    ``time_limit_s`` (45), ``defend_side`` (``"random"``, ``"left"``,
    ``"right"``), ``ball_speed`` (min, max) m/s at kick-off,
    ``history_steps`` / ``history_stride``, ``reward_scales`` dict,
    ``ball_shaping`` (per metre, 0: off) with ``reward_gamma`` and ``ball_shaping_point``
    (``"ball"`` or ``"behind"``; module docstring), ``ball_features``
    (each teammate / opponent row also holds the ball relative to that robot;
    not in the paper, module docstring), ``field_edge`` (``"wall"``, or
    ``"slope"``: a slope for the ball beyond the edge, module docstring),
    ``kick_restitution`` in [0, 1] (restitution of robot-ball contacts; 0, the
    default: a robot only pushes the ball, module docstring),
    ``record`` (keep snapshots for :meth:`render`).
    """

    task = "soccer"
    decimation = 5                                   # physics steps per decision

    def __init__(self, n_robots=(1, 3), n_opponents=(0, 3), seed=None, opponent="still", bot_strength=1.0,
                 observe_teammates=True, observe_opponents=True, opponent_observe_teammates=None,
                 opponent_observe_opponents=None, time_limit_s=45.0, defend_side="random", ball_speed=(0.5, 2.0),
                 history_steps=3, history_stride=5, reward_scales=None, ball_shaping=0.0, reward_gamma=0.99,
                 record=True, ball_shaping_point="ball", ball_features=False, field_edge="wall",
                 kick_restitution=0.0):
        self.robot_range = _count_range("n_robots", n_robots, 1, MAX_TEAM)
        self.opponent_range = _count_range("n_opponents", n_opponents, 0, MAX_TEAM)
        if not (isinstance(bot_strength, (int, float, np.integer, np.floating)) and 0 <= bot_strength <= 1):
            raise ValueError(f"bot_strength must be a number in [0, 1], got {bot_strength!r}")
        if not (isinstance(time_limit_s, (int, float, np.integer, np.floating)) and time_limit_s > 0):
            raise ValueError(f"time_limit_s must be a number > 0, got {time_limit_s!r}")
        if defend_side != "random" and defend_side not in SIDES:
            raise ValueError(f"defend_side must be 'random', 'left' or 'right', got {defend_side!r}")
        try:
            lo, hi = float(ball_speed[0]), float(ball_speed[1])
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"ball_speed must be a (min, max) pair in m/s, got {ball_speed!r}") from None
        if not 0 <= lo <= hi <= 10:
            raise ValueError(f"ball_speed must satisfy 0 <= min <= max <= 10 (m/s), got {ball_speed!r}")
        if int(history_steps) < 0 or int(history_stride) < 1:
            raise ValueError(f"history_steps >= 0 and history_stride >= 1 required, "
                             f"got {history_steps!r}, {history_stride!r}")
        if not (isinstance(ball_shaping, (int, float, np.integer, np.floating)) and 0 <= ball_shaping < np.inf):
            raise ValueError(f"ball_shaping must be a finite number >= 0 (per metre), got {ball_shaping!r}")
        if not (isinstance(reward_gamma, (int, float, np.integer, np.floating)) and 0 < reward_gamma <= 1):
            raise ValueError(f"reward_gamma must be in (0, 1], got {reward_gamma!r}")
        if ball_shaping_point not in SHAPING_POINTS:
            raise ValueError(f"ball_shaping_point must be one of {SHAPING_POINTS}, got {ball_shaping_point!r}")
        if field_edge not in FIELD_EDGES:
            raise ValueError(f"field_edge must be one of {FIELD_EDGES}, got {field_edge!r}")
        self.field_edge = field_edge
        if not (isinstance(kick_restitution, (int, float, np.integer, np.floating)) and 0 <= kick_restitution <= 1):
            raise ValueError(f"kick_restitution must be a number in [0, 1], got {kick_restitution!r}")
        self.kick_restitution = float(kick_restitution)
        self.ball_shaping, self.reward_gamma = float(ball_shaping), float(reward_gamma)
        self.ball_shaping_point = ball_shaping_point
        unknown = set(reward_scales or {}) - set(DEFAULT_SCALES)
        if unknown:
            raise ValueError(f"reward_scales: unknown terms {sorted(unknown)}; known: {list(DEFAULT_SCALES)}")
        self.observe = (_flag("observe_teammates", observe_teammates), _flag("observe_opponents", observe_opponents))
        self.opponent_observe = tuple(
            mine if v is None else _flag(name, v) for name, v, mine in
            (("opponent_observe_teammates", opponent_observe_teammates, self.observe[0]),
             ("opponent_observe_opponents", opponent_observe_opponents, self.observe[1])))
        self.bot_strength, self.defend_side, self.ball_speed = float(bot_strength), defend_side, (lo, hi)
        self.time_limit_s, self.record = float(time_limit_s), bool(record)
        self.H, self.stride = int(history_steps), int(history_stride)
        self.ball_features = _flag("ball_features", ball_features)
        self.scales = dict(DEFAULT_SCALES, **(reward_scales or {}))
        self.dt = 0.02 * self.decimation
        self.max_steps = int(round(self.time_limit_s / self.dt))
        self.max_agents, self.max_opponents = self.robot_range[1], self.opponent_range[1]
        self.max_entities = {"teammates": (self.max_agents - 1) * self.observe[0],     # VecEnv(fixed_entity_pad)
                             "opponents": self.max_opponents * self.observe[1]}
        self.local_dim = LOCAL_DIM
        D = entity_dim(self.H, self.ball_features)
        self.entity_dims = {"teammates": D, "opponents": D}
        self.action_dim = 3
        self.action_low, self.action_high = CMD_LOW.copy(), CMD_HIGH.copy()
        self._rng = np.random.default_rng(seed)
        self.world = None
        self.set_opponent(opponent)

    # ---- opponents ---------------------------------------------------------------
    def set_opponent(self, opponent, observe_teammates=None, observe_opponents=None, bot_strength=None):
        """What moves the opponents from the next decision on (:mod:`sim.soccer_opponent`); ValueError if
        unusable. ``observe_*`` (None: unchanged) set what the opponents' observation shows;
        ``bot_strength`` in [0, 1] (None: the env's ``bot_strength``) is the strength of ``"bot"``."""
        strength = self.bot_strength if bot_strength is None else bot_strength
        if bot_strength is not None and not (isinstance(opponent, str) and opponent == "bot"):
            raise ValueError(f"bot_strength is for opponent='bot', got opponent {opponent!r}")
        self.opponent_kind, self.opponent = resolve(opponent, strength)
        self.opponent_observe = tuple(mine if v is None else _flag(name, v) for name, v, mine in (
            ("observe_teammates", observe_teammates, self.opponent_observe[0]),
            ("observe_opponents", observe_opponents, self.opponent_observe[1])))
        if self.opponent_kind == "bot" and self.world is not None:
            self.opponent.reset(self._bot_seed)

    # ---- episode ---------------------------------------------------------------
    def reset(self, seed=None):
        """Start a match (a fresh World); ``seed`` re-seeds the episode stream. Returns obs."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = np.random.default_rng(self._rng.integers(2 ** 63))
        R = int(rng.integers(self.robot_range[0], self.robot_range[1] + 1))
        O = int(rng.integers(self.opponent_range[0], self.opponent_range[1] + 1))
        coin = float(rng.choice([-1.0, 1.0]))                # drawn always: a fixed side keeps the stream
        side = coin if self.defend_side == "random" else SIDES[self.defend_side]
        speed, angle = rng.uniform(*self.ball_speed), rng.uniform(-np.pi, np.pi)
        bot_seed = int(rng.integers(2 ** 63))
        (p, y), (q, z) = line_up(R, side), line_up(O, -side)
        return self._start(p, y, q, z, np.zeros(2), speed * np.array([np.cos(angle), np.sin(angle)]), side, bot_seed)

    def reset_to(self, team_pos, team_yaw, opponent_pos, opponent_yaw, ball_pos, ball_vel=(0.0, 0.0),
                 defend_side="left", bot_seed=0):
        """Start a match in a constructed situation (tests, notebooks). Returns obs.

        team_pos (R, 2) m, team_yaw (R,) rad, R >= 1; opponent_pos (O, 2),
        opponent_yaw (O,), O >= 0; ball_pos (2,) m, ball_vel (2,) m/s; world
        frame, robots at rest, all inside the field. ``defend_side`` ``"left"``
        or ``"right"``. The counts may lie outside the configured ranges.
        """
        arr = {}
        for name, v, shape in (("team_pos", team_pos, (-1, 2)), ("team_yaw", team_yaw, (-1,)),
                               ("opponent_pos", opponent_pos, (-1, 2)), ("opponent_yaw", opponent_yaw, (-1,)),
                               ("ball_pos", ball_pos, (2,)), ("ball_vel", ball_vel, (2,))):
            a = np.asarray(v, dtype=np.float64)
            if a.size == 0 and len(shape) == 2:
                a = a.reshape(0, 2)
            ok = a.ndim == len(shape) and all(s in (-1, n) for s, n in zip(shape, a.shape))
            if not ok or not np.isfinite(a).all():
                raise ValueError(f"{name} must be finite with shape {tuple('N' if s < 0 else s for s in shape)}, "
                                 f"got {a.shape}")
            arr[name] = a
        R, O = len(arr["team_pos"]), len(arr["opponent_pos"])
        if not (1 <= R <= MAX_TEAM and O <= MAX_TEAM) or len(arr["team_yaw"]) != R or len(arr["opponent_yaw"]) != O:
            raise ValueError(f"reset_to needs 1-{MAX_TEAM} team robots and 0-{MAX_TEAM} opponents with one yaw each, "
                             f"got {R} / {len(arr['team_yaw'])} and {O} / {len(arr['opponent_yaw'])}")
        pts = np.vstack([arr["team_pos"], arr["opponent_pos"], arr["ball_pos"][None]])
        if (np.abs(pts) >= FIELD_HALF).any():
            raise ValueError("reset_to: every robot and the ball must be inside the field |x| < 9, |y| < 6 m")
        if defend_side not in SIDES:
            raise ValueError(f"defend_side must be 'left' or 'right', got {defend_side!r}")
        return self._start(arr["team_pos"], arr["team_yaw"], arr["opponent_pos"], arr["opponent_yaw"],
                           arr["ball_pos"], arr["ball_vel"], SIDES[defend_side], int(bot_seed))

    def _start(self, team_pos, team_yaw, opp_pos, opp_yaw, ball_pos, ball_vel, side, bot_seed):
        X, Y = FIELD_HALF
        slope = self.field_edge == "slope"
        pad = WALL_THICKNESS + SLOPE_RUN * slope
        w = World(bounds=(-X - pad, -Y - pad, X + pad, Y + pad))
        for rect in field_walls():
            w.add_wall(*rect, stops="all_but_ball" if slope else "all")
        if slope:
            for rect in field_walls(SLOPE_RUN):
                w.add_wall(*rect, stops="ball")
        for p, th in zip(np.vstack([team_pos, opp_pos]), np.concatenate([team_yaw, opp_yaw])):
            w.add_robot(p[0], p[1], th)
        w.add_ball(ball_pos[0], ball_pos[1], velocity=ball_vel, robot_restitution=self.kick_restitution)
        if slope:
            w.set_ball_slope((-X, -Y, X, Y), SLOPE_ACCEL)
        self.world = w.finalize()
        self.n_agents, self.n_opponents = len(team_pos), len(opp_pos)
        self.defend_goal, self.attack_goal = np.array([side * GOAL_X, 0.0]), np.array([-side * GOAL_X, 0.0])
        self.side = "left" if side < 0 else "right"
        self.hist = np.repeat(w.robot_pos[None], self.H * self.stride + 1, axis=0)   # (T, R+O, 2) world, newest last
        self.cmd = np.zeros((self.n_agents + self.n_opponents, 3))                  # last commands, body frame
        self.steps, self.ep_return, self.ep_shaping, self.done, self.outcome = 0, 0.0, 0.0, False, None
        self.completion_time_s, self.touches = float("nan"), np.zeros(self.n_agents + self.n_opponents, int)
        self._bot_seed = bot_seed
        if self.opponent_kind == "bot":
            self.opponent.reset(bot_seed)
        self._snaps = [w.snapshot()] if self.record else []
        return self._obs()

    def check_actions(self, actions):
        """Validate an (A, 3) action array; returns it as float64 (ValueError otherwise)."""
        return _checked_actions(actions, self.n_agents, 3)

    def step(self, actions, observe=True):
        """actions (A, 3) body-frame (vx, vy, yaw_rate) -> obs, reward (A,), terminated (A,), truncated (A,), info.

        One env of :func:`step_batch` (``observe=False`` returns None for obs).
        """
        r, terminated, truncated, terms = step_batch([self], [actions])
        R = self.n_agents
        touch = self.world.contact_robot_ball
        info = {"success": self.outcome == "win", "outcome": self.outcome, "completion_time_s": self.completion_time_s,
                "time_s": self.steps * self.dt, "n_robots": R, "n_opponents": self.n_opponents,
                "defend_side": self.side, "ball_touch": touch[:R].copy(), "opponent_ball_touch": touch[R:].copy(),
                "reward_terms": {k: float(v[0]) for k, v in terms.items()},
                "opponent_reward": float(sum(self.opponent_reward_terms.values())),
                "opponent_reward_terms": dict(self.opponent_reward_terms)}
        return (self._obs() if observe else None, np.full(R, float(r[0])), np.full(R, bool(terminated[0])),
                np.full(R, bool(truncated[0])), info)

    def _end_step(self, reward, opponent_terms, result, shaping=0.0):
        """Book the decision (reward, of it ``shaping`` from ``ball_approach``, ``result`` +1 win / -1 loss
        / 0 none); returns truncated."""
        self.ep_return += reward
        self.ep_shaping += shaping
        self.opponent_reward_terms = opponent_terms
        self.touches += self.world.contact_robot_ball
        truncated = result == 0 and self.steps >= self.max_steps
        if result or truncated:
            self.done, self.outcome = True, OUTCOMES[result]
        if result == 1:
            self.completion_time_s = self.steps * self.dt
        if self.record:
            self._snaps.append(self.world.snapshot())
        return truncated

    def episode_metrics(self):
        """Metrics of the match so far (for ``info["episodes"]`` of the batch)."""
        R = self.n_agents
        return {"return": self.ep_return, "shaping_return": self.ep_shaping, "length": self.steps,
                "success": self.outcome == "win",
                "outcome": self.outcome, "completion_time_s": self.completion_time_s, "n_robots": R,
                "n_opponents": self.n_opponents, "defend_side": self.side, "touches": int(self.touches[:R].sum()),
                "opponent_touches": int(self.touches[R:].sum())}

    # ---- state and observation -----------------------------------------------------
    def view(self, side="team"):
        """Who observes and how, for :func:`sim.soccer_obs.observe_batch`: robot index ranges of "us" and
        "them" in the world, the goals "us" attack and defend (2,) m, and the awareness flags."""
        R, O = self.n_agents, self.n_opponents
        if side == "team":
            return {"us": (0, R), "them": (R, R + O), "attack_goal": self.attack_goal,
                    "defend_goal": self.defend_goal, "observe_teammates": self.observe[0],
                    "observe_opponents": self.observe[1]}
        if side == "opponents":
            return {"us": (R, R + O), "them": (0, R), "attack_goal": self.defend_goal,
                    "defend_goal": self.attack_goal, "observe_teammates": self.opponent_observe[0],
                    "observe_opponents": self.opponent_observe[1]}
        raise ValueError(f"side must be 'team' or 'opponents', got {side!r}")

    def world_state(self, view="team"):
        """World-frame state from one team's side (``view`` "team" = the learning team, or "opponents").

        ``team (n, 6)`` that side's robots and ``opponents (m, 6)`` the others, rows
        ``[x, y, yaw, vx, vy, yaw_rate]`` (m, rad, m/s, rad/s); ``ball (4,)`` ``[x, y, vx, vy]``;
        ``attack_goal (2,)`` and ``defend_goal (2,)`` the goal centres that side attacks and defends (m).
        """
        if self.world is None:
            raise ValueError("call reset() before world_state()")
        v, w = self.view(view), self.world
        rows = np.column_stack([w.robot_pos, w.robot_yaw, w.robot_vel, w.robot_omega])
        return {"team": rows[slice(*v["us"])].copy(), "opponents": rows[slice(*v["them"])].copy(),
                "ball": np.concatenate([w.ball_pos, w.ball_vel]), "attack_goal": v["attack_goal"].copy(),
                "defend_goal": v["defend_goal"].copy()}

    def entity_counts(self, side="team"):
        """Entities per category in the observation of ``side`` now: {"teammates": n - 1 or 0, "opponents": m or 0}."""
        v = self.view(side)
        n, m = v["us"][1] - v["us"][0], v["them"][1] - v["them"][0]
        return {"teammates": (n - 1) * v["observe_teammates"], "opponents": m * v["observe_opponents"]}

    def _obs(self):
        k = self.entity_counts()
        obs = observe_batch([self], self.n_agents, k["teammates"], k["opponents"])
        del obs["agent_mask"]
        return obs

    def opponent_observation(self):
        """The opponents' own observation now (same keys and layout as the learning team's, their side)."""
        if self.world is None:
            raise ValueError("call reset() before opponent_observation()")
        k = self.entity_counts("opponents")
        obs = observe_batch([self], self.n_opponents, k["teammates"], k["opponents"], side="opponents")
        del obs["agent_mask"]
        return obs

    @staticmethod
    def step_batch(envs, actions):
        """Step several envs at once: :func:`step_batch`."""
        return step_batch(envs, actions)

    @staticmethod
    def observe_batch(envs, slots, counts):
        """The learning teams' observations in slot layout: :func:`sim.soccer_obs.observe_batch`."""
        return observe_batch(envs, slots, counts["teammates"], counts["opponents"])

    # ---- rendering ---------------------------------------------------------------
    def render(self, path=None, window=None, title=None):
        """GIF of the recorded match at ``path`` (returns the path), or a figure of now when None.

        The learning team blue, the opponents purple, each goal outlined in the colour of the team that defends it.
        ``window`` (GIF only): ``(t0_s, t1_s)``, the part of the match to show, in s of match time, every
        decision a frame and the clock running from ``t0_s``; default the whole match, at most 90 frames.
        ``title`` replaces the default "soccer R v O: outcome".
        """
        if self.world is None:
            raise ValueError("call reset() before render()")
        R, O = self.n_agents, self.n_opponents
        colours = [SOCCER_TEAMS[0]] * R + [SOCCER_TEAMS[1]] * O
        goals, gcol = np.stack([self.defend_goal, self.attack_goal]), SOCCER_TEAMS
        title = title or (f"soccer {R} v {O}" + (", light grey: the ball's slope" if self.field_edge == "slope" else "")
                          + (f": {self.outcome}" if self.outcome else ""))
        m = SLOPE_RUN + 0.5 if self.field_edge == "slope" else 1.0       # m of margin around the field
        extent = (-FIELD_HALF[0] - m, -FIELD_HALF[1] - m, FIELD_HALF[0] + m, FIELD_HALF[1] + m)
        if path is not None:
            if not self._snaps:
                raise ValueError("nothing recorded: create the env with record=True")
            snaps, t0_s, frames = self._snaps, 0.0, 90
            if window is not None:                  # snapshot k is the state after k decisions
                k0 = max(0, int(round(window[0] / self.dt)))
                k1 = min(len(snaps), int(round(window[1] / self.dt)) + 1)
                if k1 <= k0:
                    raise ValueError(f"window {window} s holds no recorded state (the match lasted "
                                     f"{(len(snaps) - 1) * self.dt:.1f} s)")
                snaps, t0_s, frames = snaps[k0:k1], k0 * self.dt, k1 - k0
            return save_gif(self.world, snaps, path, goals, fps=int(round(1 / self.dt)), extent=extent,
                            title=title, marks="soccer", colours=colours, goal_radius=GOAL_RADIUS, goal_colours=gcol,
                            max_frames=frames, t0_s=t0_s)
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(8, 6))
        draw(self.world, ax, goals=goals, colours=colours, goal_radius=GOAL_RADIUS, goal_colours=gcol)
        ax.set_xlim(extent[0], extent[2])
        ax.set_ylim(extent[1], extent[3])
        ax.set_title(f"{title}, t = {self.steps * self.dt:.1f} s")
        return fig


def scored(p0, p1, goal, radius=GOAL_RADIUS):
    """Did the ball's centre pass within ``radius`` of ``goal`` on the segment p0 -> p1? (E, 2) each -> (E,) bool."""
    d = p1 - p0
    L2 = (d * d).sum(1)
    t = np.clip(((goal - p0) * d).sum(1) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    q = p0 + t[:, None] * d - goal
    return np.hypot(q[:, 0], q[:, 1]) <= radius


def behind_ball(ball, goal, gap=BEHIND_BALL):
    """The point ``gap`` m behind ``ball`` (2,) on the line from ``goal`` (2,) through it, world frame (m):
    where a robot pushes the ball straight at the goal. The ball itself when it sits on the goal's centre."""
    to_goal = np.asarray(goal, dtype=np.float64) - ball
    n = np.hypot(to_goal[0], to_goal[1])
    return ball - gap * to_goal / n if n > 1e-9 else np.array(ball, dtype=np.float64)


def ball_potential(envs, robot_pos, ball_pos):
    """The optional shaping's potential ``Phi = -min_i |p_i - q|`` (m) of each side, ``q`` the ball
    (``ball_shaping_point="ball"``) or the point behind it as seen from the goal that side attacks
    (``"behind"``): (2E,), rows 0..E-1 the learning teams, E..2E-1 the opponents (0 for a side
    without robots). robot_pos: one (A_e + O_e, 2) array per env, ball_pos (E, 2), world frame."""
    out = np.zeros(2 * len(envs))
    for e, (env, p, b) in enumerate(zip(envs, robot_pos, ball_pos)):
        for side, rows, goal in ((0, p[:env.n_agents], env.attack_goal), (1, p[env.n_agents:], env.defend_goal)):
            if len(rows):
                q = b if env.ball_shaping_point == "ball" else behind_ball(b, goal)
                out[side * len(envs) + e] = -np.sqrt(((rows - q) ** 2).sum(axis=1)).min()
    return out


def step_batch(envs, actions):
    """Step several SoccerEnvs (same options) by one decision; rewards computed at once.

    ``actions`` one (A_e, 3) array per env; they and every opponent's commands
    are validated before any env moves (ValueError, nothing changes). The
    worlds run their 5 physics steps together (:func:`sim.world.step_worlds`).
    Returns ``reward (E,)``, ``terminated (E,)`` (a goal either way),
    ``truncated (E,)`` (time-out) and the learning teams' ``{term: (E,)}``.
    """
    e0 = envs[0]
    for env, a in zip(envs, actions):
        if env.world is None or env.done:
            raise ValueError("episode not started or already ended: call reset()")
        if (env.dt, env.scales, env.ball_shaping, env.reward_gamma, env.ball_shaping_point) != (
                e0.dt, e0.scales, e0.ball_shaping, e0.reward_gamma, e0.ball_shaping_point):
            raise ValueError("step_batch: the envs must share dt, reward scales, ball_shaping, "
                             "ball_shaping_point and reward_gamma")
        env.check_actions(a)
    opp = opponent_commands(envs)
    worlds = [env.world for env in envs]
    ball0 = np.stack([w.ball_pos for w in worlds])
    phi0 = ball_potential(envs, [w.robot_pos.copy() for w in worlds], ball0) if e0.ball_shaping else None
    for env, w, a, o in zip(envs, worlds, actions, opp):
        cmd = np.concatenate([np.clip(np.asarray(a, dtype=np.float64), e0.action_low, e0.action_high),
                              clip_command(o)])
        env.cmd = w.set_velocity_commands(cmd).copy()
        w.clear_contacts()
    step_worlds(worlds, e0.decimation)
    for env, w in zip(envs, worlds):
        env.steps += 1
        env.hist[:-1] = env.hist[1:].copy()
        env.hist[-1] = w.robot_pos
    # both teams at once: rows 0..E-1 the learning teams, E..2E-1 the opponents (their goals swapped)
    E = len(envs)
    ball = np.tile(np.stack([w.ball_pos for w in worlds]), (2, 1))
    ball_v = np.tile(np.stack([w.ball_vel for w in worlds]), (2, 1))
    attack = np.stack([env.attack_goal for env in envs] + [env.defend_goal for env in envs])
    goals = scored(np.tile(ball0, (2, 1)), ball, attack)
    result = goals[:E].astype(int) - goals[E:].astype(int)                           # +1 win, -1 loss, 0
    n = np.array([env.n_agents for env in envs] + [env.n_opponents for env in envs])
    live = np.arange(n.max()) < n[:, None]
    pos = padded(live, [w.robot_pos[:env.n_agents] for env, w in zip(envs, worlds)]
                 + [w.robot_pos[env.n_agents:] for env, w in zip(envs, worlds)])
    both = reward_terms_batch(pos, live, ball, ball_v, attack, np.concatenate([result, -result]), e0.dt, e0.scales)
    if phi0 is not None:       # gamma Phi' - Phi, Phi' = 0 once a goal ends the match (Ng et al. 1999)
        phi1 = np.where(np.tile(result != 0, 2), 0.0, ball_potential(envs, [w.robot_pos for w in worlds], ball[:E]))
        both["ball_approach"] = e0.ball_shaping * (e0.reward_gamma * phi1 - phi0)
    terms, oterms = {k: v[:E] for k, v in both.items()}, {k: v[E:] for k, v in both.items()}
    reward = sum(terms.values())
    truncated = np.zeros(len(envs), bool)
    for e, env in enumerate(envs):
        truncated[e] = env._end_step(float(reward[e]), {k: float(v[e]) for k, v in oterms.items()}, int(result[e]),
                                     float(terms["ball_approach"][e]) if "ball_approach" in terms else 0.0)
    return reward, result != 0, truncated, terms
