"""Benchmark: the hub's publish + fetch latency on loopback, 1 and 20 robots.

    python benchmarks/bench_comms.py                   # both scenarios: hub in its own process,
                                                       # 20 robots spread over 4 processes
    python benchmarks/bench_comms.py --procs 20        # every robot its own process
    python benchmarks/bench_comms.py --procs 1         # 20 robots as threads of one process (one GIL)

Scenario "1 robot": one client calls publish() then fetch() back to back
(`--n1` pairs; one other robot's entry on the hub, so fetch returns one state).
Scenario "N robots @ R Hz": N clients, each publishing then fetching every
1/R s for `--duration` s (state_dim 7, so each fetch returns N-1 states).
The hub runs in its own process (`multientity hub`); the robots are spread
over `--procs` processes (default 4, i.e. 5 robot threads per process).
`--procs 20` gives every robot its own process as on real robots, but on a
2-core machine 21 Python processes mostly measure the OS scheduler;
`--procs 1` puts all robots in one process (one GIL for all clients).
Latency = wall time of one publish() + fetch() pair in the robot's process
(perf_counter), also split into publish and fetch. Prints p50 / p99 / max in ms.

Goals (docs/measured.md, "Performance goals"): p50 <= 1 ms for one robot; p99 <= 10 ms at 20 robots x 20 Hz.
The machine has 2 cores shared with other work: the figures are noisy.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pathlib
import re
import subprocess
import sys
import threading
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
STATE_DIM = 7


def robot_loop(address, robot_id, rate_hz, t_start, duration_s, n_pairs, phase):
    """One robot: returns (pair_ms, publish_ms, fetch_ms, n_neighbours_last, errors).

    With a rate, cycle k starts at t_start + (k + phase) / rate_hz (phase in [0, 1))."""
    from comms import HubClient, HubError
    client = HubClient(address, robot_id, deadline_s=2.0)
    state = np.zeros(STATE_DIM)
    state[0] = robot_id
    pair, pub, fet, n_seen, errors = [], [], [], 0, 0
    period, k = (1.0 / rate_hz if rate_hz else 0.0), 0
    t_start += phase * period
    while time.monotonic() < t_start:                 # every robot starts at its phase
        time.sleep(0.001)
    t_end = t_start + duration_s if duration_s else float("inf")
    while (k < n_pairs if n_pairs else time.monotonic() < t_end):
        state[1] = k
        try:
            t0 = time.perf_counter()
            client.publish(state)
            t1 = time.perf_counter()
            n_seen = len(client.fetch())
            t2 = time.perf_counter()
        except HubError:
            errors += 1
            continue
        finally:
            k += 1
        pub.append(t1 - t0), fet.append(t2 - t1), pair.append(t2 - t0)
        if period:
            time.sleep(max(0.0, t_start + k * period - time.monotonic()))
    client.close()
    ms = lambda a: (np.asarray(a) * 1e3).tolist()  # noqa: E731
    return ms(pair), ms(pub), ms(fet), n_seen, errors


def process_worker(address, robot_ids, phases, rate_hz, t_start, duration_s, n_pairs, queue):
    """Run robot_loop for each id (threads if more than one) and send the results."""
    results = {}
    threads = [threading.Thread(target=lambda rid=rid, ph=ph: results.__setitem__(
        rid, robot_loop(address, rid, rate_hz, t_start, duration_s, n_pairs, ph)))
        for rid, ph in zip(robot_ids, phases)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    queue.put(results)


def start_hub():
    """The hub in its own process (the console command); returns (proc, address)."""
    proc = subprocess.Popen([sys.executable, "-m", "multientity.cli", "hub", "--port", "0",
                             "--state-dim", str(STATE_DIM), "--timeout", "60", "--status-every", "0"],
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.match(r"hub listening on (\S+)", line)
    if not m:
        proc.kill()
        raise RuntimeError(f"hub did not start: {line!r}")
    return proc, m.group(1)


def run_scenario(address, n_robots, n_procs, rate_hz, duration_s, n_pairs, aligned=False):
    ctx = mp.get_context("spawn")                    # gRPC does not survive fork()
    queue = ctx.Queue()
    groups = [list(range(1 + p, n_robots + 1, n_procs)) for p in range(n_procs)]
    t_start = time.monotonic() + 3.0 + 0.1 * n_procs  # time for every process to import and connect
    # Robots' clocks are independent: by default their cycles are spread evenly
    # over one period (robot i starts i/N of a period late); --aligned makes them
    # all fire at the same instant (the worst case for the hub's queue).
    phase = lambda rid: 0.0 if aligned else (rid - 1) / n_robots  # noqa: E731
    procs = [ctx.Process(target=process_worker, args=(address, ids, [phase(i) for i in ids], rate_hz,
                                                      t_start, duration_s, n_pairs, queue))
             for ids in groups]
    for p in procs:
        p.start()
    results = {}
    for _ in procs:
        results.update(queue.get(timeout=120 + (duration_s or 0)))
    for p in procs:
        p.join(30)
    return results


def report(name, results, goal):
    pair = np.concatenate([r[0] for r in results.values()])
    pub = np.concatenate([r[1] for r in results.values()])
    fet = np.concatenate([r[2] for r in results.values()])
    errors = sum(r[4] for r in results.values())
    seen = sorted({r[3] for r in results.values()})
    print(f"\n{name}: {pair.size} publish+fetch pairs, {errors} errors, neighbours seen at the end {seen}")
    for label, a in (("publish+fetch", pair), ("  publish", pub), ("  fetch", fet)):
        p50, p99 = np.percentile(a, [50, 99])
        print(f"  {label:14s} p50 {p50:6.3f} ms   p99 {p99:6.3f} ms   max {a.max():7.3f} ms")
    print(f"  goal: {goal}")
    return pair


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n1", type=int, default=2000, help="pairs in the 1-robot scenario")
    parser.add_argument("--robots", type=int, default=20)
    parser.add_argument("--rate", type=float, default=20.0, help="Hz per robot")
    parser.add_argument("--duration", type=float, default=5.0, help="s of the N-robot scenario")
    parser.add_argument("--procs", type=int, default=4,
                        help="processes the N robots are spread over (default 4)")
    parser.add_argument("--aligned", action="store_true",
                        help="all robots fire at the same instant (default: phases spread over a period)")
    args = parser.parse_args(argv)
    n_procs = min(args.procs, args.robots)
    print(f"bench_comms: loopback, hub in its own process; cpu count {os.cpu_count()} "
          "(shared machine: timings are noisy)")
    hub, address = start_hub()
    try:
        from comms import HubClient
        with HubClient(address, 10_000) as other:    # one neighbour for the 1-robot fetch
            other.publish(np.ones(STATE_DIM))
            res = run_scenario(address, 1, 1, 0.0, None, args.n1)
        p1 = report("1 robot, back to back", res, "p50 <= 1 ms")
        res = run_scenario(address, args.robots, n_procs, args.rate, args.duration, None, args.aligned)
        pn = report(f"{args.robots} robots @ {args.rate:g} Hz for {args.duration:g} s in {n_procs} "
                    f"process(es), {'aligned' if args.aligned else 'spread'} phases", res, "p99 <= 10 ms")
    finally:
        hub.terminate()
        hub.wait(10)
    ok1, okn = np.percentile(p1, 50) <= 1.0, np.percentile(pn, 99) <= 10.0
    print(f"\n1 robot p50 goal {'met' if ok1 else 'NOT met'}; "
          f"{args.robots} robots p99 goal {'met' if okn else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
