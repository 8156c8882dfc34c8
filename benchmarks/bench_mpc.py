"""Benchmark: centroid-MPC compute per control step (warm-started, closed loop) vs the paper.

    python benchmarks/bench_mpc.py                              # fast config, R = 2 4 6 8 10, 3 trials
    python benchmarks/bench_mpc.py --configs fast exact paper --paper-max-robots 4
    python benchmarks/bench_mpc.py --robots 4 10 --trials 10 --duration 12

Each trial spawns a seeded group (mpc.closed_loop.spawn: group centre 5-15 m
from the goal) and runs the MPC in the reference Euler closed loop at 30 Hz.
Per control step we record the wall time and the process CPU time of
``CentroidMPC.solve`` (the first, cold step of each trial is reported apart),
with one OpenBLAS thread (mpc.blas_threads). Also: SLSQP iterations, status
counts, the minimum pairwise distance and the largest body-frame velocity
over the run, settling time to 0.1 m, tracking error (mean centroid error
over the last second) and centroid travel.

Configs:
  fast   the defaults: input blocking (1,2,3,4,5,7,8), yaw_mode="fixed",
         lazy constraint rows, Hessian preconditioning, maxiter 30.
  exact  the same but yaw_mode="exact" (the paper's yaw coupling, exact
         nonlinear body-frame rows).
  paper  paper_formulation=True: no blocking, exact yaw, every row at every
         step (only preconditioning and warm start added), maxiter 100.
  noprecond  fast without the Hessian preconditioning (shows what it buys).

Goal (docs/measured.md, "Performance goals"): <= 20 ms at R = 4 and <= 200 ms at R = 10 with the constraints
held. Paper (C++, Ungar): 9.61 +- 0.29 ms at R = 4, 91.03 +- 5.52 ms at R = 10.
The machine is shared: timings are noisy (the load average is printed).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import time

import numpy as np

from mpc import CentroidMPC
from mpc.blas_threads import blas_threads
from mpc.closed_loop import run_closed_loop, spawn

PAPER_MS = {4: (9.61, 0.29), 10: (91.03, 5.52)}
PAPER_TABLE = {4: dict(err=(0.0070, 0.0030), settle=(5.35, 0.92), travel=(10.38, 1.90)),
               10: dict(err=(0.0044, 0.0020), settle=(5.90, 1.35), travel=(11.18, 2.44))}
CONFIGS = {"fast": {}, "exact": {"yaw_mode": "exact"}, "paper": {"paper_formulation": True},
           "noprecond": {"precondition": False}}


def run_trial(R, seed, duration_s, options):
    states, goal = spawn(R, seed)
    ctrl = CentroidMPC(R, **options)
    log = run_closed_loop(ctrl, states, goal, duration_s=duration_s)
    return log


def summarise(logs, R):
    v_max = np.array([2.0, 1.0, 1.5])
    wall = np.concatenate([lg["solve_ms"][1:] for lg in logs])
    cpu = np.concatenate([lg["solve_cpu_ms"][1:] for lg in logs])
    cold = np.array([lg["solve_ms"][0] for lg in logs])
    its = np.concatenate([lg["iterations"][1:] for lg in logs])
    status = collections.Counter(s for lg in logs for s in lg["status"])
    mind = min(float(lg["min_distance"].min()) for lg in logs) if R > 1 else float("inf")
    bv_excess = max(float(np.max(np.abs(lg["body_velocity"][1:]) - v_max)) for lg in logs)
    settle = np.array([lg["settling_time_s"] for lg in logs])
    return dict(
        R=R, trials=len(logs), steps=int(wall.size),
        wall_ms_mean=float(wall.mean()), wall_ms_std=float(wall.std()), wall_ms_median=float(np.median(wall)),
        wall_ms_p95=float(np.percentile(wall, 95)), wall_ms_max=float(wall.max()),
        cpu_ms_mean=float(cpu.mean()), cpu_ms_median=float(np.median(cpu)), cold_ms_mean=float(cold.mean()),
        iterations_mean=float(its.mean()), status=dict(status),
        min_distance=mind, body_velocity_excess=bv_excess,
        settled=int(np.isfinite(settle).sum()),
        settle_s_mean=float(np.nanmean(settle)) if np.isfinite(settle).any() else float("nan"),
        settle_s_std=float(np.nanstd(settle)) if np.isfinite(settle).any() else float("nan"),
        err_mean=float(np.mean([lg["tracking_error"] for lg in logs])),
        err_std=float(np.std([lg["tracking_error"] for lg in logs])),
        travel_mean=float(np.mean([lg["centroid_travel"] for lg in logs])),
        travel_std=float(np.std([lg["centroid_travel"] for lg in logs])))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, nargs="+", default=[2, 4, 6, 8, 10])
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--duration", type=float, default=10.0, help="closed-loop seconds per trial")
    p.add_argument("--configs", nargs="+", default=["fast"], choices=sorted(CONFIGS))
    p.add_argument("--paper-max-robots", type=int, default=4,
                   help="run the (slow) paper config only up to this many robots")
    p.add_argument("--paper-duration", type=float, default=2.0,
                   help="closed-loop seconds per trial for the paper config")
    p.add_argument("--json", default=None, help="also write the summaries to this file")
    args = p.parse_args(argv)

    rows, t_start = [], time.perf_counter()
    jobs = [(c, R) for c in args.configs for R in args.robots
            if not (c == "paper" and R > args.paper_max_robots)]
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores; timings noisy)")
    with blas_threads(1) as n_libs:
        print(f"OpenBLAS libraries limited to 1 thread: {n_libs}")
        for n_done, (cfg, R) in enumerate(jobs):
            dur = args.paper_duration if cfg == "paper" else args.duration
            logs = [run_trial(R, seed, dur, CONFIGS[cfg]) for seed in range(args.trials)]
            s = summarise(logs, R)
            s["config"], s["duration_s"] = cfg, dur
            rows.append(s)
            el = time.perf_counter() - t_start
            eta = el / (n_done + 1) * (len(jobs) - n_done - 1)
            print(f"[{n_done + 1}/{len(jobs)}] {cfg} R={R}: {s['wall_ms_mean']:.1f} ms/step "
                  f"(elapsed {el:.0f} s, ETA {eta:.0f} s)", flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.2f}\n")

    print("Solve time per warm control step (ms, all steps of all trials but each trial's first):")
    print(f"{'config':9} {'R':>3} {'wall mean±std':>15} {'median':>7} {'p95':>7} {'max':>7} {'cpu mean':>9} "
          f"{'cold':>7} {'iters':>6} {'paper C++':>13}")
    for s in rows:
        pm = PAPER_MS.get(s["R"])
        paper = f"{pm[0]:.2f}±{pm[1]:.2f}" if pm else "-"
        print(f"{s['config']:9} {s['R']:>3} {s['wall_ms_mean']:>8.1f}±{s['wall_ms_std']:<6.1f} "
              f"{s['wall_ms_median']:>7.1f} {s['wall_ms_p95']:>7.1f} {s['wall_ms_max']:>7.1f} "
              f"{s['cpu_ms_mean']:>9.1f} {s['cold_ms_mean']:>7.0f} {s['iterations_mean']:>6.1f} {paper:>13}")
    print("\nConstraints and task metrics (tracking error = mean centroid error over the last 1 s):")
    print(f"{'config':9} {'R':>3} {'min dist m':>10} {'v excess':>9} {'settled':>8} {'settle s':>12} "
          f"{'track err m':>16} {'travel m':>12}  status counts")
    for s in rows:
        print(f"{s['config']:9} {s['R']:>3} {s['min_distance']:>10.4f} {s['body_velocity_excess']:>9.1e} "
              f"{s['settled']:>3}/{s['trials']:<4} {s['settle_s_mean']:>6.2f}±{s['settle_s_std']:<5.2f} "
              f"{s['err_mean']:>8.4f}±{s['err_std']:<7.4f} {s['travel_mean']:>6.2f}±{s['travel_std']:<5.2f} "
              f" {s['status']}")
    print("\nPaper (MPC, C++, 10 trials): " + "; ".join(
        f"R={R}: err {v['err'][0]}±{v['err'][1]} m, settle {v['settle'][0]}±{v['settle'][1]} s, "
        f"travel {v['travel'][0]}±{v['travel'][1]} m, {PAPER_MS[R][0]}±{PAPER_MS[R][1]} ms"
        for R, v in PAPER_TABLE.items()))
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(rows, fh, indent=1)
        os.replace(tmp, args.json)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
