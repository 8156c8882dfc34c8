"""Where the cross-corridor completion time goes: each goal's reach time, the robots' speed, and the route
of the robot that reaches the goal in the room diagonal to the start, for policies and the privileged
grid planner side by side.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/completion_gap.py RUN_OR_POLICY ... \
        [--episodes 100] [--seed 1000] [--figure PATH --figure-episodes 0,5]

The test map (``sim/terrains.py``): four 14 m corner rooms around a cross-shaped corridor 4 m wide
(the corridor band is 14-18 m on each axis, the centre square [14, 18]^2). The robots start in the
bottom-right room; goal k lies in room k mod 3 (bottom-left, top-left, top-right), so goal 1, in the
top-left room, is the diagonal one. From the bottom-right room the shortest way to it runs through the
centre square; a robot that gets there through the bottom-left or the top-right room takes a longer way.

Episode k is ``reset(seed=--seed + k)`` as in ``multientity reproduce navigation`` and stepped one at a
time, Beta-mean actions. Each policy plays on its own training options (``shaping`` off), the planner
(``GreedyBaseline(planner="grid")``) on the first policy's.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.baseline import GreedyBaseline  # noqa: E402
from sim.geodesic import GeodesicField  # noqa: E402
from sim.terrains import CC_HALL, CC_SIZE  # noqa: E402
from sim.world import World  # noqa: E402

LOW, HIGH = (CC_SIZE - CC_HALL) / 2, (CC_SIZE + CC_HALL) / 2        # m, the corridor band [14, 18]
DIAGONAL_GOAL = 1                                                   # goal 1: the top-left room
ROOMS = ("bottom-left", "top-left", "top-right", "bottom-right")


def region(p):
    """The part of the cross-corridor map that world-frame point ``p (2,)`` m lies in: a room's name
    (``ROOMS``), ``"centre"`` (the square where the corridor's arms cross) or ``"corridor"`` (an arm)."""
    x, y = float(p[0]), float(p[1])
    lo_x, hi_x, lo_y, hi_y = x < LOW, x > HIGH, y < LOW, y > HIGH
    if (lo_x or hi_x) and (lo_y or hi_y):
        return {(True, True): "bottom-left", (True, False): "top-left",
                (False, True): "bottom-right", (False, False): "top-right"}[(lo_x, lo_y)]
    return "corridor" if (lo_x or hi_x or lo_y or hi_y) else "centre"


def regions_visited(path):
    """The regions a path ``(T, 2)`` m passes through, in order, repeats collapsed."""
    seq = []
    for p in path:
        r = region(p)
        if not seq or seq[-1] != r:
            seq.append(r)
    return seq


def route(path, start_room="bottom-right", target_room="top-left"):
    """How a path from ``start_room`` first gets to ``target_room``: ``"centre"`` if it crosses the centre
    square and enters no other room before, ``"via <room>"`` if it enters another room first,
    ``"other"`` if it gets there along an arm only, ``"never"`` if it does not get there. ``path (T, 2)`` m,
    world frame."""
    seq = regions_visited(path)
    if target_room not in seq:
        return "never"
    before = seq[:seq.index(target_room)]
    rooms = [r for r in before if r in ROOMS and r != start_room]
    if rooms:
        return f"via {rooms[0]}"
    return "centre" if "centre" in before else "other"


def shortest_without_centre(world, start, goal):
    """The geodesic distance (m) from ``start (2,)`` to ``goal (2,)`` in ``world`` with the centre square walled
    off: the shortest way between two rooms that does not cross it (through a third room)."""
    closed = World(bounds=world.bounds)
    for rect in list(world.walls) + [(LOW, LOW, HIGH, HIGH)]:
        closed.add_wall(*rect)
    return float(GeodesicField(closed.finalize(), [goal]).distance(start)[0, 0])


def detour(path, reach_step, start_dist_m):
    """The path ``(T + 1, 2)`` m up to decision ``reach_step`` over the geodesic distance ``start_dist_m`` from
    its start to the goal it reaches then: 1 for the shortest way (less when it cuts a corner the planning
    grid's inflated walls keep it from), more for a longer one."""
    seg = np.diff(path[:reach_step + 1], axis=0)
    return float(np.linalg.norm(seg, axis=1).sum() / start_dist_m)


def progress_per_metre(geodesic_m, path, t1):
    """Geodesic progress towards a goal per metre driven, before decision ``t1`` and from it on:
    ``geodesic_m (T + 1,)`` m, the distance left along ``path (T + 1, 2)`` m. 1 while driving straight
    down the shortest way, 0 while driving across it, negative while driving away."""
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)

    def rate(a, b):
        driven = step[a:b].sum()
        return float((geodesic_m[a] - geodesic_m[b]) / driven) if driven > 0 else float("nan")
    return rate(0, t1), rate(t1, len(path) - 1)


def visits_other_goal(path, goals, goal, radius_m=2.0):
    """Whether the path ``(T, 2)`` m comes within ``radius_m`` of a goal other than index ``goal`` of
    ``goals (G, 2)`` m (world frame)."""
    others = np.delete(np.asarray(goals), goal, axis=0)
    return bool((np.linalg.norm(path[:, None] - others[None], axis=2) < radius_m).any())


def play(env, agent, seed):
    """One episode of ``agent`` from ``env.reset(seed=seed)``, Beta-mean actions: ``(info, positions (T + 1, R, 2)
    m (world frame, before the first decision and after each), speeds (T, R) m/s, reach_t (G,) s (when each goal
    was reached, nan if never), reached_by (G,) int (the robot nearest the goal then, -1 if never))``."""
    obs = env.reset(seed=seed)
    G = env.n_goals
    pos, speeds = [env.world.robot_pos.copy()], []
    reach_t, by = np.full(G, np.nan), np.full(G, -1)
    while True:
        obs, r, term, trunc, info = env.step(agent.act(obs, deterministic=True))
        p = env.world.robot_pos.copy()
        pos.append(p)
        speeds.append(np.linalg.norm(env.world.robot_vel, axis=1))
        for g in np.flatnonzero(env.reached & np.isnan(reach_t)):
            reach_t[g] = env.steps * env.dt
            by[g] = int(np.argmin(np.linalg.norm(p - env.goals[g], axis=1)))
        if term[0] or trunc[0]:
            return info, np.array(pos), np.array(speeds), reach_t, by


def mean(xs):
    """The mean of ``xs``, nan for none (an agent with no successful episode)."""
    return float(np.mean(xs)) if len(xs) else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="training folders (their policy.npz) or .npz files")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--figure", default=None, help="write the robots' paths in --figure-episodes here (PNG)")
    ap.add_argument("--figure-episodes", default="0,5")
    args = ap.parse_args()
    if args.episodes < 1 or args.robots < 1:
        raise SystemExit("--episodes and --robots must be >= 1")
    paths = [pathlib.Path(p) / "policy.npz" if pathlib.Path(p).is_dir() else pathlib.Path(p) for p in args.policies]
    agents = []
    for path in paths:
        policy = load_policy(path)
        opts = {k: v for k, v in policy.spec["extra"]["env_options"].items()
                if k not in ("n_robots", "n_goals", "terrain")}
        agents.append((f"`{path}`", policy, dict(opts, shaping=False)))
    agents.append(("privileged grid planner", "grid", agents[0][2]))
    fig_eps = [int(x) for x in args.figure_episodes.split(",")] if args.figure else []
    if any(not 0 <= k < args.episodes for k in fig_eps):
        raise SystemExit(f"--figure-episodes must lie in 0..{args.episodes - 1} (--episodes {args.episodes})")
    drawn = {}

    print(f"Cross-corridor test, {args.robots} robots, 3 goals, episodes {args.seed} + k for k < {args.episodes}, "
          "Beta-mean actions. Reach times are of the successful episodes; the diagonal goal is the one in the "
          "top-left room, its robot the nearest robot when it is reached.\n")
    print("| agent | success | completion (s) | robot speed, mean (m/s) | goals reached at, 1st / 2nd / 3rd (s) "
          "| diagonal goal reached at (s) | its robot's route: centre / via a neighbour room / other "
          "| its robot's path / shortest (mean) | shortest from its start: any way / not through the centre (m, mean) "
          "| its robot's progress to it per metre driven, before / after the first goal is reached "
          "| its robot within 2 m of another goal first |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for label, agent, kw in agents:
        env = sim.make("navigation", **dict(kw, n_robots=args.robots, n_goals=3, terrain="cross_corridor",
                                            record=False))
        ok, times, speeds, sorted_reach, diag_t, routes, ratios, escorts = 0, [], [], [], [], {}, [], 0
        short, short_closed, rates = [], [], []
        for k in range(args.episodes):
            actor = GreedyBaseline(env, planner="grid") if agent == "grid" else agent
            info, pos, spd, reach_t, by = play(env, actor, args.seed + k)
            speeds.append(spd.mean())
            if k in fig_eps:
                drawn[(label, k)] = (env.world, env.goals.copy(), env.reached.copy(), pos, info)
            if not info["success"]:
                continue
            ok += 1
            times.append(info["completion_time_s"])
            sorted_reach.append(np.sort(reach_t))
            diag_t.append(reach_t[DIAGONAL_GOAL])
            robot = by[DIAGONAL_GOAL]
            step = int(round(reach_t[DIAGONAL_GOAL] / env.dt))
            field = GeodesicField(env.world, env.goals[DIAGONAL_GOAL:DIAGONAL_GOAL + 1])
            shortest = field.distance(pos[0, robot])
            first = int(round(np.min(reach_t) / env.dt))
            rates.append(progress_per_metre(field.distance(pos[:step + 1, robot])[:, 0], pos[:step + 1, robot], first))
            ratios.append(detour(pos[:, robot], step, float(shortest[0, 0])))
            short.append(float(shortest[0, 0]))
            short_closed.append(shortest_without_centre(env.world, pos[0, robot], env.goals[DIAGONAL_GOAL]))
            escorts += visits_other_goal(pos[:step + 1, robot], env.goals, DIAGONAL_GOAL)
            how = route(pos[:, robot])
            how = "via a neighbour room" if how.startswith("via") else how
            routes[how] = routes.get(how, 0) + 1
        reach = np.mean(sorted_reach, 0) if sorted_reach else [np.nan] * 3
        print(f"| {label} | {ok}/{args.episodes} | {mean(times):.1f} | "
              f"{np.mean(speeds):.2f} | {' / '.join(f'{x:.1f}' for x in reach)} | "
              f"{mean(diag_t):.1f} | "
              f"{routes.get('centre', 0)} / {routes.get('via a neighbour room', 0)} / "
              f"{sum(v for r, v in routes.items() if r not in ('centre', 'via a neighbour room'))} | "
              f"{mean(ratios):.2f} | "
              f"{mean(short):.1f} / {mean(short_closed):.1f} | "
              f"{' / '.join(f'{x:.2f}' for x in np.nanmean(rates, 0)) if rates else 'nan'} | "
              f"{escorts}/{ok} |", flush=True)
    if args.figure:
        draw_paths(drawn, [a[0] for a in agents], fig_eps, args.seed, args.figure)


def short_name(label):
    """A figure title's name for an agent: a policy file's folder (or its name), else the label."""
    path = pathlib.Path(label.strip("`"))
    if path.suffix != ".npz":
        return label
    return f"{path.parent.parent.name}/{path.parent.name}" if path.name == "policy.npz" else path.name


def draw_paths(drawn, labels, episodes, seed, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.render import draw, robot_colour
    fig, axes = plt.subplots(len(labels), len(episodes), figsize=(4.6 * len(episodes), 4.6 * len(labels)),
                             squeeze=False)
    for i, label in enumerate(labels):
        for j, k in enumerate(episodes):
            world, goals, reached, pos, info = drawn[(label, k)]
            ax = axes[i, j]
            draw(world, ax, goals=goals, reached=reached)
            for r in range(pos.shape[1]):
                ax.plot(pos[:, r, 0], pos[:, r, 1], lw=1.2, color=robot_colour(r))
                ax.plot(pos[::20, r, 0], pos[::20, r, 1], ".", ms=3, color="k")
            t = f"{info['completion_time_s']:.1f} s" if info["success"] else "failed"
            ax.set_title(f"{short_name(label)}\nepisode {seed + k}: {t} (dots every 2 s)", fontsize=8)
            ax.set_xlabel("x (m, world)")
            ax.set_ylabel("y (m, world)")
            ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(out, dpi=80)


if __name__ == "__main__":
    main()
