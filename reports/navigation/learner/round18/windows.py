"""Training return against success over a run, in windows of iterations: when the return rises while
success falls at the same curriculum level, the policy is earning the reward some other way than by
finishing (learner.md, round 1: the table's reward pays for hovering near an unreached goal).

For each window of ``--window`` iterations of a run's stage-1 ``progress.csv``: the mean over the
window's rows of the training return (team return per episode, last 100 episodes), the training
success and episode length (decisions), the curriculum level, and the cross-corridor validation
snapshots (``validation.csv``, Beta mean, 50 episodes) that fall in the window.

    python reports/navigation/learner/round18/windows.py RUN [RUN ...] [--window 200]
"""

import argparse
import csv
import pathlib


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def mean(values):
    values = [float(v) for v in values if v not in ("", None)]
    return sum(values) / len(values) if values else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="training folders (their stage1/ when they have one)")
    ap.add_argument("--window", type=int, default=200, help="iterations per window")
    args = ap.parse_args()
    for run in map(pathlib.Path, args.runs):
        stage = run / "stage1" if (run / "stage1" / "progress.csv").is_file() else run
        progress, validation = rows(stage / "progress.csv"), rows(stage / "validation.csv")
        print(f"\n{run} ({stage.name}/progress.csv, validation.csv)\n")
        print("| iterations | agent-steps (M) at the end | training return | training success | "
              "episode length (decisions) | curriculum level | validation success (%) |")
        print("|---|---|---|---|---|---|---|")
        last = int(progress[-1]["iteration"])
        for start in range(1, last + 1, args.window):
            end = min(start + args.window - 1, last)
            w = [r for r in progress if start <= int(r["iteration"]) <= end]
            v = [r for r in validation if start <= int(r["iteration"]) <= end]
            print(f"| {start}-{end} | {float(w[-1]['agent_steps']) / 1e6:.1f} | "
                  f"{mean(r['return_mean'] for r in w):.1f} | {100 * mean(r['success_rate'] for r in w):.0f} % | "
                  f"{mean(r['episode_length_mean'] for r in w):.0f} | {mean(r['level_mean'] for r in w):.2f} | "
                  + " / ".join(f"{100 * float(r['success_rate']):.0f}" for r in v) + " |")


if __name__ == "__main__":
    main()
