"""Training success of the round-8 centroid runs over their iterations: does a run decline?

    python reports/navigation/learner/round8/centroid_training.py > centroid_training.md

Reads each run's progress.csv (copied beside this script) and prints the training success
(sampled actions, over the trainer's window of the last 100 episodes) every 100 iterations,
the highest value, the last one, and the drop from the highest to the lowest value after it.
"""

import csv
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
RUNS = (("the reward as shipped", "centroid_s0"),
        ("a close pair ends the episode (--terminate-on-collision)", "centroid_term_s0"),
        ("collision scale -50 (--reward-scale collision=-50)", "centroid_col50_s0"),
        ("collision scale -50, seed 1", "centroid_col50_s1"),
        ("collision scale -50, seed 2", "centroid_col50_s2"))


def main():
    print("Training success (%, sampled actions, last 100 episodes) of each run, linear learning rate "
          "3e-4 -> 0 over 1,000 iterations; written by `centroid_training.py`.\n")
    cols = list(range(100, 1001, 100))
    print("| run | folder | " + " | ".join(f"it {c}" for c in cols) + " | highest | last | largest drop after the highest |")
    print("|---|---|" + "---|" * (len(cols) + 3))
    for label, folder in RUNS:
        path = HERE / folder / "progress.csv"
        if not path.is_file():
            continue
        with open(path) as f:
            succ = {int(r["iteration"]): 100 * float(r["success_rate"]) for r in csv.DictReader(f)
                    if r["success_rate"] != ""}                 # empty before the first episode ends
        its = sorted(succ)
        best_it = max(its, key=lambda i: (succ[i], -i))
        after = [succ[i] for i in its if i >= best_it]
        cells = " | ".join(f"{succ[c]:.0f}" if c in succ else "" for c in cols)
        print(f"| {label} | `{folder}` | {cells} | {succ[best_it]:.0f} (it {best_it}) | {succ[its[-1]]:.0f} | "
              f"{succ[best_it] - min(after):.0f} |")


if __name__ == "__main__":
    main()
