"""Benchmark: the hub's latency on loopback, unary calls beside the stream, 1 and 20 robots.

    python benchmarks/bench_comms.py                   # hub in its own process,
                                                       # 20 robots spread over 4 processes
    python benchmarks/bench_comms.py --procs 20        # every robot its own process
    python benchmarks/bench_comms.py --procs 1         # 20 robots as threads of one process (one GIL)

Two paths, measured side by side in one run against the same hub:
  unary   publish() then fetch(): two gRPC calls per robot update (as before
          the stream existed; still the API's single calls);
  stream  exchange(): one message on the robot's long-lived Exchange stream,
          answered with the others' latest states.

Scenario "1 robot": one client updates back to back, `--n1` updates per path,
in blocks that alternate between the paths (one other robot's entry on the
hub, so each update returns one state).
Scenario "N robots @ R Hz": N clients, each updating every 1/R s for
`--duration` s (state_dim 7, so each reply holds N-1 states), spread over
`--procs` processes (default 4, i.e. 5 robot threads per process); the paths
take turns for `--rounds` rounds each (unary, stream, unary, ...), so that a
burst of load on the shared machine does not hit one path only.
`--procs 20` gives every robot its own process as on real robots, but on a
2-core machine 21 Python processes mostly measure the OS scheduler;
`--procs 1` puts all robots in one process (one GIL for all clients).
The hub always runs in its own process (`multientity hub`).

Latency = wall time of one robot update in the robot's process (perf_counter):
publish() + fetch() for unary (also split into the two), exchange() for the
stream. Prints p50 / p99 / max in ms.

CPU per update: CPU time (user + system) that the hub process (from
/proc/<pid>/stat) and the robot's process (time.process_time) spent per
update: in the 1-robot scenario block by block, in the N-robot scenario over
whole rounds (which include each robot's subscribe). Less noisy than latency
on a shared machine: it is what each path costs, where latency also holds
the waits for a core.

Lost updates: every robot logs when each of its updates was acknowledged
(CLOCK_MONOTONIC, shared by all processes on Linux) and which sequence of
every other robot each reply held. A reply read after robot j's update s was
acknowledged must hold j with a sequence >= s; one that holds an older one,
or lacks j, counts as a lost update, and so does every failed call.

Goals: p99(N robots) / p50(1 robot) <= 10 with zero lost updates, and p99 of
N robots <= 10 ms on a quiet machine. This machine has 2 cores shared with
other work: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import math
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

# Imported with the module: a spawned worker has gRPC loaded before its CPU clock starts.
from comms import HubClient, HubError  # noqa: E402

STATE_DIM = 7
PATHS = ("unary", "stream")


def update(client, path, state):
    """One robot update; returns (t_read, others {id: sequence}, publish_s, fetch_s).

    t_read (monotonic s) is when the hub's read of the others could start at
    the earliest: after the publish was acknowledged (unary) or when the
    message was sent (stream; the hub stores it, then reads)."""
    if path == "stream":
        t_read, t0 = time.monotonic(), time.perf_counter()
        others = client.exchange(state)
        return t_read, {i: s.sequence for i, s in others.items()}, time.perf_counter() - t0, 0.0
    t0 = time.perf_counter()
    client.publish(state)
    t1 = time.perf_counter()
    t_read = time.monotonic()
    others = client.fetch_states()
    return t_read, {i: s.sequence for i, s in others.items()}, t1 - t0, time.perf_counter() - t1


def robot_loop(address, robot_id, path, rate_hz, t_start, duration_s, phase):
    """One robot at rate_hz: cycle k starts at t_start + (k + phase) / rate_hz (phase in [0, 1)).

    Returns a dict: lists total/publish/fetch (ms), acks [(t_ack, sequence)],
    reads [(t_read, t_done, {id: sequence})]; errors (failed calls) and t_leave
    (monotonic s when it unsubscribed)."""
    client = HubClient(address, robot_id, deadline_s=2.0)
    state = np.zeros(STATE_DIM)
    state[0] = robot_id
    out = {"total": [], "publish": [], "fetch": [], "acks": [], "reads": [], "errors": 0,
           "t_leave": float("inf")}
    period = 1.0 / rate_hz
    t_start += phase * period
    time.sleep(max(0.0, t_start - time.monotonic()))  # every robot starts at its phase
    k = 0
    while time.monotonic() < t_start + duration_s:
        state[1] = k
        try:
            t_read, others, t_pub, t_fet = update(client, path, state)
            t_done = time.monotonic()
            out["acks"].append((t_done, client.sequence))
        except HubError:
            out["errors"] += 1
        else:
            out["reads"].append((t_read, t_done, others))
            out["total"].append(1e3 * (t_pub + t_fet))
            out["publish"].append(1e3 * t_pub)
            out["fetch"].append(1e3 * t_fet)
        k += 1
        time.sleep(max(0.0, t_start + k * period - time.monotonic()))
    out["t_leave"] = time.monotonic()
    client.close()
    return out


def one_robot_loop(address, n_per_path, block, hub_pid):
    """One robot, back to back, alternating blocks of `block` updates per path.

    Also sums, per path, the CPU seconds of the hub process and of this one."""
    client = HubClient(address, 1, deadline_s=2.0)
    state = np.zeros(STATE_DIM)
    out = {p: {"total": [], "publish": [], "fetch": [], "hub_cpu": 0.0, "cpu": 0.0} for p in PATHS}
    for _ in range(10):                               # warm up both (the stream opens here)
        for p in PATHS:
            update(client, p, state)
    done = 0
    while done < n_per_path:
        n = min(block, n_per_path - done)
        for p in PATHS:
            hub_cpu0, cpu0 = cpu_seconds(hub_pid), time.process_time()
            for _ in range(n):
                _, _, t_pub, t_fet = update(client, p, state)
                out[p]["total"].append(1e3 * (t_pub + t_fet))
                out[p]["publish"].append(1e3 * t_pub)
                out[p]["fetch"].append(1e3 * t_fet)
            out[p]["hub_cpu"] += cpu_seconds(hub_pid) - hub_cpu0
            out[p]["cpu"] += time.process_time() - cpu0
        done += n
    client.close()
    return out


def process_worker(task, args, queue):
    """Run one robot (one_robot_loop) or several robot threads (robot_loop), send the results
    (for robot threads: ({robot_id: robot_loop's dict}, CPU seconds of this process))."""
    if task == "one":
        queue.put(one_robot_loop(*args))
        return
    address, robot_ids, phases, path, rate_hz, t_start, duration_s = args
    cpu0 = time.process_time()
    results = {}
    threads = [threading.Thread(target=lambda rid=rid, ph=ph: results.__setitem__(
        rid, robot_loop(address, rid, path, rate_hz, t_start, duration_s, ph)))
        for rid, ph in zip(robot_ids, phases)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    queue.put((results, time.process_time() - cpu0))


def in_processes(jobs, timeout_s):
    """Run process_worker(task, args) for each (task, args) in its own spawned process; gather."""
    ctx = mp.get_context("spawn")                    # gRPC does not survive fork()
    queue = ctx.Queue()
    procs = [ctx.Process(target=process_worker, args=(task, args, queue)) for task, args in jobs]
    for p in procs:
        p.start()
    results = [queue.get(timeout=timeout_s) for _ in procs]
    for p in procs:
        p.join(30)
    return results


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


def cpu_seconds(pid):
    """User + system CPU time that process ``pid`` has used so far (s); nan without /proc."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()   # fields from the 3rd on (state, ...)
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime + stime
    except (OSError, ValueError, IndexError):
        return math.nan


def run_many(address, path, n_robots, n_procs, rate_hz, duration_s, aligned):
    """N robots at rate_hz for duration_s; returns ({robot_id: robot_loop's dict},
    CPU seconds of all robot processes)."""
    groups = [list(range(1 + p, n_robots + 1, n_procs)) for p in range(n_procs)]
    t_start = time.monotonic() + 3.0 + 0.1 * n_procs  # time for every process to import and connect
    # Robots' clocks are independent: by default their cycles are spread evenly
    # over one period (robot i starts i/N of a period late); --aligned makes them
    # all fire at the same instant (the worst case for the hub's queue).
    phase = lambda rid: 0.0 if aligned else (rid - 1) / n_robots  # noqa: E731
    jobs = [("many", (address, ids, [phase(i) for i in ids], path, rate_hz, t_start, duration_s))
            for ids in groups]
    results, cpu = {}, 0.0
    for part, part_cpu in in_processes(jobs, 120 + duration_s):
        results.update(part)
        cpu += part_cpu
    return results, cpu


def lost_updates(results):
    """(lost, checked): replies that missed an update acknowledged before they were read.

    A reply lacking robot j counts only if it came back before j left the hub
    (at the end of its run j unsubscribes, and then it is rightly gone)."""
    acks = {}
    for rid, r in results.items():
        if r["acks"]:
            t, seq = np.array(r["acks"]).T
            acks[rid] = (t, np.maximum.accumulate(seq), r["t_leave"])  # newest sequence acked by t
    lost = checked = 0
    for me, r in results.items():
        for t_read, t_done, seen in r["reads"]:
            for j, (t, best, t_leave) in acks.items():
                n = np.searchsorted(t, t_read)            # j's acks strictly before the read
                if j == me or not n or (j not in seen and t_done >= t_leave):
                    continue
                checked += 1
                lost += seen.get(j, 0) < best[n - 1]
    return lost, checked


def stats(a):
    a = np.asarray(a, dtype=float)
    return np.percentile(a, 50), np.percentile(a, 99), a.max()


def print_latency(label, a):
    p50, p99, mx = stats(a)
    print(f"  {label:16s} p50 {p50:6.3f} ms   p99 {p99:6.3f} ms   max {mx:7.3f} ms")


def load_average():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n1", type=int, default=2000, help="updates per path in the 1-robot scenario")
    parser.add_argument("--robots", type=int, default=20)
    parser.add_argument("--rate", type=float, default=20.0, help="Hz per robot")
    parser.add_argument("--duration", type=float, default=5.0, help="s of one N-robot round")
    parser.add_argument("--rounds", type=int, default=3, help="N-robot rounds per path (alternating)")
    parser.add_argument("--procs", type=int, default=4,
                        help="processes the N robots are spread over (default 4)")
    parser.add_argument("--aligned", action="store_true",
                        help="all robots fire at the same instant (default: phases spread over a period)")
    args = parser.parse_args(argv)
    for name in ("n1", "robots", "rounds", "procs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: expected a positive int, got {getattr(args, name)}")
    if not (args.rate > 0 and args.duration > 0):
        parser.error(f"--rate and --duration: expected positive numbers, got {args.rate}, {args.duration}")
    return args


def measure(args, n_procs):
    """Both scenarios against one hub process; returns (one, many, cpu) for the reports below."""
    hub, address = start_hub()
    try:
        with HubClient(address, 10_000) as other:    # one neighbour for the 1-robot updates
            other.publish(np.ones(STATE_DIM))
            one = in_processes([("one", (address, args.n1, 200, hub.pid))], 300)[0]
        many = {p: [] for p in PATHS}
        cpu = {p: {"hub": 0.0, "robots": 0.0} for p in PATHS}   # CPU s over all rounds
        for k in range(args.rounds):
            for p in PATHS:
                print(f"[round {k + 1}/{args.rounds}] {args.robots} robots, {p} ...", flush=True)
                hub_cpu0 = cpu_seconds(hub.pid)
                run, robots_cpu = run_many(address, p, args.robots, n_procs, args.rate,
                                           args.duration, args.aligned)
                many[p].append(run)
                cpu[p]["hub"] += cpu_seconds(hub.pid) - hub_cpu0
                cpu[p]["robots"] += robots_cpu
    finally:
        hub.terminate()
        hub.wait(10)
    return one, many, cpu


def report_one(args, one):
    print(f"\n1 robot, back to back, {args.n1} updates per path in alternating blocks "
          "(one neighbour on the hub):")
    for p in PATHS:
        print(f" {p}:")
        print_latency("update", one[p]["total"])
        if p == "unary":
            print_latency("  publish", one[p]["publish"])
            print_latency("  fetch", one[p]["fetch"])
        print(f"    CPU per update: hub {1e3 * one[p]['hub_cpu'] / args.n1:.3f} ms, "
              f"robot process {1e3 * one[p]['cpu'] / args.n1:.3f} ms")


def report_many(args, n_procs, one, many, cpu):
    """Print the N-robot scenario; returns {path: the summary's numbers}."""
    print(f"\n{args.robots} robots @ {args.rate:g} Hz, {args.rounds} x {args.duration:g} s per path "
          f"in {n_procs} process(es), {'aligned' if args.aligned else 'spread'} phases:")
    summary = {}
    for p in PATHS:
        total = np.concatenate([r["total"] for run in many[p] for r in run.values()])
        errors = sum(r["errors"] for run in many[p] for r in run.values())
        lost = checked = 0
        for run in many[p]:
            a, b = lost_updates(run)
            lost, checked = lost + a, checked + b
        seen = sorted({len(r["reads"][-1][2]) for run in many[p] for r in run.values() if r["reads"]})
        print(f" {p}: {total.size} updates, {errors} failed calls, {lost} stale replies of "
              f"{checked} checked, neighbours seen at the end {seen}")
        print_latency("update", total)
        per_round = [stats(np.concatenate([r["total"] for r in run.values()]))[:2] for run in many[p]]
        print("    rounds (p50/p99 ms): " + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in per_round))
        if p == "unary":
            for part in ("publish", "fetch"):
                print_latency(f"  {part}", np.concatenate([r[part] for run in many[p] for r in run.values()]))
        summary[p] = (stats(one[p]["total"])[0], *stats(total)[:2], lost + errors,
                      1e3 * cpu[p]["hub"] / total.size, 1e3 * cpu[p]["robots"] / total.size,
                      1e3 * one[p]["hub_cpu"] / args.n1, 1e3 * one[p]["cpu"] / args.n1)
        print(f"    CPU per update: hub {summary[p][4]:.3f} ms, robot processes {summary[p][5]:.3f} ms")
    return summary


def report_summary(args, summary):
    print(f"\nsummary (load average at end {load_average()}):")
    print(f"  {'':40s} {'unary':>9s} {'stream':>9s}   stream/unary")
    rows = [("1 robot p50 (ms)", 0), (f"{args.robots} robots p50 (ms)", 1),
            (f"{args.robots} robots p99 (ms)", 2), ("1 robot: hub CPU per update (ms)", 6),
            ("1 robot: robot's CPU per update (ms)", 7),
            (f"{args.robots} robots: hub CPU per update (ms)", 4),
            (f"{args.robots} robots: robots' CPU per update (ms)", 5)]
    for label, i in rows:
        u, s = summary["unary"][i], summary["stream"][i]
        print(f"  {label:40s} {u:9.3f} {s:9.3f}   {s / u:.2f}")
    ratio = {p: summary[p][2] / summary[p][0] for p in PATHS}
    print(f"  {f'p99({args.robots} robots) / p50(1 robot)':40s} {ratio['unary']:9.1f} {ratio['stream']:9.1f}")
    print(f"  {'lost updates (stale + failed)':40s} {summary['unary'][3]:9d} {summary['stream'][3]:9d}")
    for p in PATHS:
        ok_ratio = ratio[p] <= 10 and summary[p][3] == 0
        print(f"  {p}: ratio <= 10 with zero lost updates {'met' if ok_ratio else 'NOT met'}; "
              f"p99 <= 10 ms {'met' if summary[p][2] <= 10 else 'NOT met'}")


def main(argv=None):
    args = parse_args(argv)
    n_procs = min(args.procs, args.robots)
    print(f"bench_comms: loopback, hub in its own process; cpu count {os.cpu_count()}; "
          f"load average at start {load_average()} (shared machine: timings are noisy)")
    one, many, cpu = measure(args, n_procs)
    report_one(args, one)
    summary = report_many(args, n_procs, one, many, cpu)
    report_summary(args, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
