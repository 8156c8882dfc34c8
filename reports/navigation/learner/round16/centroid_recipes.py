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

import importlib.util
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
# Round 9's script has this file's name, so load it by path.
_spec = importlib.util.spec_from_file_location("round9_centroid_recipes", HERE.parent / "round9" / "centroid_recipes.py")
round9 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(round9)

R13, R14 = HERE.parent / "round13", HERE.parent / "round14"
RECIPES = (("16 envs x 1,000 iterations (round 13 e, shipped), seeds 0-4",
            [R13 / f"centroid_ramp_s{s}" for s in range(3)] + [R14 / f"centroid_ramp_s{s}" for s in (3, 4)]),
           ("64 envs x 250 iterations (round 16), seeds 0-2", [HERE / f"centroid_c64_s{s}" for s in range(3)]))

if __name__ == "__main__":
    round9.main(RECIPES, title="Centroid: round 13 (e)'s recipe with 16 and with 64 envs per rollout",
                at_fifths=True, seeds="the seeds")
