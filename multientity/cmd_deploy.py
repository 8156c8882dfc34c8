"""``multientity deploy``: one navigation episode run decentralized over the gRPC hub.

    multientity deploy --robots 3                          # sync mode, shipped policy, open terrain
    multientity deploy --robots 3 --mode free --kill 1@5   # free-running; robot 1 dies at t = 5 s
    multientity deploy --robots 4 --goals 3 --terrain cross_corridor --checkpoint runs/x/policy.npz

Processes (multientity/deploy.py): the hub; the world (this process: physics, each
robot's sensors and state estimate); one process per robot running the
policy on its own observation plus the neighbour states it fetches from the
hub. ``--mode sync``: the world steps when every live robot's action for the
tick is in, and (unless ``--no-compare``) the same seeded episode is also run
in one process and compared bit for bit. ``--mode free``: the world steps at
10 Hz wall clock with the latest action of each robot; the observed latencies
are reported. A killed robot's body is held where it stops; it drops out of
the others' neighbour sets after the hub time-out (``--timeout``).

Writes ``trajectory.npz``, ``trajectory.json``, ``summary.json`` and ``episode.gif`` into the
folder it names at the end (default ``runs/deploy_<mode>``).
"""

from __future__ import annotations

import os
import sys

import numpy as np


HELP = "run a navigation episode decentralized: hub + world + one process per robot (sync or free)"
DEFAULT_CHECKPOINT = "checkpoints/navigation_gee.npz"


def add_arguments(parser) -> None:
    parser.add_argument("--robots", type=int, default=3, help="number of robot processes (1-10)")
    parser.add_argument("--goals", type=int, default=None, help="number of goals (1-10, default = robots)")
    parser.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT,
                        help=f"navigation policy (default {DEFAULT_CHECKPOINT})")
    parser.add_argument("--terrain", default="open", help="navigation terrain (default open)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (env.reset(seed=...))")
    parser.add_argument("--mode", default="sync", choices=("sync", "free"),
                        help="sync: all robots act on the same tick; free: each robot at its own rate")
    parser.add_argument("--time-limit", type=float, default=None,
                        help="episode length in s (default: the policy's, 45 s)")
    parser.add_argument("--timeout", type=float, default=1.0,
                        help="hub time-out (s): a silent robot leaves the others' neighbour sets")
    parser.add_argument("--rates", default="10",
                        help="free mode: robot loop rate in Hz, one value or one per robot (comma-separated)")
    parser.add_argument("--kill", action="append", default=[], metavar="ID@SECONDS",
                        help="SIGKILL robot ID's process at that episode time (repeatable)")
    parser.add_argument("--out", default=None, help="output folder (default runs/deploy_<mode>)")
    parser.add_argument("--no-gif", action="store_true", help="do not render episode.gif")
    parser.add_argument("--no-compare", action="store_true",
                        help="sync mode: skip the in-process reference run and the bit-for-bit check")


def _parse(args):
    """Validated keyword arguments of multientity.deploy.deploy; ValueError naming the option."""
    if args.robots < 1 or args.robots > 10:
        raise ValueError(f"--robots: expected an int in [1, 10], got {args.robots}")
    goals = args.robots if args.goals is None else args.goals
    if goals < 1 or goals > 10:
        raise ValueError(f"--goals: expected an int in [1, 10], got {goals}")
    if not os.path.isfile(args.checkpoint):
        hint = (" (the shipped policy is not there yet: train one with `multientity train navigation` "
                "and pass --checkpoint PATH/policy.npz)" if args.checkpoint == DEFAULT_CHECKPOINT else "")
        raise ValueError(f"--checkpoint: no such file {args.checkpoint!r}{hint}")
    try:
        rates = [float(r) for r in str(args.rates).split(",")]
    except ValueError:
        raise ValueError(f"--rates: expected Hz values separated by commas, got {args.rates!r}") from None
    if len(rates) not in (1, args.robots) or not all(0 < r <= 1000 for r in rates):
        raise ValueError(f"--rates: expected one rate in (0, 1000] Hz or {args.robots} of them, got {args.rates!r}")
    kill = {}
    for item in args.kill:
        try:
            rid, t = item.split("@")
            rid, t = int(rid), float(t)
        except ValueError:
            raise ValueError(f"--kill: expected ID@SECONDS (e.g. 1@5.0), got {item!r}") from None
        if not (0 <= rid < args.robots and t >= 0):
            raise ValueError(f"--kill: robot id must be in [0, {args.robots - 1}] and time >= 0, got {item!r}")
        kill[rid] = t
    if args.timeout <= 0:
        raise ValueError(f"--timeout: expected a positive number of seconds, got {args.timeout}")
    return dict(checkpoint=args.checkpoint, n_robots=args.robots, n_goals=goals, terrain=args.terrain,
                seed=args.seed, mode=args.mode, time_limit_s=args.time_limit, timeout_s=args.timeout,
                rates_hz=rates[0] if len(rates) == 1 else rates, kill=kill)


def _fmt(stat):
    if not stat:
        return "n/a"
    u = stat["unit"]
    return f"p50 {stat['p50']:.1f} {u}, p95 {stat['p95']:.1f} {u}, max {stat['max']:.1f} {u} (n {stat['n']})"


def run(args) -> int:
    # gRPC is imported only by the commands that talk to the hub (the console imports every subcommand).
    from multientity.deploy import DeployError, deploy, load_navigation_policy, run_in_process, save_outputs

    try:
        kw = _parse(args)
        # Fail on a wrong-task or mismatched checkpoint before starting any process.
        load_navigation_policy(kw["checkpoint"], kw["n_robots"], kw["n_goals"], kw["terrain"],
                               kw["time_limit_s"], record=False)
        result = deploy(**kw)
    except (ValueError, DeployError) as err:
        print(f"multientity deploy: error: {err}", file=sys.stderr)
        return 2
    s = result["summary"]
    print(f"episode: {s['ticks']} decisions in {s['wall_s']:.1f} s wall; goals {s['goals_reached']}/"
          f"{s['n_goals_total']}; success {s['success']}"
          + (f" in {s['completion_time_s']:.1f} s" if s["success"] else ""))
    for rid, d in s["dropped"].items():
        print(f"robot {rid} dropped at t = {d['time_s']:.1f} s ({d['reason']}); its body is held where it stops")
    for rid, per in s["vanished_from_neighbour_sets"].items():
        shown = ", ".join(f"robot {j}: {'never' if v is None else f'{v:.2f} s'}" for j, v in per.items())
        print(f"robot {rid} left the others' neighbour sets after ({shown}); hub time-out {s['timeout_s']:g} s")
    lat = s["latency"]
    print(f"observation -> action round trip: {_fmt(lat['obs_to_action_round_trip'])}")
    print(f"robot hub calls (publish + fetch{' + wait for the tick' if s['mode'] == 'sync' else ''}): "
          f"{_fmt(lat['robot_hub_calls'])}; policy: {_fmt(lat['robot_policy'])}")
    if s["mode"] == "free":
        print(f"neighbour state age (newest own vs oldest neighbour): {_fmt(lat['neighbour_state_age_max'])}")
        print(f"applied action age: {_fmt(lat['applied_action_age_ticks'])}; world ticks late: "
              f"{s['world_overruns']}")
    if s["mode"] == "sync" and s["sync_states_left_out"]:
        print(f"warning: {s['sync_states_left_out']} neighbour states were still stale at a robot's wait "
              "deadline and left out (a robot slower than the hub time-out)")
    if s["mode"] == "sync" and not args.no_compare:
        ref = run_in_process(kw["checkpoint"], kw["n_robots"], kw["n_goals"], kw["terrain"], kw["seed"],
                             kw["time_limit_s"])
        pos = result["arrays"]["pos"]
        same = ref["pos"].shape == pos.shape and bool(np.array_equal(ref["pos"], pos))
        diff = (float(np.max(np.abs(ref["pos"] - pos))) if ref["pos"].shape == pos.shape else None)
        s["in_process_reference"] = {"bit_identical_positions": same, "max_abs_position_diff_m": diff,
                                     "ticks": ref["ticks"], "success": ref["success"]}
        print(f"in-process reference ({ref['ticks']} decisions): robot positions at every decision "
              f"{'bit-identical' if same else 'DIFFER'}" + ("" if same or diff is None else f" (max {diff:g} m)")
              + ("" if not kw["kill"] else " (expected to differ: a robot was killed)"))
    out = args.out or f"runs/deploy_{s['mode']}"
    paths = save_outputs(result, out, gif=not args.no_gif)
    print(f"wrote {', '.join(os.path.basename(p) for p in paths)}; outputs in {out}/")
    return 0
