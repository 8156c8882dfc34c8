"""``multientity reproduce navigation|packing|soccer``: a report from the shipped
checkpoints, beside the paper's numbers. Each report has its own options
(``multientity reproduce packing --help``); packing's lives in
``multientity/cmd_reproduce_packing.py``, soccer's in ``multientity/cmd_reproduce_soccer.py``.

    multientity reproduce navigation                   # runs/reproduce_navigation/navigation.md (+ navigation/)
    multientity reproduce navigation --episodes 20     # a quick look
    multientity reproduce navigation --update-reports  # regenerate the shipped reports/navigation.md

It evaluates, on the same seeded episodes (episode k = ``reset(seed + k)``):
- the cross-corridor test (4 robots in one corner, goals in the other three)
  for the GEE policy, the concatenation policy and the scripted greedy
  baseline (straight-line and privileged grid-path versions): success with a
  Wilson 95 % interval and completion time;
- the GEE policy zero-shot with 6 and 8 robots and with 6 and 8 goals (it was
  trained on at most 4 of each);
- one GIF each of the dead-end and blocked-waypoint maps;
and reads the training logs shipped beside the checkpoints for the time to
train. Hand-written observations of the GIFs, if present in
``reports/navigation_observations.md``, are included verbatim.
"""

from __future__ import annotations

import csv
import json
import pathlib
import time

import numpy as np

from gee.checkpoint import write_json_atomic, write_text_atomic
from multientity.cli import checkout_relative, report_folder
from multientity.evaluation import (DEMO_GOALS, fits_demo_setting, make_agent, run_episodes, run_episodes_batched, summarize,
                                    wilson_interval)
from rl import load_policy

HELP = "regenerate a report (navigation, packing, soccer) from the shipped checkpoints, beside the paper's numbers"
ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER_NAV = {"gee": (0.967, 20.3), "concat": (0.864, 22.7)}


def add_arguments(parser):
    from multientity import cmd_reproduce_packing
    reports = parser.add_subparsers(dest="what", metavar="REPORT", required=True)
    nav_help = ("the navigation report: GEE vs concatenation vs the greedy baseline on the cross-corridor test, "
                "zero-shot scaling, dead-end and blocked-waypoint GIFs")
    nav = reports.add_parser("navigation", help=nav_help, description=nav_help)
    _navigation_arguments(nav)
    pack = reports.add_parser("packing", help=cmd_reproduce_packing.HELP, description=cmd_reproduce_packing.HELP)
    cmd_reproduce_packing.add_arguments(pack)
    from multientity import cmd_reproduce_soccer
    soc = reports.add_parser("soccer", help=cmd_reproduce_soccer.HELP, description=cmd_reproduce_soccer.HELP)
    cmd_reproduce_soccer.add_arguments(soc)


def _navigation_arguments(parser):
    parser.add_argument("--episodes", type=int, default=200, help="episodes per cross-corridor evaluation")
    parser.add_argument("--zero-shot-episodes", type=int, default=100, help="episodes per zero-shot setting")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--gee", default=str(ROOT / "checkpoints" / "navigation_gee.npz"))
    parser.add_argument("--concat", default=str(ROOT / "checkpoints" / "navigation_concat.npz"))
    parser.add_argument("--logs", default=str(ROOT / "reports" / "navigation"),
                        help="folder with <encoder>_progress.csv training logs")
    parser.add_argument("--gee-run", default=None,
                        help="the training run --gee is the final checkpoint of (e.g. "
                             "reports/navigation/seed_runs_stage2/gee_s0): its progress.csv, validation.csv and run.json "
                             "stand in for <logs>/gee_*, and in the seed spread --gee stands in for its policy.npz; "
                             "default none: the logs in <logs>/gee_* (the layout of the first shipped policy, "
                             "a best-validation snapshot)")
    parser.add_argument("--concat-run", default=None,
                        help="the training run --concat is the final checkpoint of, as --gee-run for --gee "
                             "(default none: the logs in <logs>/concat_*)")
    parser.add_argument("--seed-runs", default=str(ROOT / "reports" / "navigation" / "seed_runs_stage2"),
                        help="folder of training runs <encoder>_s<seed>/, each with its final policy.npz, for the "
                             "seed spread ('' skips it)")
    parser.add_argument("--concat-seed-runs", default=None,
                        help="the concatenation runs' folder, when it is not --seed-runs (the shipped report: the "
                             "GEE recipe's seeds in reports/navigation/seed_runs_capped, concatenation's in "
                             "reports/navigation/seed_runs_stage2)")
    parser.add_argument("--out", default=None,
                        help="report folder (default runs/reproduce_navigation; the shipped reports: --update-reports)")
    parser.add_argument("--update-reports", action="store_true",
                        help=f"write into this checkout's reports/ folder ({ROOT / 'reports'}), replacing the "
                             "committed report")


def _pct(s):
    lo, hi = s["success_ci95"]
    return f"{100 * s['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _ct(s):
    if s["completion_time_mean_s"] is None:
        return "n/a"
    return f"{s['completion_time_mean_s']:.1f} ± {s['completion_time_std_s']:.1f}"


def _goals(result):
    """Mean fraction of goals reached per episode, with a normal 95 % interval of the mean."""
    f = np.array([r["goals_reached"] / r["n_goals"] for r in result["episodes"]])
    half = 1.96 * f.std(ddof=1) / np.sqrt(len(f)) if len(f) > 1 else float("nan")
    return f"{100 * f.mean():.1f} % ± {100 * half:.1f}"


def _training_row(path: pathlib.Path):
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    last = rows[-1]
    t = float(last["time_s"])
    steps = int(float(last["agent_steps"]))
    # only once the statistics window is full (100 episodes): early rows average one or two episodes
    first90 = next((r for r in rows if float(r["episodes"]) >= 100 and float(r["success_rate"]) >= 0.9), None)
    return {"iterations": int(float(last["iteration"])), "time_min": t / 60, "agent_steps": steps,
            "agent_steps_per_s": steps / t if t > 0 else float("nan"),
            "final_train_success": float(last["success_rate"]),
            "first_90_train_min": float(first90["time_s"]) / 60 if first90 else None}


def _log(args, name: str, kind: str) -> pathlib.Path:
    """Where the ``kind`` ("progress", "validation", "run", "test_curve") log of encoder ``name`` is:
    in the shipped run's folder (``--gee-run``, when it holds a run.json) or ``<logs>/<name>_<kind>``."""
    run = getattr(args, f"{name}_run", None)
    if run and (pathlib.Path(run) / "run.json").is_file():
        return pathlib.Path(run) / ("run.json" if kind == "run" else f"{kind}.csv")
    return pathlib.Path(args.logs) / (f"{name}_run.json" if kind == "run" else f"{name}_{kind}.csv")


def _num(text: str, fmt: str) -> str:
    """A CSV number formatted, or '—' for an empty cell (e.g. the baseline has no training time)."""
    return fmt % float(text) if text not in ("", None) else "—"


def _eval_rows(path: pathlib.Path):
    """Rows of a ``multientity eval ... --csv`` file, or None when absent."""
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _shaping(agent_path: str = None, opts: dict = None) -> str:
    """The progress-shaping options a navigation checkpoint (or its env options) was trained with, as text."""
    if opts is None:
        opts = load_policy(agent_path).spec.get("extra", {}).get("env_options", {})
    if not isinstance(opts, dict) or not opts:
        return "—"
    return (f"shaping_metric={opts.get('shaping_metric', 'euclidean')}, "
            f"shaping_target={opts.get('shaping_target', 'goals')}")


def run(args) -> int:
    if args.what == "packing":
        from multientity import cmd_reproduce_packing
        return cmd_reproduce_packing.run(args)
    if args.what == "soccer":
        from multientity import cmd_reproduce_soccer
        return cmd_reproduce_soccer.run(args)
    t_start = time.perf_counter()
    out = pathlib.Path(report_folder(args, "runs/reproduce_navigation", ROOT / "reports"))
    media = out / "navigation"
    media.mkdir(parents=True, exist_ok=True)
    for name in ("gee", "concat"):
        if not pathlib.Path(getattr(args, name)).is_file():
            raise ValueError(f"no {name} checkpoint at {getattr(args, name)}; train one with "
                             f"`multientity train navigation --encoder {name}` and copy its policy.npz there")
    results = {}

    def evaluate(key, agent, terrain, R, G, episodes, **kw):
        env, ag, label = make_agent(agent, dict(n_robots=R, n_goals=G, terrain=terrain, record=False, **kw))
        res = run_episodes(env, ag, episodes, args.seed, progress=f"{key} ({label})")
        results[key] = {"agent": agent, "terrain": terrain, "robots": R, "goals": G, "summary": summarize(res),
                        "episodes": res}
        return results[key]["summary"]

    print("cross-corridor test: 4 robots, 3 goals")
    cc = {name: evaluate(f"cross_corridor/{name}", agent, "cross_corridor", 4, 3, args.episodes)
          for name, agent in (("gee", args.gee), ("concat", args.concat), ("greedy", "greedy"),
                              ("greedy-grid", "greedy-grid"))}
    print("zero-shot scaling of the GEE policy")
    zs = {}
    for terrain in ("open", "cross_corridor"):
        base_goals = 4 if terrain == "open" else 3
        for R, G in ((4, base_goals), (6, base_goals), (8, base_goals), (4, 6), (4, 8)):
            if terrain == "cross_corridor" and G != base_goals:
                continue          # the test map has exactly three goal corners
            zs[(terrain, R, G)] = evaluate(f"zero_shot/{terrain}/{R}r{G}g", args.gee, terrain, R, G,
                                           args.zero_shot_episodes)
    print("dead-end and blocked-waypoint maps")
    gifs = {}
    for terrain, R, G in (("dead_end", 2, 1), ("blocked_waypoints", 2, 4)):
        for name, agent in (("gee", args.gee), ("greedy", "greedy")):
            env, ag, label = make_agent(agent, dict(n_robots=R, n_goals=G, terrain=terrain, record=True))
            path = media / f"{terrain}_{name}.gif"
            res = run_episodes(env, ag, 1, args.seed, gif_path=path)
            gifs[(terrain, name)] = (path, res[0])

    spread = _seed_spread(args)
    write_json_atomic(media / "results.json",
                      dict({k: {kk: vv for kk, vv in v.items() if kk != "episodes"} for k, v in results.items()},
                           seed_spread=spread), indent=1)
    L = (_cross_corridor_section(args, cc, results) + _seed_spread_section(args, spread)
         + _zero_shot_section(args, zs, results)
         + _gif_section(gifs, out) + _training_section(args) + _curve_sections(args) + _ablation_section(args)
         + ["", f"_Report generated in {time.perf_counter() - t_start:.0f} s._", ""])
    write_text_atomic(out / "navigation.md", "\n".join(L))
    print("\n".join(L[: 12 + len(cc)]))
    print(f"outputs in {out}/ (navigation.md, navigation/)")
    return 0


NAMES = {"gee": "GEE policy", "concat": "concatenation policy", "greedy": "greedy baseline (straight lines)",
         "greedy-grid": "greedy baseline (privileged grid paths)"}


def _cross_corridor_section(args, cc, results):
    L = ["# Navigation (MRMG): GEE vs concatenation, zero-shot scaling", "",
         "Written by `multientity reproduce navigation --update-reports` from `checkpoints/navigation_gee.npz` and "
         "`checkpoints/navigation_concat.npz`; rerun it to regenerate every number here. "
         f"Episode k of every evaluation is `reset(seed={args.seed} + k)`, so all agents face the same episodes. "
         "Success intervals are Wilson 95 %; completion time is the mean ± std over successful episodes.", "",
         f"## Cross-corridor test ({args.episodes} episodes, 4 robots in one corner, goals in the other three)", "",
         "| agent | success (95 % CI) | completion time (s) | goals reached (mean ± 95 %) | paper success | "
         "paper time (s) |",
         "|---|---|---|---|---|---|"]
    for name, s in cc.items():
        paper = PAPER_NAV.get(name)
        L.append(f"| {NAMES[name]} | {_pct(s)} | {_ct(s)} | {_goals(results[f'cross_corridor/{name}'])} | "
                 f"{'%.1f %%' % (100 * paper[0]) if paper else '—'} | {paper[1] if paper else '—'} |")
    g, c = cc["gee"]["success_ci95"], cc["concat"]["success_ci95"]
    if g[0] > c[1]:
        verdict = "The GEE policy beats the concatenation policy with non-overlapping 95 % intervals."
    elif c[0] > g[1]:
        verdict = "The concatenation policy beats the GEE policy with non-overlapping 95 % intervals."
    else:
        verdict = "The 95 % success intervals of GEE and concatenation overlap: success does not separate them."
    return L + ["", verdict, "",
                "The cross-corridor map is this project's 2D reading of the paper's test map (four 14 m corner "
                "rooms around a cross-shaped corridor, one 2.5 m door per inner wall; `sim/terrains.py`), so the "
                "paper's numbers are context, not a like-for-like target."]


# The seed spread: each run's final checkpoint in the cross-corridor test and in the demo's setting
# (3 robots, 5 goals, open terrain; seeds 0 + k as `multientity demo --episodes 100`).
SPREAD_SETTINGS = (("cross-corridor test", "cross_corridor", 4, 3, None), ("demo setting", "open", 3, DEMO_GOALS, 0))


def _seed_run_folders(args) -> dict:
    """{encoder: folder of its seed runs, or None}: --seed-runs, concatenation's --concat-seed-runs if given."""
    concat = getattr(args, "concat_seed_runs", None)
    return {"gee": args.seed_runs or None, "concat": (concat if concat is not None else args.seed_runs) or None}


def _seed_runs(args):
    """{encoder: [(run folder, policy.npz)]} under --seed-runs (<encoder>_s<seed>/policy.npz; concatenation's
    under --concat-seed-runs if given), sorted; the folder of --gee-run (--concat-run) may hold no
    policy.npz: the shipped --gee (--concat) checkpoint is its final one."""
    runs = {}
    for name, folder in _seed_run_folders(args).items():
        root = pathlib.Path(folder) if folder else None
        if root is None or not root.is_dir():
            continue
        shipped = getattr(args, f"{name}_run", None)
        found = []
        for d in sorted(p for p in root.glob(f"{name}_s*") if p.is_dir()):
            if (d / "policy.npz").is_file():
                found.append((d.name, d / "policy.npz"))
            elif shipped and d.resolve() == pathlib.Path(shipped).resolve():
                found.append((d.name, pathlib.Path(getattr(args, name))))       # the shipped checkpoint is its final
        if found:
            runs[name] = found
    return runs


def _seed_spread(args):
    """{encoder: {run: {setting: summary}}}: every seed run's final policy, Beta-mean actions, batched."""
    out = {}
    for name, runs in _seed_runs(args).items():
        for run_name, path in runs:
            policy = load_policy(path)
            opts = {k: v for k, v in policy.spec.get("extra", {}).get("env_options", {}).items()
                    if k not in ("n_robots", "n_goals", "terrain", "curriculum_replay")}
            for label, terrain, R, G, first in SPREAD_SETTINGS:
                if G == DEMO_GOALS and not fits_demo_setting(policy):
                    continue                      # a concatenation policy takes at most max_entities goals
                n, seed = (args.episodes, args.seed) if first is None else (args.zero_shot_episodes, first)
                print(f"seed spread: {run_name}, {label} ({n} episodes)", flush=True)
                res = run_episodes_batched(dict(opts, n_robots=R, n_goals=G, terrain=terrain, shaping=False,
                                                record=False), policy, n, seed)
                out.setdefault(name, {}).setdefault(run_name, {})[label] = {
                    "episodes": n, "seed": seed, "iteration": policy.spec.get("iteration"), **summarize(res)}
    return out


def _seed_spread_section(args, spread):
    if not spread:
        return []
    folders = {name: checkout_relative(f) for name, f in _seed_run_folders(args).items() if name in spread}
    where = (f"`{next(iter(folders.values()))}`" if len(set(folders.values())) == 1 else
             " and ".join(f"`{f}` ({NAMES[name].removesuffix(' policy')})" for name, f in folders.items()))
    L = ["", "## Seed spread: every run's final checkpoint", "",
         f"Each training run in {where} (a folder per seed, its final "
         "`policy.npz`: no snapshot chosen; the folder's README says which recipe), "
         "Beta-mean actions. The cross-corridor column uses the test episodes above; the demo "
         f"setting is 3 robots and 5 goals on open terrain, episodes 0 + k as `multientity demo --episodes "
         f"{args.zero_shot_episodes}`. Episodes of one setting are stepped together "
         "(`run_episodes_batched`), so a figure can differ from a one-at-a-time evaluation: BLAS rounds "
         "batched rows differently, some trajectories part, and a policy far from 0 and 100 % can gain or "
         "lose a few episodes (the same seed's row against the test above). A concatenation policy built "
         "for 4 entities cannot take the demo's 5 goals (—).", "",
         "| encoder | run | iteration | " + " | ".join(f"{label} success (95 % CI) | completion (s)"
                                                        for label, *_ in SPREAD_SETTINGS) + " |",
         "|---|---|---|" + "---|---|" * len(SPREAD_SETTINGS)]
    for name, runs in spread.items():
        for run_name, by_setting in runs.items():
            it = next(iter(by_setting.values()))["iteration"]
            L.append(f"| {name} | {run_name} | {it} | " + " | ".join(
                f"{_pct(by_setting[label])} | {_ct(by_setting[label])}" if label in by_setting else "— | —"
                for label, *_ in SPREAD_SETTINGS) + " |")
    L += ["", "| encoder | setting | runs | success min / median / max |", "|---|---|---|---|"]
    for name, runs in spread.items():
        for label, *_ in SPREAD_SETTINGS:
            xs = [by[label]["success_rate"] for by in runs.values() if label in by]
            if not xs:
                continue
            L.append(f"| {name} | {label} | {len(xs)} | {100 * min(xs):.1f} / {100 * float(np.median(xs)):.1f} / "
                     f"{100 * max(xs):.1f} % |")
    return L


def _zero_shot_section(args, zs, results):
    L = ["", f"## Zero-shot scaling of the GEE policy (trained on 1–4 robots, 1–4 goals; {args.zero_shot_episodes} "
         "episodes each)", "",
         "| terrain | robots | goals | success (95 % CI) | completion time (s) | goals reached (mean ± 95 %) |",
         "|---|---|---|---|---|---|"]
    for (terrain, R, G), s in zs.items():
        L.append(f"| {terrain} | {R} | {G} | {_pct(s)} | {_ct(s)} | "
                 f"{_goals(results[f'zero_shot/{terrain}/{R}r{G}g'])} |")
    return L


def _gif_section(gifs, out):
    L = ["", "## Dead end and blocked waypoints", ""]
    for (terrain, name), (path, r) in gifs.items():
        status = (f"success in {r['completion_time_s']:.1f} s" if r["success"]
                  else f"{r['goals_reached']}/{r['n_goals']} goals in 45 s")
        L.append(f"- `{terrain}`, {NAMES.get(name, name)}: {status} — "
                 f"![{terrain} {name}](navigation/{path.name})")
    obs_file = out / "navigation_observations.md"
    if obs_file.is_file():
        L += ["", obs_file.read_text().strip()]
    return L


def _training_section(args):
    train = {name: _training_row(_log(args, name, "progress")) for name in ("gee", "concat")}
    L = ["", "## Time to train", "",
         "| policy | iterations | wall time (min) | agent-steps | agent-steps/s | training success at the end "
         "(last 100 episodes, curriculum) | first time ≥ 90 % in training (min) |", "|---|---|---|---|---|---|---|"]
    for name, tr in train.items():
        if tr is None:
            L.append(f"| {name} | (no log at {_log(args, name, 'progress')}) | | | | | |")
            continue
        first = "%.1f" % tr["first_90_train_min"] if tr["first_90_train_min"] is not None else "never"
        L.append(f"| {name} | {tr['iterations']} | {tr['time_min']:.1f} | {tr['agent_steps']:,} | "
                 f"{tr['agent_steps_per_s']:.0f} | {100 * tr['final_train_success']:.1f} % | {first} |")
    where = {name: _log(args, name, "run") for name in ("gee", "concat")}
    for name, p in where.items():         # a two-stage run (multientity/two_stage.py): its row covers both
        stages = json.loads(p.read_text()).get("stages") if p.is_file() else None
        if stages:
            changed = ", ".join(f"{k} {v}" for k, v in stages[1].get("changed", {}).items()) or "nothing changed"
            L += ["", f"The {name} run has two stages in one command (`--stage2-iterations`): "
                  f"{stages[0]['iterations']} iterations, then {stages[1]['iterations']} more from that "
                  f"stage's final policy with {changed}; its row covers both."]
    for name, p in where.items():         # a run that continued another policy: its row covers only itself
        init = json.loads(p.read_text()).get("settings", {}).get("init_policy") if p.is_file() else None
        if init:
            L += ["", f"The {name} run started from the parameters of `{init}` (`--init-policy`, as that path "
                  "was when the run started), so its row covers this run only, not the training of that "
                  "policy; the run's folder says where that training is."]
    return L + ["", "Training commands and settings: " + "; ".join(
                f"{name} `{checkout_relative(p)}` (learning curves beside it)" for name, p in where.items())
                + ". Reward shaping of the shipped policies: "
                f"GEE {_shaping(args.gee)}; concatenation {_shaping(args.concat)} (`sim/navigation.py`)."]


CURVE_SECTIONS = (
    ("validation", "### Choosing the shipped checkpoints: validation episodes",
     "Checkpoints copied from the long runs (`long_run_<encoder>_*`) every 5 minutes, each evaluated on "
     "50 cross-corridor episodes with seeds 5000 + k (`multientity eval <checkpoints> --terrain "
     "cross_corridor --episodes 50 --seed 5000 --csv reports/navigation/<encoder>_validation.csv`). "
     "Each policy listed here ships the checkpoint with the highest validation success (ties: more goals "
     "reached); the test episodes above (seeds 1000 + k) play no part in the choice. Training is "
     "deterministic, so the checkpoint at iteration k is what `multientity train ... --iterations k` "
     "gives."),
    ("test_curve", "### The same checkpoints on the test episodes",
     "For the record, not for choosing: the checkpoints above on the first 50 test episodes "
     "(seeds 1000 + k; `--seed 1000 --csv reports/navigation/<encoder>_test_curve.csv`)."))


TRAINING_VALIDATION = (
    "### Validation during training",
    "Every {every} iterations the run saved a snapshot and scored it on {n} cross-corridor episodes "
    "(seeds {seed} + k) with Beta-mean actions and with sampled ones, and (newer runs) on {n} episodes of the "
    "demo's setting with the same seeds ({seed} + k, not the 0 + k of `multientity demo`) "
    "(`validation.csv` of `multientity train navigation --validate-every N`). {choice}")


def _training_validation(path: pathlib.Path):
    """Rows of a trainer's validation.csv (columns iteration, agent_steps, time_s, success_rate, ...) or None."""
    rows = _eval_rows(path)
    return rows if rows and "time_s" in rows[0] else None


def _training_validation_section(args, name, rows):
    settings = {}
    run_json = _log(args, name, "run")
    if run_json.is_file():
        settings = json.loads(run_json.read_text()).get("settings", {})
    n = int(settings.get("validate_episodes") or 50)
    every, vseed = settings.get("validate_every") or "N", settings.get("validate_seed", 5000)

    def cell(r, key):
        if r.get(key) in ("", None):          # a column the run did not have yet
            return "—"
        p = float(r[key])
        lo, hi = wilson_interval(round(p * n), n)
        return f"{100 * p:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    shipped = load_policy(getattr(args, name)).spec.get("iteration")
    progress = _eval_rows(_log(args, name, "progress"))
    last = int(float(progress[-1]["iteration"])) if progress else None
    if progress and progress[-1].get("stage"):      # a two-stage run: the policy counts its last stage's iterations
        stage = [r for r in progress if r["stage"] == progress[-1]["stage"]]
        last = last - int(float(stage[0]["iteration"])) + 1
    final = shipped is not None and last is not None and int(shipped) == last
    choice = ("The shipped checkpoint is the run's final one: the validation plays no part in choosing it."
              if final else "The shipped checkpoint is not this run's final one (see the check below).")
    L = ["", f"{TRAINING_VALIDATION[0]} ({name})", "",
         TRAINING_VALIDATION[1].format(every=every, n=n, seed=vseed, choice=choice), "",
         "| iteration | training time (min) | agent-steps | cross-corridor, Beta mean | cross-corridor, sampled | "
         "demo setting, Beta mean |", "|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['iteration']} | {float(r['time_s']) / 60:.1f} | {int(float(r['agent_steps'])):,} | "
                 f"{cell(r, 'success_rate')} | {cell(r, 'success_rate_sampled')} | {cell(r, 'demo_success_rate')} |")
    L += ["", f"Check: {name} ships iteration {shipped}; its training log ends at iteration {last}"
          + ("" if final else " (differs!)") + "."]
    return L


def _curve_sections(args):
    L = []
    for name in ("gee", "concat"):
        rows = _training_validation(_log(args, name, "validation"))
        if rows:
            L += _training_validation_section(args, name, rows)
    for suffix, title, text in CURVE_SECTIONS:
        curve_rows = {name: _eval_rows(_log(args, name, suffix)) for name in ("gee", "concat")}
        curve_rows = {k: (None if v and "time_s" in v[0] else v) for k, v in curve_rows.items()}
        if not any(curve_rows.values()):
            continue
        L += ["", title, "", text, "",
              "| policy | iteration | training time (min) | agent-steps | episodes | success (95 % CI) | "
              "completion time (s) | goals reached |", "|---|---|---|---|---|---|---|---|"]
        for name, rows in curve_rows.items():
            for r in rows or []:
                ct = "%.1f" % float(r["completion_time_mean_s"]) if r["completion_time_mean_s"] else "n/a"
                L.append(f"| {name} | {r['iteration']} | {_num(r['training_min'], '%.1f')} | "
                         f"{_num(r['agent_steps'], '%d')} | {r['episodes']} | "
                         f"{100 * float(r['success_rate']):.1f} % [{100 * float(r['ci95_low']):.1f}, "
                         f"{100 * float(r['ci95_high']):.1f}] | {ct} | "
                         f"{100 * float(r['goals_reached_fraction']):.1f} % |")
        if suffix == "validation":
            L += ["", "Check: " + "; ".join(_best_vs_shipped(args, curve_rows)) + "."]
    return L


def _best_vs_shipped(args, curve_rows):
    notes = []
    for name, rows in curve_rows.items():
        if not rows:
            continue
        best = max(rows, key=lambda r: (float(r["success_rate"]), float(r["goals_reached_fraction"]),
                                        -float(r["iteration"] or 0)))
        shipped = load_policy(getattr(args, name)).spec.get("iteration")
        notes.append(f"{name}: best validation at iteration {best['iteration']}, shipped iteration "
                     f"{shipped}" + ("" if str(shipped) == best["iteration"] else " (differs!)"))
    return notes


def _ablation_section(args):
    ablation = _eval_rows(pathlib.Path(args.logs) / "shaping_ablation.csv")
    if not ablation:
        return []
    L = ["", "### Which progress shaping (GEE, equal iterations)", "",
         "The commands are in `reports/navigation/shaping_ablation.md`; each row is one of their "
         "checkpoints on the cross-corridor test.", "",
         "| shaping | iteration | training time (min) | episodes | success (95 % CI) | goals reached |",
         "|---|---|---|---|---|---|"]
    for r in ablation:
        L.append(f"| {_shaping(opts=json.loads(r['train_env_options']))} | "
                 f"{r['iteration']} | {_num(r['training_min'], '%.1f')} | {r['episodes']} | "
                 f"{100 * float(r['success_rate']):.1f} % [{100 * float(r['ci95_low']):.1f}, "
                 f"{100 * float(r['ci95_high']):.1f}] | {100 * float(r['goals_reached_fraction']):.1f} % |")
    return L
