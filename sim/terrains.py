"""Terrains for the navigation (MRMG) task: walls, robot spawns and goals.

Every builder has the signature ``build(rng, n_robots, n_goals, difficulty)``
and returns a dict (all world frame, metres, radians):

- ``bounds`` (xmin, ymin, xmax, ymax) of the world raster (outside = wall),
- ``walls`` list of axis-aligned rectangles (xmin, ymin, xmax, ymax),
- ``robot_pos (R, 2)``, ``robot_yaw (R,)``, ``goals (G, 2)``.

Names (docs/api.md): ``open``, ``obstacles``, ``rooms``, ``cross_corridor``,
``dead_end``, ``blocked_waypoints``. ``difficulty`` in [0, 1] scales obstacle
density (``obstacles``) and door width / room size (``rooms``); the fixed test
maps ignore it. Goals are 15-30 m from the robots' centroid (paper §III-D)
except on the three fixed test maps, whose geometry places them (documented
per builder).
"""

from __future__ import annotations

import numpy as np

ARENA = 35.0          # open-type terrains: walls at +-ARENA m around the spawn centroid
WALL_T = 0.5          # wall thickness (m)
ROBOT_CLEAR = 0.7     # spawn clearance from walls (m), > half the robot diagonal (0.47)
GOAL_CLEAR = 0.9      # goal-centre clearance from walls (m)


def _boundary(x0, y0, x1, y1, t=WALL_T):
    """Four walls of thickness t lining the inside of the rectangle."""
    return [(x0, y0, x1, y0 + t), (x0, y1 - t, x1, y1), (x0, y0, x0 + t, y1), (x1 - t, y0, x1, y1)]


def clearance_ok(p, walls, clear):
    """True where points p (N, 2) are farther than ``clear`` m from every rectangle."""
    p = np.atleast_2d(p)
    ok = np.ones(len(p), dtype=bool)
    for (x0, y0, x1, y1) in walls:
        dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
        ok &= np.hypot(dx, dy) > clear
    return ok


def spawn_robots(rng, n, centre, walls, spread=None, min_sep=1.3, box=None):
    """n robot positions near ``centre`` (>= min_sep m apart, clear of walls), random yaw.

    Returns ``(pos (n, 2) m, yaw (n,) rad)``, world frame.
    """
    centre = np.zeros(2) if centre is None else np.asarray(centre, dtype=np.float64)
    spread = 1.0 + 0.6 * n if spread is None else spread
    pos = []
    for _ in range(10000):
        if len(pos) == n:
            break
        if box is not None:
            p = rng.uniform(box[:2], box[2:])
        else:
            p = centre + rng.uniform(-spread, spread, size=2)
        if pos and np.min(np.hypot(*(np.array(pos) - p).T)) < min_sep:
            continue
        if clearance_ok(p, walls, ROBOT_CLEAR)[0]:
            pos.append(p)
    if len(pos) < n:
        raise RuntimeError(f"could not place {n} robots near {centre}")
    return np.array(pos), rng.uniform(-np.pi, np.pi, size=n)


def sample_goals(rng, n, centroid, walls, r_min=15.0, r_max=30.0, min_sep=1.5, limit=ARENA - 1.5):
    """n goals at 15-30 m from ``centroid``, clear of walls, >= min_sep apart, inside +-limit."""
    goals = []
    for _ in range(20000):
        if len(goals) == n:
            break
        r, a = rng.uniform(r_min, r_max), rng.uniform(-np.pi, np.pi)
        g = centroid + r * np.array([np.cos(a), np.sin(a)])
        if np.any(np.abs(g - centroid) > limit):
            continue
        if goals and np.min(np.hypot(*(np.array(goals) - g).T)) < min_sep:
            continue
        if clearance_ok(g, walls, GOAL_CLEAR)[0]:
            goals.append(g)
    if len(goals) < n:
        raise RuntimeError(f"could not place {n} goals")
    return np.array(goals)


def _arena(extra_walls):
    a = ARENA + WALL_T
    return (-a, -a, a, a), _boundary(-a, -a, a, a) + extra_walls


def build_open(rng, n_robots, n_goals, difficulty=0.0):
    """Flat ground inside a 71 m square arena; robots near the origin."""
    bounds, walls = _arena([])
    pos, yaw = spawn_robots(rng, n_robots, (0.0, 0.0), walls)
    return dict(bounds=bounds, walls=walls, robot_pos=pos, robot_yaw=yaw,
                goals=sample_goals(rng, n_goals, pos.mean(0), walls))


def build_obstacles(rng, n_robots, n_goals, difficulty=0.5):
    """Open arena with random rectangular pillars (0.4-2.5 m sides).

    Count ``40 + 260 * difficulty``; none within 4 m of the origin (spawn area).
    """
    pillars = []
    for _ in range(int(40 + 260 * difficulty)):
        c = rng.uniform(-ARENA + 2, ARENA - 2, size=2)
        if np.hypot(*c) < 4.0:
            continue
        w, h = rng.uniform(0.4, 2.5, size=2)
        pillars.append((c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2))
    bounds, walls = _arena(pillars)
    pos, yaw = spawn_robots(rng, n_robots, (0.0, 0.0), walls)
    return dict(bounds=bounds, walls=walls, robot_pos=pos, robot_yaw=yaw,
                goals=sample_goals(rng, n_goals, pos.mean(0), walls))


def build_rooms(rng, n_robots, n_goals, difficulty=0.5):
    """A grid of square rooms (side ``12 - 4 * difficulty`` m) joined by doors.

    Every wall between two rooms has one door of width ``3.0 - 1.6 * difficulty``
    m at a random place along it; the robots start in the room at the origin.
    """
    L = 12.0 - 4.0 * difficulty
    door = 3.0 - 1.6 * difficulty
    t = 0.3
    lines = np.arange(-L / 2 - L * np.floor((ARENA - L / 2) / L), ARENA, L)
    lines = lines[np.abs(lines) < ARENA - 1.0]
    walls = []
    cuts = np.concatenate([[-ARENA], lines, [ARENA]])
    for x in lines:                        # vertical walls, one door per room-sized span
        for y0, y1 in zip(cuts[:-1], cuts[1:]):
            d0 = rng.uniform(y0 + 0.5, max(y1 - 0.5 - door, y0 + 0.5))
            walls += [(x - t / 2, y0, x + t / 2, d0), (x - t / 2, d0 + door, x + t / 2, y1)]
    for y in lines:                        # horizontal walls
        for x0, x1 in zip(cuts[:-1], cuts[1:]):
            d0 = rng.uniform(x0 + 0.5, max(x1 - 0.5 - door, x0 + 0.5))
            walls += [(x0, y - t / 2, d0, y + t / 2), (d0 + door, y - t / 2, x1, y + t / 2)]
    walls = [w for w in walls if w[2] - w[0] > 1e-6 and w[3] - w[1] > 1e-6]
    bounds, walls = _arena(walls)
    pos, yaw = spawn_robots(rng, n_robots, (0.0, 0.0), walls, spread=min(1.0 + 0.6 * n_robots, L / 2 - 1))
    return dict(bounds=bounds, walls=walls, robot_pos=pos, robot_yaw=yaw,
                goals=sample_goals(rng, n_goals, pos.mean(0), walls))


# The cross-corridor test map (paper Fig. "Ablation study on GEE", our 2D reading):
# a 32 m square; four 14 m corner rooms around a cross-shaped corridor 4 m wide.
# Each room has one 2.5 m door in the middle of each of its two inner walls, so the
# straight line from one room's far corner to another room's far corner is blocked.
CC_SIZE, CC_HALL, CC_DOOR = 32.0, 4.0, 2.5


def _cross_corridor_walls():
    S, h, D, t = CC_SIZE, CC_HALL, CC_DOOR, WALL_T
    a, b = (S - h) / 2, (S + h) / 2            # corridor band [a, b] = [14, 18]
    m0, m1 = a / 2 - D / 2, a / 2 + D / 2      # door along the lower/left room wall
    n0, n1 = b + a / 2 - D / 2, b + a / 2 + D / 2
    walls = _boundary(0, 0, S, S)
    for y in (a - t, b):                       # horizontal inner room walls (below / above corridor)
        walls += [(0, y, m0, y + t), (m1, y, a, y + t), (b, y, n0, y + t), (n1, y, S, y + t)]
    for x in (a - t, b):                       # vertical inner room walls (left / right of corridor)
        walls += [(x, 0, x + t, m0), (x, m1, x + t, a), (x, b, x + t, n0), (x, n1, x + t, S)]
    return walls


def build_cross_corridor(rng, n_robots, n_goals, difficulty=0.0):
    """Test map: robots in the bottom-right room's far corner, goals in the other three.

    Goal k goes to corner room ``k mod 3`` (bottom-left, top-left, top-right),
    uniformly inside the 4 m x 4 m square at that room's outer corner.
    """
    S = CC_SIZE
    walls = _cross_corridor_walls()
    pos, yaw = spawn_robots(rng, n_robots, None, walls, box=np.array([S - 6.0, 1.0, S - 1.0, 6.0]),
                            min_sep=1.2)
    corners = [np.array([1.0, 1.0]), np.array([1.0, S - 5.0]), np.array([S - 5.0, S - 5.0])]
    goals = []
    for k in range(n_goals):
        for _ in range(1000):
            g = corners[k % 3] + rng.uniform(0.0, 4.0, size=2)
            if clearance_ok(g, walls, GOAL_CLEAR)[0] and (not goals or np.min(
                    np.hypot(*(np.array(goals) - g).T)) > 1.2):
                goals.append(g)
                break
        else:
            raise RuntimeError("could not place a cross_corridor goal")
    return dict(bounds=(0.0, 0.0, S, S), walls=walls, robot_pos=pos, robot_yaw=yaw, goals=np.array(goals))


def build_dead_end(rng, n_robots, n_goals, difficulty=0.0):
    """Test map (paper Fig. "Robot experiments" B, C): one robot starts in a dead end.

    Goal(s) near (18, 0). Robot 0 starts at (0, 3) in the open with a clear line
    of sight; robot 1 starts at (0, -3) inside a corridor (-3 <= x <= 6, 2.6 m
    wide) open only towards -x, i.e. facing a dead end on the goal side. Further
    robots spawn in the open near robot 0.
    """
    walls = [(-3.0, -1.6, 6.3, -1.3), (-3.0, -4.7, 6.3, -4.4), (6.0, -4.7, 6.3, -1.3)]
    bounds = (-20.5, -20.5, 40.5, 20.5)
    walls = walls + _boundary(*bounds)
    pos = [np.array([0.0, 3.0]), np.array([0.0, -3.0])][:n_robots]
    if n_robots > 2:
        extra, _ = spawn_robots(rng, n_robots - 2, (-1.0, 6.0), walls + [(-1.3, 1.7, 1.3, 4.3)], spread=2.5)
        pos += list(extra)
    goals = []
    for _ in range(10000):
        if len(goals) == n_goals:
            break
        g = np.array([18.0, 0.0]) + (rng.uniform(-4, 4, size=2) if goals else 0.0)
        if not goals or np.min(np.hypot(*(np.array(goals) - g).T)) > 1.5:
            goals.append(g)
    return dict(bounds=bounds, walls=walls, robot_pos=np.array(pos),
                robot_yaw=np.zeros(n_robots), goals=np.array(goals))


def build_blocked_waypoints(rng, n_robots, n_goals, difficulty=0.0):
    """Test map (paper "Multi-Goal Navigation with Obstacles"): waypoints on a line, one walled in.

    Goals at x = 4, 8, ..., 4 G m on y = 0 (so closer than 15 m; a fixed test
    map). The second waypoint (the only one if G = 1) is enclosed by a closed
    2.6 m square wall and cannot be reached: success is impossible; the metric
    is how many reachable waypoints get visited. Robots spawn near the origin.
    """
    goals = np.stack([4.0 * np.arange(1, n_goals + 1), np.zeros(n_goals)], -1)
    bx, _ = goals[min(1, n_goals - 1)]
    t, h = 0.3, 1.3
    cage = [(bx - h, -h, bx + h, -h + t), (bx - h, h - t, bx + h, h), (bx - h, -h, bx - h + t, h),
            (bx + h - t, -h, bx + h, h)]
    bounds = (-15.5, -15.5, 4.0 * n_goals + 15.5, 15.5)
    walls = _boundary(*bounds) + cage
    pos, yaw = spawn_robots(rng, n_robots, (-2.0, 0.0), walls, spread=1.0 + 0.6 * n_robots)
    return dict(bounds=bounds, walls=walls, robot_pos=pos, robot_yaw=yaw, goals=goals)


BUILDERS = {"open": build_open, "obstacles": build_obstacles, "rooms": build_rooms,
            "cross_corridor": build_cross_corridor, "dead_end": build_dead_end,
            "blocked_waypoints": build_blocked_waypoints}

# Terrain curriculum (terrain="curriculum"): level -> (terrain, difficulty).
# Harder after a success, easier when an episode ends with no goal reached.
CURRICULUM = [("open", 0.0), ("open", 0.0), ("obstacles", 0.0), ("obstacles", 0.5),
              ("obstacles", 1.0), ("rooms", 0.0), ("rooms", 0.5), ("rooms", 1.0),
              ("cross_corridor", 0.0), ("cross_corridor", 0.0)]
