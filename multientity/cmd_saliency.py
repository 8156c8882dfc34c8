"""``multientity saliency CHECKPOINT --seed S``: a packing policy's saliency over one episode, drawn
like the paper's Fig. "saliency" (three moments, each robot's saliency over boxes and neighbours as
lines on the scene), with the paper's observations checked on that episode.

    multientity saliency checkpoints/packing_gee.npz --seed 1000          # runs/saliency_packing_gee_seed1000.png
    multientity saliency POLICY --seed 3 --robots 3 --boxes 5 --moments 2,8,15 --out fig.png

The episode is ``reset(seed=S)`` of 4 robots x 4 boxes (``--robots``, ``--boxes``) over the full
spawn range with a 45 s limit (``--time-limit``), deterministic actions; the moments are chosen as
in ``multientity.packing_saliency.choose_moments`` unless ``--moments`` gives three times (s).
"""

from __future__ import annotations

import pathlib

from multientity.cmd_reproduce_packing import parse_counts
from multientity.packing_eval import load_packing_policy, packing_env_kwargs

HELP = "a packing policy's per-entity saliency over one episode, drawn on the scene at three moments"
OUT_IS_FILE = True


def add_arguments(parser):
    parser.add_argument("checkpoint", help="a packing policy (e.g. checkpoints/packing_gee.npz)")
    parser.add_argument("--seed", type=int, required=True, help="the episode: reset(seed=S)")
    parser.add_argument("--robots", default="4", help="robots (1-10, default 4)")
    parser.add_argument("--boxes", default="4", help="boxes (1-10, default 4)")
    parser.add_argument("--time-limit", type=float, default=45.0, help="episode limit (s, default 45)")
    parser.add_argument("--moments", default=None,
                        help="three times (s) to draw, comma-separated (default: 1 s in, a robot joining "
                             "another on a box, all boxes but one in the site)")
    parser.add_argument("--out", default=None, help="PNG (default runs/saliency_<checkpoint>_seed<S>.png)")


def _count(text, option):
    counts = parse_counts(text, option)
    if len(counts) != 1:
        raise ValueError(f"{option} must be one number (one episode), got {text!r}")
    return counts[0]


def _moments(text, T, dt):
    try:
        ts = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"--moments must be three comma-separated times in s, got {text!r}") from None
    if len(ts) != 3 or any(t < 0 for t in ts):
        raise ValueError(f"--moments must be three times >= 0 (s), got {text!r}")
    ks = [int(round(t / dt)) for t in ts]
    if max(ks) >= T:
        raise ValueError(f"--moments: the episode lasts {T * dt:.1f} s, got {text!r}")
    return ks, [f"at {t:g} s" for t in ts]


def run(args) -> int:
    from multientity import packing_saliency
    R, B = _count(args.robots, "--robots"), _count(args.boxes, "--boxes")
    if R < 2:
        raise ValueError("--robots must be >= 2: a lone robot has no neighbours to attend to")
    if not args.time_limit > 0:
        raise ValueError(f"--time-limit must be > 0 (s), got {args.time_limit}")
    if args.moments is not None:
        _moments(args.moments, 10 ** 9, 0.1)                      # the format, before the episode
    policy = load_packing_policy(args.checkpoint, option="CHECKPOINT")
    kw = packing_env_kwargs(policy, R, B, args.time_limit)
    out = pathlib.Path(args.out or f"runs/saliency_{pathlib.Path(args.checkpoint).stem}_seed{args.seed}.png")
    print(f"episode seed {args.seed}: {R} robots x {B} boxes, {args.time_limit:g} s")
    trace = packing_saliency.record(policy, kw, 1, args.seed)[0]
    T = len(trace["inside"])
    moments, labels = (_moments(args.moments, T, trace["dt"]) if args.moments
                       else packing_saliency.choose_moments(trace))
    packing_saliency.draw_figure(trace, moments, labels, out)
    r = trace["result"]
    print(f"{'success in %.1f s' % r['completion_time_s'] if r['success'] else 'no success'}; "
          f"{r['boxes_in_site']}/{r['n_boxes']} boxes in the site; moments "
          + ", ".join(f"{m * trace['dt']:.1f} s ({lab})" for m, lab in zip(moments, labels)))
    print("\n".join(packing_saliency.observation_lines(packing_saliency.check_observations(trace))))
    print(f"wrote {out}")
    return 0
