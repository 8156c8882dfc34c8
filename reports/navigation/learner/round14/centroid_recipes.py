"""Round 14's centroid recipe beside rounds 8, 9, 12 and 13: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round14/centroid_recipes.py > reports/navigation/learner/round14/centroid_recipes.md

Round 13's table (``round13/centroid_recipes.py``, which it imports) with one more recipe: round 13 (e)
with a wider ramp, (f) ``--collision-margin 0.6 --collision-shape ramp``: a robot's share of the
collision cost is 0 at 2.2 m, half at 1.9 m and all of it at 1.6 m; and (e) itself over five seeds,
round 13's three and seeds 3 and 4 run in this round. Each run's ``compare_mpc.md`` comes from
``multientity compare-mpc --checkpoint <run>/policy.npz --scaling --no-gif``.
"""

import importlib.util
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
# Round 13's script has this file's name (and imports round 12's), so load it by path.
_spec = importlib.util.spec_from_file_location("round13_centroid_recipes",
                                               HERE.parent / "round13" / "centroid_recipes.py")
round13 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(round13)
round12 = round13.round12

RAMP06 = ("collision -50, 15-s episodes, cost ramping up from 2.2 m (--collision-margin 0.6 --collision-shape ramp)",
          [HERE / f"centroid_ramp06_s{s}" for s in range(3)])

RAMP5 = ("collision -50, 15-s episodes, cost ramping up from 2.0 m (round 13 e), seeds 0-4",
         list(round13.RAMP[1]) + [HERE / f"centroid_ramp_s{s}" for s in (3, 4)])

if __name__ == "__main__":
    ours = tuple(r for r in (round13.T15R8, round13.RAMP, RAMP06, RAMP5) if all((f / "compare_mpc.md").is_file() for f in r[1]))
    round12.main(round12.RECIPES + (round12.OWN, round12.T15, round12.T15R10) + ours)
    print("\n(The table's header says 10 robots are unseen, as they are for every recipe but round 12's "
          "1-10 robots, which has seen 10.)")
    if RAMP5 in ours:
        print("\n(The list's header says three seeds; its last line, round 13 (e) over seeds 0-4, is over five.)")
