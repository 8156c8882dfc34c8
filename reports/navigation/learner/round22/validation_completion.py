"""Cross-corridor validation over a run, in windows of iterations: success and completion time.

For each run (a training folder; its ``stage1/`` when it has one) and each window of ``--window``
stage-1 iterations: the mean validation success (Beta mean, 50 episodes per snapshot) and the mean
of the snapshots' completion times (s, over each snapshot's successful episodes), from the run's
``validation.csv``. Then one line per group of runs (``NAME=RUN,RUN,...``) with the median over
its runs of each window's mean completion time.

    python reports/navigation/learner/round22/validation_completion.py NAME=RUN[,RUN...] [...] [--window 250]
"""

import argparse
import csv
import math
import pathlib
import statistics


def snapshots(run):
    """[(iteration, success_rate, completion_time_mean_s)] of a run's stage-1 validation."""
    run = pathlib.Path(run)
    stage = run / "stage1" if (run / "stage1" / "validation.csv").is_file() else run
    with open(stage / "validation.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("stage", "1") in ("", "1")]
    if not rows:
        raise SystemExit(f"{stage / 'validation.csv'}: no stage-1 rows")
    return [(int(r["iteration"]), float(r["success_rate"]), float(r["completion_time_mean_s"])) for r in rows]


def windowed(snaps, window):
    """{window index: (mean success, mean completion over the snapshots that have one)}."""
    out = {}
    for k in sorted({(it - 1) // window for it, _, _ in snaps}):
        inside = [(s, c) for it, s, c in snaps if (it - 1) // window == k]
        times = [c for _, c in inside if not math.isnan(c)]
        out[k] = (sum(s for s, _ in inside) / len(inside), sum(times) / len(times) if times else float("nan"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="+", help="NAME=RUN[,RUN...]")
    ap.add_argument("--window", type=int, default=250, help="iterations per window (> 0)")
    args = ap.parse_args()
    if args.window < 1:
        raise SystemExit("--window must be > 0")
    groups = []
    for g in args.groups:
        name, sep, runs = g.partition("=")
        if not sep or not runs:
            raise SystemExit(f"expected NAME=RUN[,RUN...], got {g!r}")
        groups.append((name, [(r, windowed(snapshots(r), args.window)) for r in runs.split(",")]))
    keys = sorted({k for _, runs in groups for _, w in runs for k in w})
    head = " | ".join(f"{k * args.window + 1}-{(k + 1) * args.window}" for k in keys)
    print(f"Validation success (%) and completion time (s), stage 1, windows of {args.window} iterations\n")
    print(f"| run | {head} |")
    print("|---|" + "---|" * len(keys))
    for name, runs in groups:
        for run, w in runs:
            cells = [f"{100 * w[k][0]:.0f} % / {w[k][1]:.1f}" if k in w else "" for k in keys]
            print(f"| {name}: {run} | " + " | ".join(cells) + " |")
    print("\nMedian over each group's runs of the window's completion time (s)\n")
    print(f"| group | {head} |")
    print("|---|" + "---|" * len(keys))
    for name, runs in groups:
        cells = []
        for k in keys:
            t = [w[k][1] for _, w in runs if k in w and not math.isnan(w[k][1])]
            cells.append(f"{statistics.median(t):.1f} ({len(t)})" if t else "")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
