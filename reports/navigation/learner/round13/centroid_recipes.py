"""Round 13's centroid recipe beside rounds 8, 9 and 12: the MPC comparison and the training curves, per seed.

    python reports/navigation/learner/round13/centroid_recipes.py > reports/navigation/learner/round13/centroid_recipes.md

The table of ``round9/centroid_recipes.py`` (which it imports) with round 12's recipes and round 13's,
each round 12 (b)'s 15-s training episodes (``--time-limit 15``) with one change: (d) 1-8 robots in
training (``--robots 1-8``) instead of 1-6, so that 10 robots stays an unseen count; (e) a collision
cost that grows as a pair closes in (``--collision-margin 0.4 --collision-shape ramp``: 0 at 2.0 m,
the full cost at 1.6 m). Each run's ``compare_mpc.md`` comes from ``multientity compare-mpc
--checkpoint <run>/policy.npz --scaling --no-gif``.
"""

import importlib.util
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
# Round 12's script has this file's name (and imports round 9's, a third one), so load it by path.
_spec = importlib.util.spec_from_file_location("round12_centroid_recipes",
                                               HERE.parent / "round12" / "centroid_recipes.py")
round12 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(round12)

T15R8 = ("collision -50, 15-s episodes, 1-8 robots (--time-limit 15 --robots 1-8)",
         [HERE / f"centroid_t15r8_s{s}" for s in range(3)])
RAMP = ("collision -50, 15-s episodes, cost ramping up from 2.0 m (--collision-margin 0.4 --collision-shape ramp)",
        [HERE / f"centroid_ramp_s{s}" for s in range(3)])

if __name__ == "__main__":
    ours = tuple(r for r in (T15R8, RAMP) if all((f / "compare_mpc.md").is_file() for f in r[1]))
    round12.main(round12.RECIPES + (round12.OWN, round12.T15, round12.T15R10) + ours)
    print("\n(The table's header says 10 robots are unseen, as they are for every recipe but round 12's "
          "1-10 robots, which has seen 10.)")
