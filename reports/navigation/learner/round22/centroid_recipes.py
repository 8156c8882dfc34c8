"""Round 22's centroid recipe beside rounds 8-14: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round22/centroid_recipes.py > reports/navigation/learner/round22/centroid_recipes.md

Round 14's table (``round14/centroid_recipes.py``, which it imports), shortened to round 12 (b), round 13 (e)
over its five seeds (the shipped recipe), and one more recipe: round 13 (e)
(shipped) with a 4 m neighbour radius in training, ``--comm-radius 4``: each robot sees only the robots
within 4 m, in training and (the radius is stored in the policy) in compare-mpc's trials. Each run's
``compare_mpc.md`` comes from ``multientity compare-mpc --checkpoint <run>/policy.npz --scaling --no-gif``.
"""

import importlib.util
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
# Round 14's script has this file's name (and imports round 13's), so load it by path.
_spec = importlib.util.spec_from_file_location("round14_centroid_recipes",
                                               HERE.parent / "round14" / "centroid_recipes.py")
round14 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(round14)
round13, round12 = round14.round13, round14.round12

RADIUS4 = ("collision -50, 15-s episodes, cost ramping up from 2.0 m, neighbours within 4 m only (--comm-radius 4)",
           [HERE / f"centroid_ramp_r4_s{s}" for s in range(3)])

if __name__ == "__main__":
    ours = tuple(r for r in (RADIUS4,) if all((f / "compare_mpc.md").is_file() for f in r[1]))
    round12.main((round12.T15, round14.RAMP5) + ours)
    print("\n(10 robots are unseen for every recipe here. The list's header says three seeds; round 13 (e)'s "
          "line is over five, seeds 0-4.)")
