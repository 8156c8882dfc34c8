"""Soccer policies against the scripted opponents only: still robots and the full-strength bot.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/vs_scripted.py CKPT [CKPT ...] [--matches 200] [--sampled]
        [--field-edge wall|slope]

For each checkpoint: ``--matches`` 3 v 3 matches against still robots and as many against the bot
(strength 1), Beta mean (``--sampled``: actions sampled from the Beta, as in training), through
``multientity reproduce soccer``'s own ``play`` with its VecEnv seeded by ``--seed`` (that command's
default 0), so the figures are those its rows would show. Prints a markdown table of wins, draws and
losses with the Wilson 95 % interval of the win rate. ``--field-edge``: play on that field (default:
the one each policy was trained on).
"""

import argparse
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from multientity.cmd_reproduce_soccer import play, tally  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.soccer import FIELD_EDGES  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--matches", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0, help="seed of the matches' VecEnv (reproduce soccer's default: 0)")
    ap.add_argument("--sampled", action="store_true", help="sample the team's actions (training's rule), not the Beta mean")
    ap.add_argument("--field-edge", choices=FIELD_EDGES, default=None,
                    help="the field's edge (default: the one each policy was trained on)")
    ap.add_argument("--kick-restitution", type=float, default=None,
                    help="the ball's robot-ball restitution (default: the one each policy was trained with)")
    args = ap.parse_args()
    rule = "actions sampled from the Beta (generator seed = VecEnv seed)" if args.sampled else "Beta mean"
    field = f", field edge: {args.field_edge}" if args.field_edge else ""
    if args.kick_restitution is not None:
        field += f", kick restitution: {args.kick_restitution}"
    print(f"3 v 3, {rule}, {args.matches} matches per row (VecEnv seed {args.seed}){field}; "
          "written by `vs_scripted.py`.\n")
    print("| checkpoint | opponents | wins | draws | losses | win rate (95 %) |")
    print("|---|---|---|---|---|---|")
    for path in args.checkpoints:
        policy = load_policy(path)
        opts = policy.spec.get("extra", {}).get("env_options", {})
        flags = (opts.get("observe_teammates", True), opts.get("observe_opponents", True))
        for opp in ("still", "bot"):
            t = tally(play((policy, flags), opp, args.matches, args.seed, deterministic=not args.sampled,
                         edge=args.field_edge, kick=args.kick_restitution))
            lo, hi = t["win_ci95"]
            print(f"| `{path}` | {opp} | {t['win']} | {t['draw']} | {t['loss']} | "
                  f"{t['win_rate']:.1%} [{lo:.1%}, {hi:.1%}] |", flush=True)


if __name__ == "__main__":
    main()
