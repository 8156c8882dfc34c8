"""The yardstick against itself: the full-strength scripted bot as the learning team, 3 v 3.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/bot_vs_bot.py [--matches 400] [--strength 1.0]
        [--field-edge wall|slope]

How hard is "beat the bot in 70 % of matches"? A team exactly as good as the bot wins as often as it
loses; this script measures how the matches of two such teams end. The learning team is a
``sim.soccer_bot.SoccerBot`` at full strength (the yardstick's own rules), its opponents the env's
``"bot"`` at ``--strength``; single matches of seeds 0 .. N-1 (``sim.soccer_bot.play_match``), the
side each team defends drawn per match as in training. Prints wins / draws / losses from the
learning team's side with the Wilson 95 % interval of the win rate.
"""

import argparse
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.evaluation import wilson_interval  # noqa: E402
from sim.soccer import FIELD_EDGES  # noqa: E402
from sim.soccer_bot import play_match  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--matches", type=int, default=400)
    ap.add_argument("--strength", type=float, default=1.0, help="the opponents' bot strength (default 1)")
    ap.add_argument("--field-edge", choices=FIELD_EDGES, default="wall", help="the field's edge (default wall)")
    args = ap.parse_args()
    if args.matches < 1:
        raise SystemExit(f"--matches must be >= 1, got {args.matches}")
    env = sim.make("soccer", n_robots=3, n_opponents=3, opponent="bot", bot_strength=args.strength, record=False,
                   field_edge=args.field_edge)
    counts = {"win": 0, "draw": 0, "loss": 0}
    for k in range(args.matches):
        counts[play_match(env, "bot", seed=k)["outcome"]] += 1
    lo, hi = wilson_interval(counts["win"], args.matches)
    decided = counts["win"] + counts["loss"]
    print(f"full-strength bot (learning team) v bot at strength {args.strength:g}, 3 v 3, {args.matches} matches "
          f"(seeds 0..{args.matches - 1}{', field edge slope' if args.field_edge == 'slope' else ''}): "
          f"wins {counts['win']}, draws {counts['draw']}, losses {counts['loss']}; "
          f"win rate {counts['win'] / args.matches:.1%} [{lo:.1%}, {hi:.1%}]"
          + (f"; of the {decided} decided: {counts['win'] / decided:.1%}" if decided else ""))


if __name__ == "__main__":
    main()
