"""The centroid recipes of rounds 8 and 9 side by side: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round9/centroid_recipes.py > reports/navigation/learner/round9/centroid_recipes.md

Reads each run's ``compare_mpc.md`` (``multientity compare-mpc --checkpoint <run>/policy.npz --scaling
--no-gif``: 10 trials of 15 s at 4 robots and at 10, the unseen count) and its ``progress.csv``
(training success, sampled actions, the trainer's window of the last 100 episodes). Prints, per run,
success, tracking error and the smallest pair distance at 4 and 10 robots and the training success
every 200 iterations; then, per recipe with three seeds, min / median / max of the successes.
"""

import csv
import pathlib
import statistics
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROUND8 = HERE.parent / "round8"
sys.path.insert(0, str(ROUND8))
from centroid_table import rows as mpc_rows  # noqa: E402  (the RL rows of a compare_mpc.md)

RECIPES = (("collision -50 (round 8)", [ROUND8 / f"centroid_col50_s{s}" for s in range(3)]),
           ("collision -50, penalty from 1.8 m (--collision-margin 0.2)", [HERE / f"centroid_m02_s{s}" for s in range(3)]))


def training(path):
    with open(path) as f:
        return {int(r["iteration"]): 100 * float(r["success_rate"]) for r in csv.DictReader(f) if r["success_rate"]}


def main(recipes=RECIPES, title="Centroid recipes, 3 seeds each", at_fifths=False, seeds="the three seeds"):
    """Print the table. ``at_fifths``: training success at each fifth of every run (runs of different
    lengths side by side) instead of at iterations 200, 400, ..., 1,000."""
    cols = list(range(200, 1001, 200))
    print(f"{title}, final checkpoints (Beta mean); written by `centroid_recipes.py`.\n")
    when = "at each fifth of the run" if at_fifths else "at it " + " / ".join(map(str, cols))
    print("| recipe | seed | 4 robots: success | tracking (m) | min distance (m) | 10 robots (unseen): success | "
          f"tracking (m) | min distance (m) | training success {when} (%) |")
    print("|---|---|---|---|---|---|---|---|---|")
    spread = []
    for label, folders in recipes:
        ok = {4: [], 10: []}
        for k, folder in enumerate(folders):
            r = mpc_rows(folder / "compare_mpc.md")
            cells = []
            for R in (4, 10):
                s, n, err, sd, dmin = r[R]
                ok[R].append(s)
                cells += [f"{s}/{n}", f"{err:.4f} ± {sd:.4f}", f"{dmin:.3f}"]
            tr = training(folder / "progress.csv")
            at = [max(tr) * q // 5 for q in range(1, 6)] if at_fifths else cols
            cells.append(" / ".join(f"{tr[c]:.0f}" for c in at))
            print(f"| {label} | {k} (`{folder.parent.name}/{folder.name}`) | " + " | ".join(cells) + " |")
        spread.append((label, ok))
    print(f"\nSuccesses out of 10, min / median / max over {seeds}:\n")
    for label, ok in spread:
        print(f"- {label}: " + "; ".join(f"{R} robots {min(v)} / {statistics.median(v):g} / {max(v)}"
                                         for R, v in ok.items()))


if __name__ == "__main__":
    main()
