"""The 2D world: a top-down pymunk scene of legged robots, boxes, a ball and walls.

Read this file top to bottom; it is the whole physics layer the tasks use.

Frames and units. World frame: x east, y north, metres, radians, seconds.
Body frame of a robot: x forward, y left, origin at the robot's centre.
A world vector ``v_w`` is seen in the body frame of a robot with yaw ``th`` as
``v_b = R(th)^T v_w`` with ``R(th) = [[cos, -sin], [sin, cos]]`` (:mod:`sim.frames`,
re-exported here: :func:`world_to_body`, :func:`body_to_world`, :func:`write_in_body_frames`).

The robot (docs/translation.md, "The robot"). A legged robot abstracted kinematically: a 0.8 m x
0.5 m box of 50 kg. Its command is a body-frame velocity ``(vx, vy, yaw_rate)``
bounded to ``|vx| <= 2 m/s``, ``|vy| <= 1 m/s``, ``|yaw_rate| <= 1.5 rad/s``.
The command is tracked by pymunk's *control body* pattern: a kinematic body
moves with the commanded velocity and drags the robot through a PivotJoint
(linear) and a GearJoint (angular) with finite ``max_force`` and
``max_bias = 0``. The joints only match velocities, with bounded force, so a
robot pushes a box with finite force and a wall stops it.

Ground friction for boxes and the ball uses the same joints against the
static body with ``max_force = mu * m * g`` (Coulomb friction on a flat floor).

Walls are static axis-aligned rectangles. They are also rasterised once per
episode (0.05 m cells) so the robot's local occupancy map -- the paper's
4.35 m x 2.85 m height scan, sampled on a 0.15 m grid of 29 x 19 points -- is
a vectorised NumPy lookup, not thousands of pymunk queries. A wall stops
everything, or everything but the ball, or only the ball (collision
filters); the raster holds the walls that stop robots.

A slope for the ball (:meth:`World.set_ball_slope`, the soccer field's edge):
outside a rectangle of flat floor, the ball's centre feels a horizontal
acceleration back towards it, per axis, ``a`` m/s^2 (a 45 deg slope: ``g sin
45 cos 45 = g / 2``), added to its velocity before every physics step.

Speed. pymunk steps a few bodies in microseconds, so the Python around it is
what a user waits for: states are read and written in bulk (:mod:`sim.pymunk_calls`),
and :func:`step_worlds` steps many worlds with one pass of NumPy over all their
robots. Reproducibility: the same inputs and commands give bit-identical worlds,
alone or in a batch; tasks rebuild a fresh World on every reset. Drawing: :mod:`sim.render`.
"""

from __future__ import annotations

import functools
from itertools import accumulate

import numpy as np
import pymunk
import pymunk.batch as pb

from .frames import body_to_world, world_to_body, write_in_body_frames  # noqa: F401  (sim.world.* for the tasks)
from .pymunk_calls import space_calls

DT = 0.02                                   # physics step (s), 50 Hz
G = 9.81                                    # m/s^2
ROBOT_SIZE = (0.8, 0.5)                     # length (x), width (y), m
ROBOT_MASS = 50.0                           # kg
CMD_LOW = np.array([-2.0, -1.0, -1.5])      # body-frame (vx m/s, vy m/s, yaw_rate rad/s)
CMD_HIGH = np.array([2.0, 1.0, 1.5])
ROBOT_MAX_FORCE = 600.0                     # N, tracking force limit (~1.2 g on 50 kg)
ROBOT_MAX_TORQUE = 60.0                     # N m
MAP_RES = 0.15                              # local-map point spacing (m)
MAP_NX, MAP_NY = 29, 19                     # 29 * 0.15 = 4.35 m, 19 * 0.15 = 2.85 m
RASTER_RES = 0.05                           # wall raster cell (m)

WALL, ROBOT, BOX, BALL = 1, 2, 3, 4         # collision types
WALL_STOPS = ("all", "all_but_ball", "ball")   # what a wall stops (add_wall's ``stops``)
# collision filter bits: an all-but-ball wall lets the ball through, a ball-only wall every other body
_ALL_BUT_BALL_WALL, _BALL_ONLY_WALL = 0b01, 0b10
_ALL_BITS = pymunk.ShapeFilter.ALL_MASKS()


def clip_command(cmd):
    """Clip body-frame commands (R, 3) to the robot's bounds; NaN/inf -> ValueError."""
    cmd = np.asarray(cmd, dtype=np.float64)
    if not np.isfinite(cmd).all():
        raise ValueError(f"command must be finite, got {cmd!r}")
    return np.clip(cmd, CMD_LOW, CMD_HIGH)


def position_commands(pos, yaw, targets, kp, kp_yaw, turn_radius):
    """The controller of :meth:`World.set_position_targets`: body-frame ``(vx, vy, yaw_rate)`` (R, 3).

    pos (R, 2) m, yaw (R,) rad, targets (R, 2) m, world frame; gains floats or (R,) arrays.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = targets[:, 0] - pos[:, 0], targets[:, 1] - pos[:, 1]
    ex, ey = c * dx + s * dy, c * dy - s * dx                     # target in the body frame
    vx, vy = kp * ex, kp * ey
    scale = np.minimum(np.minimum(CMD_HIGH[0] / (np.abs(vx) + 1e-12),
                                  CMD_HIGH[1] / (np.abs(vy) + 1e-12)), 1.0)
    wz = np.clip(kp_yaw * np.arctan2(ey, ex), CMD_LOW[2], CMD_HIGH[2])
    wz[ex * ex + ey * ey <= turn_radius * turn_radius] = 0.0
    cmd = np.empty((len(wz), 3))
    cmd[:, 0], cmd[:, 1], cmd[:, 2] = vx * scale, vy * scale, wz
    return cmd


def local_map_offsets(stride=1):
    """Body-frame sample points of the local map: (nx, ny, 2) m.

    ``stride=1`` is the paper's 29 x 19 grid at 0.15 m; ``stride=2`` keeps
    every other point (15 x 10 at 0.30 m) over the same 4.35 m x 2.85 m area.
    Index ``[i, j]`` is ``x = xs[i]`` (forward), ``y = ys[j]`` (left).
    """
    xs = np.arange(-(MAP_NX // 2), MAP_NX // 2 + 1, stride) * MAP_RES
    ys = np.arange(-(MAP_NY // 2), MAP_NY // 2 + 1, stride) * MAP_RES
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)


_map_offsets = functools.lru_cache(maxsize=None)(local_map_offsets)     # shared: read only


def _set_restitution(arbiter, space, restitution):
    """pymunk pre-solve callback: the contact's restitution (robot-ball kicks, :meth:`World.add_ball`)."""
    arbiter.restitution = restitution


class World:
    """A pymunk scene. Add walls/robots/boxes/ball, then :meth:`finalize`, then step.

    State arrays after every step (world frame): ``robot_pos (R, 2)`` m,
    ``robot_yaw (R,)`` rad, ``robot_vel (R, 2)`` m/s, ``robot_omega (R,)`` rad/s,
    ``box_pos (B, 2)``, ``box_yaw (B,)``, ``box_vel (B, 2)``, ``ball_pos (2,)``,
    ``ball_vel (2,)``. Contact bookkeeping since :meth:`clear_contacts`:
    ``contact_robot_wall (R,)``, ``contact_robot_robot (R, R)``,
    ``contact_robot_box (R, B)``, ``contact_robot_ball (R,)`` bool.
    """

    def __init__(self, bounds=(-40.0, -40.0, 40.0, 40.0), dt=DT):
        xmin, ymin, xmax, ymax = map(float, bounds)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax) with max > min, got {bounds}")
        self.bounds, self.dt = (xmin, ymin, xmax, ymax), float(dt)
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        _ = self.space.static_body      # created lazily by pymunk: create it now so bulk get/set sees it
        self.walls: list[tuple[float, float, float, float]] = []
        self.wall_stops: list[str] = []          # per wall: "all", "all_but_ball" or "ball"
        self.ball_slope = None                   # (flat lower corner (2,), upper corner (2,), accel m/s^2)
        self.robots, self._ctrl, self.boxes, self.ball = [], [], [], None
        self._finalized = False

    # ---- building -------------------------------------------------------------
    def add_wall(self, xmin, ymin, xmax, ymax, stops="all"):
        """Static axis-aligned rectangle [xmin, xmax] x [ymin, ymax] (m, world frame) that stops ``stops``:
        ``"all"`` bodies, ``"all_but_ball"`` (robots and boxes; the ball passes), or only the ``"ball"``."""
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"wall needs xmax > xmin and ymax > ymin, got {(xmin, ymin, xmax, ymax)}")
        if stops not in WALL_STOPS:
            raise ValueError(f"stops must be one of {WALL_STOPS}, got {stops!r}")
        self._check_building()
        shape = pymunk.Poly(self.space.static_body,
                            [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)])
        # pymunk multiplies elasticities: walls 1.0 so the ball (0.8) bounces, robots (0) do not
        shape.friction, shape.elasticity, shape.collision_type = 0.5, 1.0, WALL
        if stops != "all":
            bit = _ALL_BUT_BALL_WALL if stops == "all_but_ball" else _BALL_ONLY_WALL
            shape.filter = pymunk.ShapeFilter(categories=bit)
        self.space.add(shape)
        self.walls.append((float(xmin), float(ymin), float(xmax), float(ymax)))
        self.wall_stops.append(stops)

    def set_ball_slope(self, flat, accel):
        """Outside ``flat`` = (xmin, ymin, xmax, ymax) m the ball's centre is on a slope that pulls it back
        with ``accel`` m/s^2 per axis (module docstring). Call before :meth:`finalize`, after :meth:`add_ball`."""
        self._check_building()
        if self.ball is None:
            raise ValueError("set_ball_slope needs a ball (add_ball first)")
        xmin, ymin, xmax, ymax = map(float, flat)
        if not (xmax > xmin and ymax > ymin and np.isfinite([xmin, ymin, xmax, ymax]).all()):
            raise ValueError(f"flat must be (xmin, ymin, xmax, ymax) with max > min, got {flat!r}")
        if not (np.isfinite(accel) and accel > 0):
            raise ValueError(f"accel must be a finite number > 0 (m/s^2), got {accel!r}")
        self.ball_slope = (np.array([xmin, ymin]), np.array([xmax, ymax]), float(accel))

    def add_robot(self, x, y, yaw=0.0):
        """A robot at (x, y) m with heading yaw rad; returns its index."""
        self._check_building()
        body = pymunk.Body(ROBOT_MASS, pymunk.moment_for_box(ROBOT_MASS, ROBOT_SIZE))
        body.position, body.angle = (float(x), float(y)), float(yaw)
        shape = pymunk.Poly.create_box(body, ROBOT_SIZE)
        shape.friction, shape.elasticity, shape.collision_type = 0.5, 0.0, ROBOT
        shape.filter = pymunk.ShapeFilter(mask=_ALL_BITS ^ _BALL_ONLY_WALL)
        ctrl = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        ctrl.position = body.position
        self.space.add(body, shape, ctrl, *self._drag_joints(ctrl, body, ROBOT_MAX_FORCE,
                                                             ROBOT_MAX_TORQUE))
        self.robots.append(body)
        self._ctrl.append(ctrl)
        return len(self.robots) - 1

    def add_box(self, x, y, yaw=0.0, size=0.5, mass=5.0, mu=0.5):
        """A square box (side ``size`` m, ``mass`` kg) with ground friction coefficient mu."""
        self._check_building()
        body = pymunk.Body(mass, pymunk.moment_for_box(mass, (size, size)))
        body.position, body.angle = (float(x), float(y)), float(yaw)
        shape = pymunk.Poly.create_box(body, (size, size))
        shape.friction, shape.elasticity, shape.collision_type = 0.5, 0.1, BOX
        shape.filter = pymunk.ShapeFilter(mask=_ALL_BITS ^ _BALL_ONLY_WALL)
        f = mu * mass * G
        # Torque limit: friction force times the mean lever arm of a uniform square (~0.38 side).
        self.space.add(body, shape, *self._drag_joints(self.space.static_body, body, f, 0.38 * size * f))
        self.boxes.append(body)
        return len(self.boxes) - 1

    def add_ball(self, x, y, radius=0.25, mass=0.45, mu=0.05, elasticity=0.8, velocity=(0.0, 0.0),
                 robot_restitution=0.0):
        """The ball: light and bouncy, rolling resistance as friction coefficient mu; ``velocity`` (2,) m/s.

        ``robot_restitution`` in [0, 1]: the restitution of robot-ball contacts. pymunk multiplies
        the two shapes' elasticities, and a robot's is 0 (it must not bounce off walls or robots), so
        by default a robot only pushes the ball, which then never moves faster than the robot
        (2 m/s). With e > 0 a robot driving into the ball at v sends it off at up to about
        (1 + e) v (a kick; a pre-solve callback sets the contact's restitution, other contacts unchanged).
        """
        self._check_building()
        if self.ball is not None:
            raise ValueError("the world already has a ball")
        if not (isinstance(robot_restitution, (int, float, np.integer, np.floating)) and 0 <= robot_restitution <= 1):
            raise ValueError(f"robot_restitution must be a number in [0, 1], got {robot_restitution!r}")
        if robot_restitution > 0:
            self.space.on_collision(ROBOT, BALL, pre_solve=_set_restitution, data=float(robot_restitution))
        body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, radius))
        body.position, body.velocity = (float(x), float(y)), (float(velocity[0]), float(velocity[1]))
        shape = pymunk.Circle(body, radius)
        shape.filter = pymunk.ShapeFilter(mask=_ALL_BITS ^ _ALL_BUT_BALL_WALL)
        shape.friction, shape.elasticity, shape.collision_type = 0.3, elasticity, BALL
        f = mu * mass * G
        self.space.add(body, shape, *self._drag_joints(self.space.static_body, body, f, radius * f))
        self.ball = body

    @staticmethod
    def _drag_joints(anchor, body, max_force, max_torque):
        pivot = pymunk.PivotJoint(anchor, body, (0, 0), (0, 0))
        gear = pymunk.GearJoint(anchor, body, 0.0, 1.0)
        pivot.max_bias, gear.max_bias = 0.0, 0.0          # match velocity only, never position
        pivot.max_force, gear.max_force = float(max_force), float(max_torque)
        return pivot, gear

    def _check_building(self):
        if self._finalized:
            raise ValueError("world is finalized; build a new World to change the scene")

    def finalize(self):
        """Freeze the scene: rasterise walls, index bodies for bulk get/set, read the state."""
        self._check_building()
        self._finalized = True
        xmin, ymin, xmax, ymax = self.bounds
        nx = int(np.ceil((xmax - xmin) / RASTER_RES))
        ny = int(np.ceil((ymax - ymin) / RASTER_RES))
        self.raster = np.zeros((nx, ny), dtype=bool)     # [i, j]: cell centre x0+(i+.5)res, y0+(j+.5)res
        for (x0, y0, x1, y1), stops in zip(self.walls, self.wall_stops):
            if stops == "ball":                          # the raster is what stops a robot
                continue
            i0 = max(int(np.ceil((x0 - xmin) / RASTER_RES - 0.5)), 0)
            i1 = min(int(np.floor((x1 - xmin) / RASTER_RES - 0.5)), nx - 1)
            j0 = max(int(np.ceil((y0 - ymin) / RASTER_RES - 0.5)), 0)
            j1 = min(int(np.floor((y1 - ymin) / RASTER_RES - 0.5)), ny - 1)
            if i1 >= i0 and j1 >= j0:
                self.raster[i0:i1 + 1, j0:j1 + 1] = True
        self._padded = np.ones((nx + 2, ny + 2), dtype=bool)
        self._padded[1:-1, 1:-1] = self.raster
        self._padded_flat = self._padded.ravel()
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = list(memoryview(buf.int_buf()).cast("P"))
        row = {bid: k for k, bid in enumerate(ids)}
        self._n_bodies = len(ids)
        self._robot_rows = np.array([row[b.id] for b in self.robots], dtype=np.intp)
        self._ctrl_rows = np.array([row[b.id] for b in self._ctrl], dtype=np.intp)
        self._box_rows = np.array([row[b.id] for b in self.boxes], dtype=np.intp)
        self._ball_row = None if self.ball is None else row[self.ball.id]
        # Contact bookkeeping: body id -> (kind, index)
        self._kind = {self.space.static_body.id: ("wall", 0)}
        self._kind.update({b.id: ("robot", i) for i, b in enumerate(self.robots)})
        self._kind.update({b.id: ("box", i) for i, b in enumerate(self.boxes)})
        if self.ball is not None:
            self._kind[self.ball.id] = ("ball", 0)
        self._getbuf, self._setbuf, self._arbbuf = pb.Buffer(), pb.Buffer(), pb.Buffer()
        self._calls = space_calls(self.space, self.dt, self._setbuf, self._getbuf, self._arbbuf)
        self._rec = np.empty((self._n_bodies, 3))  # velocity records of the bulk set (step_worlds scratch)
        R = len(self.robots)
        self._cmd = np.zeros((R, 3))               # body-frame velocity commands; stale while tracking targets
        self._targets = None                       # world-frame position targets (R, 2) or None
        self.box_yaw, self.box_pos, self.box_vel = np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2))
        self.time = 0.0
        self.clear_contacts()
        self._read_state()
        return self

    # ---- stepping ---------------------------------------------------------------
    def set_velocity_commands(self, cmd):
        """Body-frame velocity commands (R, 3) = (vx m/s, vy m/s, yaw_rate rad/s), clipped to bounds."""
        cmd = np.asarray(cmd, dtype=np.float64)
        if cmd.shape != (len(self.robots), 3):
            raise ValueError(f"cmd must have shape ({len(self.robots)}, 3), got {cmd.shape}")
        self._cmd[:], self._targets = clip_command(cmd), None
        return self._cmd

    def set_position_targets(self, targets_w, kp=2.0, kp_yaw=2.0, turn_radius=0.4):
        """Track world-frame target points (R, 2) m with the simple position controller.

        At the start of every :meth:`step` call (the tasks call ``step(5)`` once
        per 0.1 s decision, so a 10 Hz position loop), with ``e_b`` the target in
        the body frame (m): ``v = kp * e_b`` scaled down, direction kept, to fit
        ``|vx| <= 2``, ``|vy| <= 1``; ``yaw_rate = kp_yaw * atan2(e_y, e_x)``
        (turn to face the target, clipped to 1.5 rad/s) while
        ``|e_b| > turn_radius``, else 0. The resulting body-frame command is then
        held (and rotated with the robot) for the physics steps of that call.
        """
        t = np.asarray(targets_w, dtype=np.float64)
        if t.shape != (len(self.robots), 2) or not np.isfinite(t).all():
            raise ValueError(f"targets_w must be finite with shape ({len(self.robots)}, 2), got {t.shape}")
        self._targets, self._gains = t, (float(kp), float(kp_yaw), float(turn_radius))

    def step(self, n=1):
        """Advance ``n`` physics steps of ``dt`` s, tracking the current commands/targets.

        Each physics step the body-frame command is rotated into the world frame
        (with the yaw the robot reaches at the end of the step) and given to its
        control body. (:func:`step_worlds` of this world alone.)
        """
        step_worlds([self], n)

    def _read_state(self):
        # rows [angle, x, y, vx, vy, omega] (sim.pymunk_calls.STATE), copied out of pymunk's buffer
        self._state = np.frombuffer(self._calls.get_state(), dtype=np.float64).reshape(self._n_bodies, 6).copy()
        self._derive_state()

    def _derive_state(self, r=None):
        # r: the robots' rows of the state, if the caller has gathered them (step_worlds)
        s = self._state
        r = s[self._robot_rows] if r is None else r
        self.robot_yaw, self.robot_pos, self.robot_vel, self.robot_omega = r[:, 0], r[:, 1:3], r[:, 3:5], r[:, 5]
        if self.boxes:
            b = s[self._box_rows]
            self.box_yaw, self.box_pos, self.box_vel = b[:, 0], b[:, 1:3], b[:, 3:5]
        if self.ball is not None:
            ball = s[self._ball_row].copy()            # s may change in place at the next step
            self.ball_pos, self.ball_vel = ball[1:3], ball[3:5]

    # ---- contacts -----------------------------------------------------------------
    def clear_contacts(self):
        """Reset the contact flags (robot-wall (R,), robot-robot (R, R), ...) before a decision."""
        R, B = len(self.robots), len(self.boxes)
        self.contact_robot_wall, self.contact_robot_ball = np.zeros(R, dtype=bool), np.zeros(R, dtype=bool)
        self.contact_robot_robot = np.zeros((R, R), dtype=bool)
        self.contact_robot_box = np.zeros((R, B), dtype=bool)

    def _record_contacts(self):
        # the arbiter records of every physics step of the last step() call, each
        # (body a id, body b id, contact count): a pair touching in any of them is flagged
        if not self._calls.has_arbiters():
            return
        ints = memoryview(self._arbbuf.int_buf()).cast("P")
        pairs = {(a, b) for a, b, count in zip(ints[0::3], ints[1::3], ints[2::3]) if count}
        self._arbbuf.clear()                           # empty for the next step() call
        for a, b in pairs:
            (ka, ia), (kb, ib) = self._kind.get(a, ("?", 0)), self._kind.get(b, ("?", 0))
            if kb == "robot":
                (ka, ia), (kb, ib) = (kb, ib), (ka, ia)
            if ka != "robot":
                continue
            if kb == "wall":
                self.contact_robot_wall[ia] = True
            elif kb == "robot":
                self.contact_robot_robot[ia, ib] = self.contact_robot_robot[ib, ia] = True
            elif kb == "box":
                self.contact_robot_box[ia, ib] = True
            elif kb == "ball":
                self.contact_robot_ball[ia] = True

    # ---- sensing ------------------------------------------------------------------
    def occupied(self, points_w):
        """Wall occupancy at world points (..., 2) m -> (...) bool; outside the bounds counts as wall."""
        p = np.asarray(points_w, dtype=np.float64)
        k = _raster_index(p[..., 0], p[..., 1], *self.bounds[:2], *self._padded.shape)
        return np.take(self._padded_flat, k)

    def local_map(self, stride=1, pos=None, yaw=None):
        """Each robot's local occupancy map: (R, nx, ny) float (1 = wall), body frame.

        Point ``[r, i, j]`` is at ``local_map_offsets(stride)[i, j]`` in robot
        ``r``'s body frame (x forward, y left). ``pos (R, 2)``/``yaw (R,)``
        default to the robots' current poses.
        """
        pos = self.robot_pos if pos is None else np.asarray(pos, dtype=np.float64)
        yaw = self.robot_yaw if yaw is None else np.asarray(yaw, dtype=np.float64)
        return _local_maps([self], [len(pos)], pos, yaw, stride)

    def snapshot(self):
        """Copy of the drawable state (for animations): dict of arrays."""
        return {"robot_pos": self.robot_pos.copy(), "robot_yaw": self.robot_yaw.copy(),
                "box_pos": self.box_pos.copy(), "box_yaw": self.box_yaw.copy(),
                "ball_pos": None if self.ball is None else self.ball_pos.copy()}


# ---- stepping and sensing several worlds at once -----------------------------------
def step_worlds(worlds, n=1):
    """Advance each of several finalized worlds by ``n`` physics steps: :meth:`World.step` for a batch.

    The NumPy work runs once over all worlds' robots, pymunk is called per world.
    Every world ends bit for bit as after its own ``step(n)`` (the same element-wise arithmetic).
    """
    worlds = list(worlds)
    if not all(w._finalized for w in worlds):
        raise ValueError("call finalize() before step()")
    if not worlds:
        return
    n_r = [len(w.robots) for w in worlds]
    # Stacked: world k's bodies are rows b0[k]:b0[k+1] of the state S [angle, x, y, vx, vy, omega]
    # (world frame), its robots rows r0[k]:r0[k+1] of cmd (body frame); robots/ctrl index the
    # robots'/control bodies' rows of S. A world alone works on its own arrays.
    b0, r0 = list(accumulate([w._n_bodies for w in worlds], initial=0)), list(accumulate(n_r, initial=0))
    if len(worlds) == 1:
        w = worlds[0]
        S, robots, ctrl, cmd, rec = w._state, w._robot_rows, w._ctrl_rows, w._cmd, w._rec
    else:
        S = np.concatenate([w._state for w in worlds])
        first = np.repeat(b0[:-1], n_r)                     # each robot's world's first row in S
        robots = np.concatenate([w._robot_rows for w in worlds]) + first
        ctrl = np.concatenate([w._ctrl_rows for w in worlds]) + first
        cmd = np.concatenate([w._cmd for w in worlds])
        rec = np.empty((len(S), 3))             # velocity records of the bulk set
    tracking = [w for w in worlds if w._targets is not None]
    if tracking:                                # the position loop, once per call (10 Hz in the tasks)
        sel = slice(None) if len(tracking) == len(worlds) else np.repeat([w in tracking for w in worlds], n_r)
        gains = tracking[0]._gains              # (kp, kp_yaw, turn_radius), or one row per robot:
        if any(w._gains != gains for w in tracking):
            gains = np.repeat([w._gains for w in tracking], [len(w.robots) for w in tracking], axis=0).T
        targets = np.concatenate([w._targets for w in tracking]) if len(tracking) > 1 else tracking[0]._targets
        cmd[sel] = position_commands(S[robots[sel], 1:3], S[robots[sel], 0], targets, *gains)
    vx, vy, wz = cmd.T                          # held for the n steps
    dt = worlds[0].dt
    dwz = (dt if all(w.dt == dt for w in worlds) else np.repeat([w.dt for w in worlds], n_r)) * wz
    row = S.strides[0]                          # bytes per body: pymunk's state bytes go straight into S
    work = []
    for w, a, b in zip(worlds, b0, b0[1:]):
        w._setbuf.set_float_buf(rec[a:b])
        work.append((w, w._calls, len(w.robots) > 0 or w.ball_slope is not None, slice(a * row, b * row)))
    # balls on a slope, one row each: rows of S (k,), the flat floor's lower and upper corners (k, 2) m,
    # accel * dt (k, 1) m/s
    sloped = [(a + w._ball_row, *w.ball_slope[:2], w.ball_slope[2] * w.dt)
              for w, a in zip(worlds, b0) if w.ball_slope is not None]
    if sloped:
        ball_rows, flat_lo, flat_hi, dv = (np.array(c) for c in zip(*sloped))
        dv = dv[:, None]
    S_bytes = memoryview(S).cast("B")
    for _ in range(int(n)):
        if len(robots) or sloped:
            rec[:] = S[:, 3:6]                   # [vx, vy, omega] of every body, unchanged ...
        if len(robots):
            # rotate with the yaw at the end of this step (pymunk integrates velocity
            # first): the body-frame velocity then equals the command in steady state
            yaw = S[robots, 0] + dwz
            c, s = np.cos(yaw), np.sin(yaw)
            rec[ctrl, 0] = c * vx - s * vy       # ... except the control bodies:
            rec[ctrl, 1] = s * vx + c * vy       # body-frame command -> world frame
            rec[ctrl, 2] = wz
        if sloped:                               # ... and a ball off the flat floor: v += a dt towards it
            p = S[ball_rows, 1:3]
            rec[ball_rows, :2] += dv * ((p < flat_lo).astype(np.float64) - (p > flat_hi))
        for w, calls, moving, span in work:
            if moving:
                calls.set_velocities()
            calls.step()
            w.time += w.dt
            S_bytes[span] = calls.get_state()
            calls.get_arbiters()                # appended; read (and cleared) after the n steps
    robot_rows = S[robots]
    for w, a, b, ra, rb in zip(worlds, b0, b0[1:], r0, r0[1:]):
        w._state = S[a:b]                       # only ever changed in place by its own world's steps
        w._record_contacts()
        w._derive_state(robot_rows[ra:rb])


def local_maps(worlds, stride=1):
    """Every robot's local map, world by world: ``np.concatenate([w.local_map(stride) for w in worlds])``
    bit for bit, computed at once. (sum R, nx, ny) float, 1 = wall, body frame."""
    return _local_maps(worlds, [len(w.robots) for w in worlds], np.concatenate([w.robot_pos for w in worlds]),
                       np.concatenate([w.robot_yaw for w in worlds]), stride)


def _local_maps(worlds, counts, pos, yaw, stride):
    # rows counts[k] of pos (., 2) m / yaw (.,) rad (world frame) look into world k's raster
    q = _map_offsets(stride)                                        # (nx, ny, 2) body frame
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    x = pos[:, 0, None, None] + c * q[..., 0] - s * q[..., 1]       # world frame (sum R, nx, ny)
    y = pos[:, 1, None, None] + s * q[..., 0] + c * q[..., 1]
    lims = ((*worlds[0].bounds[:2], *worlds[0]._padded.shape) if len(worlds) == 1 else    # or one row per point:
            [np.repeat(v, counts)[:, None, None] for v in zip(*(w.bounds[:2] + w._padded.shape for w in worlds))])
    k = _raster_index(x, y, *lims)
    r0 = list(accumulate(counts, initial=0))
    occ = [np.take(w._padded_flat, k[a:b]) for w, a, b in zip(worlds, r0, r0[1:])]
    return (occ[0] if len(occ) == 1 else np.concatenate(occ)).astype(np.float64)


def _raster_index(x, y, xmin, ymin, nx2, ny2):
    # Flat index of points (x, y) m into a padded raster (nx2, ny2) (numbers or arrays broadcasting with x).
    # Its one-cell wall border: clipping an index into it makes every point outside the bounds read as wall.
    i = np.clip(np.floor((x - xmin) * (1.0 / RASTER_RES)) + 1, 0, nx2 - 1).astype(np.intp)
    j = np.clip(np.floor((y - ymin) * (1.0 / RASTER_RES)) + 1, 0, ny2 - 1).astype(np.intp)
    return i * ny2 + j
