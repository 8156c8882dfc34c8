"""``multientity compare-runs``: training recipes side by side over seeds, from their validation curves.

    multientity compare-runs "fixed=runs/l11/gee_fixed_s0,runs/l11/gee_fixed_s1" \\
        "baseline=runs/long/navigation_gee" --out reports/navigation/recipes.md

Each argument is ``LABEL=RUN[,RUN...]``: a recipe and its runs (one per seed).
A run is a training folder with ``validation.csv`` (``train --validate-every``)
or a CSV file of the same kind (``eval --csv`` rows of snapshots: iteration,
training_min or time_s, agent_steps, success_rate). For every recipe the
table gives, per seed and as min / median / max over seeds: the last
snapshot's validation success, the best, the first time (minutes,
agent-steps) it reached the threshold (``--threshold``, 90 %), whether every
later snapshot stayed at or above it ("held"), and the lowest success after
first reaching it. A PNG beside the table draws every seed's curve.
Nothing is chosen or dropped: every snapshot of every run counts.
``--every-minutes 5`` also judges every run on the snapshots a check every 5
minutes of training time would see (the first at or after each multiple of
5 minutes, and the last). ``--training-at 25,50,200`` adds each run's training statistics at those
iterations from its ``progress.csv`` (success over the statistics window,
mean curriculum level, mean team return); with it, runs that were stopped
before their first validation snapshot are listed there only.
"""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from rl.plotting import save_figure
from gee.checkpoint import write_text_atomic

OUT_IS_FILE = True                      # --out names the file to write
HELP = "compare training recipes over seeds from their validation curves (table + plot)"


# What each --metric column scores (the report's header and the plot's axis say it).
METRICS = {"success_rate": "cross-corridor, Beta-mean actions",
           "success_rate_sampled": "cross-corridor, sampled actions",
           "demo_success_rate": "the demo's setting, Beta-mean actions"}


def add_arguments(parser):
    parser.add_argument("recipes", nargs="+", metavar="LABEL=RUN[,RUN...]",
                        help="a recipe's label and its runs (training folders or validation CSVs)")
    parser.add_argument("--threshold", type=float, default=0.9, help="validation success to reach and hold")
    parser.add_argument("--out", default="runs/compare_runs.md", help="markdown file to write (PNG beside it)")
    parser.add_argument("--metric", default="success_rate",
                        choices=tuple(METRICS),
                        help="validation column to compare: cross-corridor with Beta-mean actions (default) or "
                             "sampled actions, or the demo's setting (navigation runs from round 5 on)")
    parser.add_argument("--every-minutes", type=float, default=None, metavar="M",
                        help="also judge each run on the snapshots a check every M minutes of training would "
                             "see (the first at or after each multiple of M minutes, and the last)")
    parser.add_argument("--training-at", default=None, metavar="IT,IT,...",
                        help="also tabulate training success, curriculum level and return at these "
                             "iterations (from each run's progress.csv)")


def parse_recipe(text: str):
    label, sep, runs = text.partition("=")
    if not sep or not label.strip() or not runs.strip():
        raise ValueError(f"expected LABEL=RUN[,RUN...], got {text!r}")
    return label.strip(), [r.strip() for r in runs.split(",") if r.strip()]


def read_curve(run, allow_empty=False, metric="success_rate") -> list[dict]:
    """Validation rows of a run, sorted by iteration: iteration, minutes, agent_steps, success (the
    column ``metric``; rows where it is empty are skipped).

    ``allow_empty``: a training folder without validation rows gives ``[]`` instead of an error."""
    path = pathlib.Path(run)
    if path.is_dir():
        path = path / "validation.csv"
        if allow_empty and not path.is_file():
            return []
    if not path.is_file():
        raise ValueError(f"{run}: no validation.csv (train with --validate-every) and not a CSV file")
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            if metric != "success_rate" and r.get(metric, "") == "":
                continue                               # a run validated before the column existed
            try:
                minutes = float(r["time_s"]) / 60 if r.get("time_s") not in (None, "") else float(r["training_min"])
                rows.append({"iteration": int(float(r["iteration"])), "minutes": minutes,
                             "agent_steps": int(float(r["agent_steps"])), "success": float(r[metric])})
            except (KeyError, ValueError) as err:
                raise ValueError(f"{path}: a row lacks iteration, time_s/training_min, agent_steps or "
                                 f"{metric} ({err})") from None
    if not rows and not allow_empty:
        raise ValueError(f"{path}: no validation rows")
    return sorted(rows, key=lambda r: r["iteration"])


def training_at(run, iterations) -> list[str]:
    """One cell per iteration: 'success %, L level, R return' from the run's progress.csv (the last row
    with that iteration, so a resumed run's replayed rows count once), '-' where the run has none."""
    path = pathlib.Path(run) / "progress.csv"
    if not path.is_file():
        raise ValueError(f"{run}: no progress.csv (a training folder is needed for --training-at)")
    with open(path, newline="") as f:
        rows = {int(float(r["iteration"])): r for r in csv.DictReader(f)}
    cells = []
    for it in iterations:
        r = rows.get(it)
        if r is None:
            cells.append("-")
            continue
        level = f", L {float(r['level_mean']):.1f}" if r.get("level_mean") not in (None, "") else ""
        cells.append(f"{100 * float(r['success_rate']):.0f} %{level}, R {float(r['return_mean']):.0f}")
    return cells


def curve_stats(rows: list[dict], threshold: float) -> dict:
    """Last, best, first time at >= threshold, held-after-first, lowest-after-first of one curve."""
    first = next((k for k, r in enumerate(rows) if r["success"] >= threshold), None)
    out = {"last": rows[-1]["success"], "best": max(r["success"] for r in rows),
           "last_iteration": rows[-1]["iteration"], "last_agent_steps": rows[-1]["agent_steps"],
           "first_minutes": None, "first_agent_steps": None, "held": False, "low_after_first": None,
           "first_is_last": False}
    if first is not None:
        after = [r["success"] for r in rows[first:]]
        out.update(first_minutes=rows[first]["minutes"], first_agent_steps=rows[first]["agent_steps"],
                   held=min(after) >= threshold, low_after_first=min(after), first_is_last=first == len(rows) - 1)
    return out


def _spread(values, fmt):
    vals = [v for v in values if v is not None]
    if not vals:
        return "never"
    s = f"{fmt % np.min(vals)} / {fmt % np.median(vals)} / {fmt % np.max(vals)}"
    return s + ("" if len(vals) == len(values) else f" ({len(vals)} of {len(values)} seeds)")


def every_minutes(rows: list[dict], minutes: float) -> list[dict]:
    """The snapshots a check every ``minutes`` of training time sees: the first at or after each
    multiple of ``minutes`` (a gap longer than that yields one snapshot, not several), and the last."""
    if not minutes > 0:
        raise ValueError(f"--every-minutes must be > 0, got {minutes}")
    kept, last_bin = [], 0
    for r in rows:
        b = int(r["minutes"] // minutes)
        if b > last_bin:
            kept.append(r)
            last_bin = b
    if rows and (not kept or kept[-1] is not rows[-1]):
        kept.append(rows[-1])
    return kept


def _at_last(stats) -> str:
    """' (k only at the last snapshot)': runs whose first snapshot at the threshold is their last, so
    they count as held with nothing after it to hold."""
    k = sum(s["first_is_last"] for s in stats)
    return f" ({k} only at the last snapshot)" if k else ""


def table(recipes: dict, threshold: float, listing: bool = True) -> list[str]:
    pct = lambda x: None if x is None else 100 * x      # noqa: E731
    recipes = {label: {run: rows for run, rows in runs.items() if rows} for label, runs in recipes.items()}
    recipes = {label: runs for label, runs in recipes.items() if runs}
    L = [f"| recipe | seeds | snapshots per seed | last snapshot: success % (min / median / max) | best % | "
         f"first >= {threshold:.0%}: minutes | agent-steps (M) | held >= {threshold:.0%} after | "
         f"lowest after first % |", "|---|---|---|---|---|---|---|---|---|"]
    for label, runs in recipes.items():
        st = [curve_stats(rows, threshold) for rows in runs.values()]
        L.append(f"| {label} | {len(st)} | {', '.join(str(len(r)) for r in runs.values())} | "
                 f"{_spread([pct(s['last']) for s in st], '%.0f')} | {_spread([pct(s['best']) for s in st], '%.0f')} | "
                 f"{_spread([s['first_minutes'] for s in st], '%.1f')} | "
                 f"{_spread([None if s['first_agent_steps'] is None else s['first_agent_steps'] / 1e6 for s in st], '%.2f')} | "
                 f"{sum(s['held'] for s in st)} of {len(st)}{_at_last(st)} | "
                 f"{_spread([pct(s['low_after_first']) for s in st], '%.0f')} |")
    if not listing:
        return L
    L += ["", "| recipe | run | iteration | agent-steps (M) | minutes | validation success % |", "|---|---|---|---|---|---|"]
    for label, runs in recipes.items():
        for run, rows in runs.items():
            for r in rows:
                L.append(f"| {label} | `{run}` | {r['iteration']} | {r['agent_steps'] / 1e6:.2f} | "
                         f"{r['minutes']:.1f} | {100 * r['success']:.0f} |")
    return L


def plot(recipes: dict, threshold: float, png_path, metric: str = "success_rate") -> str:
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(11, 4.8))
    for k, (label, runs) in enumerate(recipes.items()):
        for j, rows in enumerate(runs.values()):
            ax.plot([r["agent_steps"] / 1e6 for r in rows], [100 * r["success"] for r in rows], "o-",
                    color=f"C{k}", alpha=0.8, ms=3, label=label if j == 0 else None)
    ax.axhline(100 * threshold, color="0.5", ls="--", lw=1, label=f"threshold {100 * threshold:.0f} %")
    ax.set_xlabel("agent-steps (millions)")
    ax.set_ylabel(f"validation success (%)\n{METRICS.get(metric, metric)}")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)   # beside, not over
    fig.tight_layout()
    return save_figure(fig, png_path)


def run(args) -> int:
    if not 0 < args.threshold <= 1:
        raise ValueError(f"--threshold must be in (0, 1], got {args.threshold}")
    if args.every_minutes is not None and not args.every_minutes > 0:
        raise ValueError(f"--every-minutes must be > 0, got {args.every_minutes}")
    at = None
    if args.training_at:
        try:
            at = [int(x) for x in args.training_at.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"--training-at: expected iterations like 25,50,200, got {args.training_at!r}") from None
        if not at or min(at) < 1:
            raise ValueError(f"--training-at: expected iterations >= 1, got {args.training_at!r}")
    recipes = {}
    for text in args.recipes:
        label, runs = parse_recipe(text)
        recipes[label] = {r: read_curve(r, allow_empty=at is not None, metric=args.metric) for r in runs}
    if not any(rows for runs in recipes.values() for rows in runs.values()):
        raise ValueError("no run has validation rows")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    png = out.with_suffix(".png")
    plot(recipes, args.threshold, png, args.metric)
    L = [f"Validation success ({METRICS[args.metric]}, column `{args.metric}`) of each recipe's runs "
         f"(plot: `{png.name}`); "
         f"written by `multientity compare-runs`.", ""] + table(recipes, args.threshold) + [""]
    if args.every_minutes is not None:
        thinned = {label: {run: every_minutes(rows, args.every_minutes) for run, rows in runs.items()}
                   for label, runs in recipes.items()}
        L += [f"The same runs judged on the snapshots a check every {args.every_minutes:g} minutes of training "
              f"would see (the first snapshot at or after each multiple of {args.every_minutes:g} minutes, and "
              "the last; `--every-minutes`):", ""] + table(thinned, args.threshold, listing=False) + [""]
    if at:
        L += ["Training statistics (success over the statistics window, curriculum level L, team return R) "
              "at iterations " + ", ".join(map(str, at)) + ":", "",
              "| recipe | run | " + " | ".join(f"it {i}" for i in at) + " |", "|---|---|" + "---|" * len(at)]
        L += [f"| {label} | `{run}` | " + " | ".join(training_at(run, at)) + " |"
              for label, runs in recipes.items() for run in runs]
        L.append("")
    write_text_atomic(out, "\n".join(L))
    print("\n".join(L[2:L.index("", 2)]))
    print(f"outputs in {out.parent}/ ({out.name}, {png.name})")
    return 0
