"""Round 17's centroid run (64 envs, 16 minibatches) beside round 16's (64 envs, 4 minibatches) and the shipped
recipe, round 13 (e), over its five seeds.

    python reports/navigation/learner/round17/centroid_recipes.py > reports/navigation/learner/round17/centroid_recipes.md

All three train the same agent-steps (3.6 M); the 16-minibatch run takes as many gradient steps as the 16-env
recipe. The table and what it reads are round 16's (``round16/centroid_recipes.py``, which uses round 9's).
"""

import importlib.util
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
# Round 16's script has this file's name, so load it by path.
_spec = importlib.util.spec_from_file_location("round16_centroid_recipes", HERE.parent / "round16" / "centroid_recipes.py")
round16 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(round16)

RECIPES = round16.RECIPES + (("64 envs x 250 iterations, 16 minibatches (round 17), seeds 0-2",
                              [HERE / f"centroid_c64mb16_s{s}" for s in range(3)]),)

if __name__ == "__main__":
    round16.round9.main(RECIPES, title="Centroid: round 13 (e)'s recipe with 16 and with 64 envs per rollout, "
                                       "4 and 16 minibatches", at_fifths=True, seeds="the seeds")
