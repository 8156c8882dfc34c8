"""How often a soccer team passes: the report's pass detector over many single 3-v-3 matches.

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/pass_scan.py CKPT OPPONENT [--matches 150]
        [--max-gap-s S] [--gif-seed S --gif OUT.gif]

OPPONENT is ``still``, ``bot`` or an unaware checkpoint (played with both categories empty, as in
``multientity reproduce soccer``). Matches are seeded 10000 + k, as that command's event search
seeds them, and played by its own ``record_match`` (Beta mean on both sides). Prints every match
with a pass (``find_passes`` with its default 1.5 m of ball travel), the number of passes for
three travel thresholds, and how many robots of the team touch the ball in a match: 1 means one
robot did all the team's play. ``--max-gap-s S``: count only passes received within S seconds of
the release (``find_passes``'s ``max_gap_s``; default: no limit, as the report's search).
``--gif-seed S --gif OUT.gif``: instead, draw the first pass of match seed S as the report draws its
pass (1 s before the release to 2 s after the reception).
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from multientity.cmd_reproduce_soccer import EVENT_SEED, match_options  # noqa: E402
from multientity.soccer_events import event_window, find_passes, record_match, render_window, touch_runs  # noqa: E402
from rl import load_policy  # noqa: E402

THRESHOLDS_M = (0.5, 1.0, 1.5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("opponent", help="still, bot, or an unaware soccer checkpoint")
    ap.add_argument("--matches", type=int, default=150)
    ap.add_argument("--max-gap-s", type=float, default=None,
                    help="count only passes received within this many seconds of the release")
    ap.add_argument("--kick-restitution", type=float, default=None,
                    help="the ball's robot-ball restitution (default: the one the policy was trained with)")
    ap.add_argument("--gif-seed", type=int, default=None, help="draw the first pass of this match seed")
    ap.add_argument("--gif", default=None, help="where --gif-seed's GIF goes")
    args = ap.parse_args()
    if (args.gif_seed is None) != (args.gif is None):
        raise SystemExit("--gif-seed and --gif go together")
    if args.matches < 1:
        raise SystemExit(f"--matches must be >= 1, got {args.matches}")
    team = load_policy(args.checkpoint)
    opts = team.spec.get("extra", {}).get("env_options", {})
    kw = dict(n_robots=3, n_opponents=3, observe_teammates=opts.get("observe_teammates", True),
              observe_opponents=opts.get("observe_opponents", True))
    if args.opponent in ("still", "bot"):
        kw["opponent"] = args.opponent
    else:
        kw.update(opponent=load_policy(args.opponent), opponent_observe_teammates=False,
                  opponent_observe_opponents=False)
    kw.update(match_options(team, kw["opponent"]))
    if args.kick_restitution is not None:
        kw["kick_restitution"] = args.kick_restitution
    if args.gif_seed is not None:
        env, trace = record_match(team, args.gif_seed, kw)
        hits = find_passes(trace, max_gap_s=args.max_gap_s)
        if not hits:
            raise SystemExit(f"no pass in match seed {args.gif_seed}")
        h = hits[0]
        t, before, after = event_window("pass", h, env.dt)
        render_window(env, pathlib.Path(args.gif), t, before_s=before, after_s=after,
                      title=f"pass: {'/'.join(pathlib.Path(args.checkpoint).parts[-2:])} (blue), seed {args.gif_seed}")
        print(f"wrote {args.gif}: {h}")
        return
    passes = dict.fromkeys(THRESHOLDS_M, 0)
    touchers = []
    for k in range(args.matches):
        seed = EVENT_SEED + k
        env, trace = record_match(team, seed, kw)
        A = trace["n_team"]
        touchers.append(len({i for i, _, _ in touch_runs(trace["touch"]) if i < A}))
        found = {m: find_passes(trace, min_travel_m=m, max_gap_s=args.max_gap_s) for m in THRESHOLDS_M}
        for m in THRESHOLDS_M:
            passes[m] += len(found[m])
        for p in found[1.5]:          # find_passes's default travel
            gap_s = (p["t_receive"] - p["t_release"]) * env.dt
            print(f"match seed {seed} ({trace['outcome']}): robot {p['from']} -> {p['to']}, "
                  f"{p['travel_m']:.1f} m in {gap_s:.1f} s, released at {p['t_release'] * env.dt:.1f} s", flush=True)
    hist = np.bincount(touchers, minlength=A + 1)
    limit = "" if args.max_gap_s is None else f", passes received within {args.max_gap_s:g} s"
    if args.kick_restitution is not None:
        limit += f", kick restitution {args.kick_restitution:g}"
    print(f"\n{args.checkpoint} against {args.opponent}, {args.matches} matches (seeds {EVENT_SEED}+k){limit}:")
    print("passes, by the ball's travel between the two touches: "
          + ", ".join(f">= {m} m: {passes[m]}" for m in THRESHOLDS_M))
    print("matches in which 0 / 1 / 2 / 3 of the team's robots touch the ball: "
          + " / ".join(str(int(h)) for h in hist[:4]) + f" (mean {np.mean(touchers):.2f})")


if __name__ == "__main__":
    main()
