"""Round 16's centroid runs (64 envs per rollout) beside the shipped recipe, round 13 (e), over its five seeds.

    python reports/navigation/learner/round16/centroid_recipes.py > reports/navigation/learner/round16/centroid_recipes.md

Both recipes train the same agent-steps: round 13 (e) 1,000 iterations of 16 envs, round 16 250 of 64.
Reads each run's ``compare_mpc.md`` (``multientity compare-mpc --checkpoint <run>/policy.npz --scaling
--no-gif``: 10 trials of 15 s at 4 robots and at 10, the unseen count) and its ``progress.csv`` (training
success, sampled actions, the trainer's window of the last 100 episodes). Prints, per run, success,
tracking error and the smallest pair distance at 4 and 10 robots and the training success at each fifth
of the run (iterations 200 ... 1,000 at 16 envs, 50 ... 250 at 64: the same agent-steps); then, per
recipe, min / median / max of the successes.
"""

import pathlib
import statistics
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "round8"))
sys.path.insert(0, str(HERE.parent / "round9"))
from centroid_recipes import training  # noqa: E402  (round 9's: training success per iteration)
from centroid_table import rows as mpc_rows  # noqa: E402  (the RL rows of a compare_mpc.md)

R13, R14 = HERE.parent / "round13", HERE.parent / "round14"
RECIPES = (("16 envs x 1,000 iterations (round 13 e, shipped), seeds 0-4",
            [R13 / f"centroid_ramp_s{s}" for s in range(3)] + [R14 / f"centroid_ramp_s{s}" for s in (3, 4)]),
           ("64 envs x 250 iterations (round 16), seeds 0-2", [HERE / f"centroid_c64_s{s}" for s in range(3)]))


def main():
    print("Centroid: round 13 (e)'s recipe with 16 and with 64 envs per rollout, final checkpoints (Beta mean); "
          "written by `centroid_recipes.py`.\n")
    print("| recipe | seed | 4 robots: success | tracking (m) | min distance (m) | 10 robots (unseen): success | "
          "tracking (m) | min distance (m) | training success at each fifth of the run (%) |")
    print("|---|---|---|---|---|---|---|---|---|")
    spread = []
    for label, folders in RECIPES:
        ok = {4: [], 10: []}
        for k, folder in enumerate(folders):
            r = mpc_rows(folder / "compare_mpc.md")
            cells = []
            for R in (4, 10):
                s, n, err, sd, dmin = r[R]
                ok[R].append(s)
                cells += [f"{s}/{n}", f"{err:.4f} ± {sd:.4f}", f"{dmin:.3f}"]
            tr = training(folder / "progress.csv")
            last = max(tr)
            cells.append(" / ".join(f"{tr[last * q // 5]:.0f}" for q in range(1, 6)))
            print(f"| {label} | {k} (`{folder.parent.name}/{folder.name}`) | " + " | ".join(cells) + " |")
        spread.append((label, ok))
    print("\nSuccesses out of 10, min / median / max over the seeds:\n")
    for label, ok in spread:
        print(f"- {label}: " + "; ".join(f"{R} robots {min(v)} / {statistics.median(v):g} / {max(v)}"
                                         for R, v in ok.items()))


if __name__ == "__main__":
    main()
