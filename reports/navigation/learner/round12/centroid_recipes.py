"""Round 12's centroid recipe beside rounds 8 and 9: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round12/centroid_recipes.py > reports/navigation/learner/round12/centroid_recipes.md

The same table as ``round9/centroid_recipes.py`` (which it imports) with round 12's recipes, each
round 8's collision scale -50 with one change: the collision cost charged to the robot that comes
too close (``--collision-credit own``) instead of shared by the team; training episodes of 15 s,
the length of compare-mpc's trials (``--time-limit 15``); and the same with 1-10 robots in training
(``--robots 1-10``: 10 robots is then a seen count). Each run's ``compare_mpc.md`` comes from
``multientity compare-mpc --checkpoint <run>/policy.npz --scaling --no-gif``.
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "round9"))
from centroid_recipes import RECIPES, main  # noqa: E402

OWN = ("collision -50, each robot pays its own (--collision-credit own)",
       [HERE / f"centroid_own_s{s}" for s in range(3)])
T15 = ("collision -50, 15-s training episodes (--time-limit 15)", [HERE / f"centroid_t15_s{s}" for s in range(3)])
T15R10 = ("collision -50, 15-s episodes, 1-10 robots (--time-limit 15 --robots 1-10)",
          [HERE / f"centroid_t15r10_s{s}" for s in range(3)])

if __name__ == "__main__":
    main(RECIPES + tuple(r for r in (OWN, T15, T15R10) if all((f / "compare_mpc.md").is_file() for f in r[1])))
    print("\n(The table's header says 10 robots are unseen, as they are for every recipe but the last: the one "
          "trained with 1-10 robots has seen 10.)")
