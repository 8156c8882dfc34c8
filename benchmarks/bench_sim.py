"""Benchmark: navigation decisions per second (physics + observations, no policy), with per-part costs.

    python benchmarks/bench_sim.py                  # 16 envs x 4 robots, 3 rounds x 200 batch steps per path
    python benchmarks/bench_sim.py --envs 16 --robots 4 --steps 200 --local-map coarse
    python benchmarks/bench_sim.py --task centroid          # centroid envs (body-velocity actions)
    python benchmarks/bench_sim.py --task packing --boxes 4 # packing beside navigation, alternating rounds
    python benchmarks/bench_sim.py --mpc --robots 2 4 --seeds 5 --rho-margin 0 0.1
                                    # MPC (and the P-controller) through pymunk on the centroid task

Goal (docs/measured.md, "Performance goals"): >= 10,000 agent-decisions/s for 16 navigation envs x 4 robots
on the 2-core machine. Timings on a shared machine are noisy: quote them as such.
Goals of the batched world stepping (set on a quiet machine): >= 20,000
agent-decisions/s, and a world's ``step(5)`` within 3x of pymunk's own
``space.step`` x5 -- a ratio, measured side by side with the per-world loop it
replaced (``tests/sim_reference.py``) in interleaved rounds, so it holds under load.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import numpy as np


def timed(fn, n):
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def _stats(xs):
    xs = np.asarray(xs, dtype=float)
    return f"{np.nanmean(xs):.4f} +- {np.nanstd(xs):.4f}" if np.isfinite(xs).any() else "nan"


def mpc_report(robots, seeds, margins, command, hold_s, time_limit_s):
    """MPC and P-controller episodes on the pymunk centroid task: metrics mean +- std over seeds."""
    import sim
    from multientity.mpc_driver import CentroidPController, run_episode, run_mpc_episode
    keys = ("success", "tracking_error_m", "settling_time_s", "centroid_travel_m", "min_distance_m",
            "collisions")
    print(f"centroid task, seeds 0..{seeds - 1}, episode ends {hold_s} s after settling "
          f"(limit {time_limit_s} s); MPC command '{command}' (solve times: noisy shared machine)")
    for R in robots:
        rows = [("P-controller", None)] + [(f"MPC rho_margin={m}", m) for m in margins]
        for name, m in rows:
            env = sim.make("centroid", n_robots=R, seed=0, record=False, settle_hold_s=hold_s,
                           time_limit_s=time_limit_s)
            logs, t0 = [], time.perf_counter()
            for s in range(seeds):
                if m is None:
                    logs.append(run_episode(CentroidPController(), env, seed=s))
                else:
                    logs.append(run_mpc_episode(env, seed=s, command=command, rho_margin=m))
            wall = time.perf_counter() - t0
            solve = [np.mean(lg["solve_ms"]) for lg in logs]
            fb = sum(sum("fallback" in st for st in lg["status"]) for lg in logs)
            worst = min(lg["min_distance_m"] for lg in logs)
            print(f"R={R} {name:22s} " + "  ".join(f"{k}={_stats([lg[k] for lg in logs])}" for k in keys)
                  + f"  worst_min_distance_m={worst:.4f}  solve_ms={_stats(solve)}  fallbacks={fb}"
                  f"  ({wall:.0f} s)", flush=True)
    return 0


def main(argv=None):
    import sim
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="navigation", choices=("navigation", "centroid", "packing"))
    p.add_argument("--boxes", type=int, default=4, help="--task packing: boxes per env")
    p.add_argument("--mpc", action="store_true", help="MPC closed-loop report on the centroid task")
    p.add_argument("--seeds", type=int, default=5, help="--mpc: episodes per row")
    p.add_argument("--rho-margin", type=float, nargs="+", default=[0.0, 0.1], help="--mpc: margins (m)")
    p.add_argument("--command", default="mean", choices=("mean", "next", "end"), help="--mpc: plan -> command")
    p.add_argument("--hold", type=float, default=1.0, help="--mpc: settle_hold_s")
    p.add_argument("--time-limit", type=float, default=20.0, help="--mpc: time_limit_s")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--robots", type=int, nargs="+", default=None)
    p.add_argument("--goals", type=int, default=4)
    p.add_argument("--steps", type=int, default=200, help="batch steps per round")
    p.add_argument("--rounds", type=int, default=3, help="rounds per path (median reported)")
    p.add_argument("--terrain", default="open")
    p.add_argument("--local-map", default="coarse", choices=("coarse", "full", "none"))
    args = p.parse_args(argv)
    if args.mpc:
        return mpc_report(args.robots or [2, 4], args.seeds, args.rho_margin, args.command, args.hold,
                          args.time_limit)
    args.robots = (args.robots or [4])[0]
    if args.task == "centroid":
        return centroid_speed(args)
    if args.task == "packing":
        return packing_speed(args)

    def make_batch(batched):
        v = sim.make_vec("navigation", args.envs, seed=0, n_robots=args.robots, n_goals=args.goals,
                         terrain=args.terrain, local_map=args.local_map, record=False)
        if not batched:
            v._observe_batch = None           # the per-env path: env.step + _obs, then batching
        v.reset()
        return v

    rng = np.random.default_rng(0)
    actions = [rng.uniform(-2, 2, size=(args.envs * args.robots, 2)) for _ in range(args.steps)]
    rates = {"batched": [], "per-env": []}
    for _ in range(args.rounds):                 # alternate the two paths so both see the same load
        for mode in rates:
            venv = make_batch(mode == "batched")
            t0, n_dec = time.perf_counter(), 0
            for a in actions:
                obs, r, te, tr, info = venv.step(a)
                n_dec += int(obs["agent_mask"].sum())
            rates[mode].append((n_dec / (time.perf_counter() - t0), (time.perf_counter() - t0) / args.steps))
    for mode, xs in rates.items():
        med = sorted(xs)[len(xs) // 2]
        print(f"{args.envs} envs x {args.robots} robots, terrain {args.terrain}, local map {args.local_map}, "
              f"{mode:8s} VecEnv path: {med[0]:,.0f} agent-decisions/s median of {len(xs)} rounds "
              f"({med[1] * 1e3:.2f} ms per batch step incl. auto-resets; rounds: "
              + ", ".join(f"{x[0]:,.0f}" for x in xs) + ")")
    rate = sorted(x[0] for x in rates["batched"])[len(rates["batched"]) // 2]
    ratio = rate / sorted(x[0] for x in rates["per-env"])[len(rates["per-env"]) // 2]
    print(f"batched / per-env speed: {ratio:.2f}x (same run, same actions; the outputs are bit-identical, "
          f"tests/test_sim_navigation.py::test_vec_batched_step_equals_per_env_step)")
    total = sorted(x[1] for x in rates["batched"])[len(rates["batched"]) // 2] * args.steps

    # per-part costs on one env of the batch (mid-episode state)
    env = venv.envs[0]
    env.reset(seed=1)
    w = env.world
    A = env.n_agents
    a = rng.uniform(-2, 2, size=(A, 2))
    parts = {}
    n = 300
    parts["world.step(5) physics+control+contacts"] = timed(lambda: w.step(5), n)
    parts["  of which space.step x5 (pymunk alone)"] = timed(lambda: [w.space.step(w.dt) for _ in range(5)], n)
    parts["observation (_obs)"] = timed(env._obs, n)
    parts["  of which local map"] = timed(lambda: w.local_map(max(env.map_stride, 1)), n)
    parts["goal-reached check"] = timed(env._update_reached, n)

    def one_step():
        if env.done:
            env.reset()
        env.step(a)
    parts["env.step total (single env)"] = timed(one_step, n)
    parts["env.reset (rebuild world + terrain)"] = timed(env.reset, 30)
    from sim.navigation import observe_batch, step_batch
    envs = venv.envs

    def batch_physics():
        for e in envs:
            if e.done:
                e.reset()
        step_batch(envs, [a_[:e.n_agents] for a_, e in zip([actions[0][k * args.robots:(k + 1) * args.robots]
                                                             for k in range(len(envs))], envs)])
    parts["step_batch per env (physics + rewards)"] = timed(batch_physics, 50) / len(envs)
    parts["observe_batch per env"] = timed(lambda: observe_batch(envs, venv.max_agents, venv.max_agents - 1,
                                                                 args.goals), 50) / len(envs)
    parts["VecEnv.step per env (batched path)"] = total / args.steps / args.envs
    for k, v in parts.items():
        print(f"  {k:45s} {v * 1e6:9.1f} us")
    ratio = world_step_report(lambda: make_batch(True), args.rounds * 8)
    for goal in (10_000, 20_000):
        print(f"goal >= {goal:,} agent-decisions/s: {'met' if rate >= goal else 'NOT met'} "
              f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores: the rate moves with machine load)")
    print(f"goal world.step(5) <= 3x pymunk's space.step x5 (step_worlds of the batch): "
          f"{'met' if ratio <= 3.0 else 'NOT met'} ({ratio:.2f}x)")
    return 0


def world_step_report(make_batch, rounds, reps=4):
    """One world's step(5) -- old per-world loop, World.step, step_worlds of the batch, pymunk alone.

    Four copies of the batch's worlds (the same seed, so bit-identical physics) are
    each stepped by one path, all paths in turn within a round; every round gives
    new position targets. pymunk alone (``space.step`` x5, the control bodies
    keeping their last velocities) steps the step_worlds copy, so it times the
    same moving scene. Times are this thread's CPU time (``time.thread_time``):
    other jobs preempting it do not count. Prints us per world and the ratio to
    ``space.step`` x5 (medians over rounds of per-round ratios); returns step_worlds' ratio.
    """
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    import sim.pymunk_calls
    from sim.world import step_worlds
    from sim_reference import reference_step
    fast = sim.pymunk_calls.FAST
    copies = {}
    for name in ("old", "alone", "batch", "public"):
        sim.pymunk_calls.FAST = fast and name != "public"
        copies[name] = [e.world for e in make_batch().envs]
    sim.pymunk_calls.FAST = fast
    paths = {"space.step x5 (pymunk alone)": ("batch", lambda ws: [w.space.step(w.dt) for w in ws for _ in range(5)]),
             "old World.step(5), world by world": ("old", lambda ws: [reference_step(w, 5) for w in ws]),
             "World.step(5), world by world": ("alone", lambda ws: [w.step(5) for w in ws]),
             "step_worlds(batch, 5)": ("batch", lambda ws: step_worlds(ws, 5)),
             "step_worlds(batch, 5), public pymunk API": ("public", lambda ws: step_worlds(ws, 5))}
    rng = np.random.default_rng(1)
    times = {k: [] for k in paths}
    for _ in range(rounds):
        offsets = [rng.uniform(-2, 2, size=(len(w.robots), 2)) for w in copies["batch"]]
        for name, (copy, step) in paths.items():
            ws = copies[copy]
            for w, o in zip(ws, offsets):
                w.set_position_targets(w.robot_pos + o)
            t0 = time.thread_time()
            for _ in range(reps):
                step(ws)
            times[name].append((time.thread_time() - t0) / reps / len(ws))
    ref, ws = np.array(times["space.step x5 (pymunk alone)"]), copies["batch"]
    print(f"one world's step(5) ({len(ws)} worlds of {max(len(w.robots) for w in ws)} robots, {rounds} interleaved "
          f"rounds; CPU us per world, median; x = per-round ratio to space.step x5, median):")
    for name, t in times.items():
        print(f"  {name:45s} {np.median(t) * 1e6:9.1f} us  {np.median(np.array(t) / ref):6.2f}x")
    old, new = np.array(times["old World.step(5), world by world"]), np.array(times["step_worlds(batch, 5)"])
    print(f"  step_worlds vs the old per-world loop: {np.median(old / new):.2f}x faster (same run, same worlds)")
    return float(np.median(new / ref))


def _rate(venv, actions):
    """Agent-decisions/s of stepping ``venv`` through ``actions`` (auto-resets included)."""
    venv.reset()
    t0, n_dec = time.perf_counter(), 0
    for a in actions:
        obs, r, te, tr, info = venv.step(a)
        n_dec += int(obs["agent_mask"].sum())
    return n_dec / (time.perf_counter() - t0)


def packing_speed(args):
    """Batched packing (full spawn range, body-velocity actions) beside batched navigation (same
    envs x robots, --goals goals), in alternating rounds of the same number of batch steps.
    Goal (issue "Box packing"): >= 8,000 agent-decisions/s for 16 envs x 4 robots x 4 boxes."""
    import sim
    rng = np.random.default_rng(0)
    pack = sim.make_vec("packing", args.envs, seed=0, n_robots=args.robots, n_boxes=args.boxes, record=False)
    nav = sim.make_vec("navigation", args.envs, seed=0, n_robots=args.robots, n_goals=args.goals,
                       terrain=args.terrain, local_map=args.local_map, record=False)
    acts = {"packing": [rng.uniform(pack.action_low, pack.action_high, size=(pack.n_slots, 3)) for _ in range(args.steps)],
            "navigation": [rng.uniform(-2, 2, size=(nav.n_slots, 2)) for _ in range(args.steps)]}
    rates = {"packing": [], "navigation": []}
    for _ in range(args.rounds):
        for name, venv in (("packing", pack), ("navigation", nav)):
            rates[name].append(_rate(venv, acts[name]))
    med = {k: sorted(v)[len(v) // 2] for k, v in rates.items()}
    for name in rates:
        extra = f"{args.boxes} boxes" if name == "packing" else f"{args.goals} goals, terrain {args.terrain}"
        print(f"{name}: {args.envs} envs x {args.robots} robots x {extra}: {med[name]:,.0f} agent-decisions/s "
              f"(median of {args.rounds} rounds: " + ", ".join(f"{x:,.0f}" for x in rates[name]) + ")")
    print(f"packing / navigation: {med['packing'] / med['navigation']:.2f} (same run, alternating rounds); "
          f"packing goal >= 8,000: {'met' if med['packing'] >= 8000 else 'NOT met'} (noisy shared machine)")
    return 0


def centroid_speed(args):
    """Agent-decisions/s of a centroid batch (random body-velocity actions, auto-resets)."""
    import sim
    venv = sim.make_vec("centroid", args.envs, seed=0, n_robots=args.robots)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = [rng.uniform(venv.action_low, venv.action_high, size=(venv.n_slots, 3)) for _ in range(args.steps)]
    t0, n_dec = time.perf_counter(), 0
    for a in actions:
        obs, r, te, tr, info = venv.step(a)
        n_dec += int(obs["agent_mask"].sum())
    total = time.perf_counter() - t0
    print(f"centroid: {args.envs} envs x {args.robots} robots: {n_dec / total:,.0f} agent-decisions/s "
          f"({total / args.steps * 1e3:.2f} ms per batch step; noisy shared machine)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
