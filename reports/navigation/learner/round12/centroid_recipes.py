"""Round 12's centroid recipe beside rounds 8 and 9: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round12/centroid_recipes.py > reports/navigation/learner/round12/centroid_recipes.md

The same table as ``round9/centroid_recipes.py`` (which it imports) with one more recipe: round 8's
collision scale -50 with the collision cost charged to the robot that comes too close
(``--collision-credit own``) instead of shared by the team. Each run's ``compare_mpc.md`` comes from
``multientity compare-mpc --checkpoint <run>/policy.npz --scaling --no-gif``.
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "round9"))
from centroid_recipes import RECIPES, main  # noqa: E402

OWN = ("collision -50, each robot pays its own (--collision-credit own)",
       [HERE / f"centroid_own_s{s}" for s in range(3)])

if __name__ == "__main__":
    main(RECIPES + (OWN,))
