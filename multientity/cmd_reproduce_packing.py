"""``multientity reproduce packing``: the packing report (paper § "Box packing", Fig.
"number_impact_packing", Fig. "saliency") from a packing checkpoint.

    multientity reproduce packing                     # runs/reproduce_packing/packing.md (+ packing/)
    multientity reproduce packing --robots 1-3 --boxes 1-3 --episodes 5 --test-episodes 20   # a quick look
    multientity reproduce packing --update-reports    # regenerate the shipped reports/packing.md

With ``--checkpoint`` (default ``checkpoints/packing_gee.npz``), deterministic actions (the Beta
mean), the full spawn range (robots 2-10 m, boxes 1.5-10 m from the site) and episode k of every
evaluation ``reset(seed=--seed + k)`` (so every cell, the test and the searches start from the
same seeds), it runs
- the grid: ``--robots`` x ``--boxes`` (1-10 each) with a ``--time-limit`` of 20 s, ``--episodes``
  (20) per cell, the episodes of a cell stepped together in one batch: success and completion-time
  heat maps, tables, and the paper's claims checked one by one (``multientity/packing_report.py``);
- the test: 4 robots x 4 boxes with ``--test-time-limit`` 45 s over ``--test-episodes`` (200):
  success with a Wilson 95 % interval and the completion time;
- two searches over ``--search-episodes`` (50) episodes at the grid's time limit, for a GIF each:
  one robot pushing one box with its side, two robots squeezing one box (both touching it at once
  for >= 1 s); how often each happens;
- saliency (``multientity/packing_saliency.py``) over ``--saliency-episodes`` (20) test episodes:
  the paper's observations as numbers, pooled, and a figure of one of them (the first with a join
  and a last-box phase, else the first), re-run alone so that ``multientity saliency`` redraws it.
Nothing is written before every option and the checkpoint have been checked.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import time

import numpy as np

from gee.checkpoint import write_json_atomic, write_text_atomic
from multientity.cli import report_folder
from multientity.packing_eval import (DEFAULT_CHECKPOINT, ROOT, ContactLog, load_packing_policy, longest_run,
                                      packing_env_kwargs, run_packing_batched)
from multientity import packing_report, packing_saliency

HELP = "the packing report: the robots x boxes grid, the 4 x 4 test, side-push and squeeze GIFs, saliency"
SQUEEZE_MIN = 10          # decisions (1 s) of two robots touching one box at once


def _trained_max_robots(policy):
    """The largest robot count the policy was trained with (its env options), or None if unknown."""
    n = policy.spec.get("extra", {}).get("env_options", {}).get("n_robots")
    return int(max(n)) if isinstance(n, (list, tuple)) else (int(n) if n is not None else None)


def parse_counts(text: str, option: str) -> list[int]:
    """'3' -> [3], '1-10' -> [1, ..., 10], within 1..10; ValueError naming the option otherwise."""
    try:
        a, b = (int(x) for x in text.split("-", 1)) if "-" in text else (int(text), int(text))
    except ValueError:
        raise ValueError(f"{option} must be N or MIN-MAX (integers), got {text!r}") from None
    if not 1 <= a <= b <= 10:
        raise ValueError(f"{option} must lie in 1..10 with MIN <= MAX, got {text!r}")
    return list(range(a, b + 1))


def add_arguments(parser):
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="packing policy (default %(default)s)")
    parser.add_argument("--episodes", type=int, default=20, help="seeded episodes per grid cell (default 20)")
    parser.add_argument("--robots", default="1-10", help="robot counts of the grid: N or MIN-MAX (default 1-10)")
    parser.add_argument("--boxes", default="1-10", help="box counts of the grid: N or MIN-MAX (default 1-10)")
    parser.add_argument("--time-limit", type=float, default=20.0, help="grid and search episodes (s, default 20)")
    parser.add_argument("--test-episodes", type=int, default=200, help="4 robots x 4 boxes test episodes (default 200)")
    parser.add_argument("--test-time-limit", type=float, default=45.0,
                        help="test and saliency episodes (s, default 45)")
    parser.add_argument("--search-episodes", type=int, default=50,
                        help="episodes searched for each GIF (1 robot x 1 box, 2 robots x 1 box; default 50)")
    parser.add_argument("--saliency-episodes", type=int, default=20, help="4 x 4 episodes with saliency (default 20)")
    parser.add_argument("--seed", type=int, default=1000, help="episode k of every evaluation: reset(seed + k)")
    parser.add_argument("--no-gifs", action="store_true", help="search, but do not render the GIFs")
    parser.add_argument("--out", default=None,
                        help="report folder (default runs/reproduce_packing; the shipped reports: --update-reports)")
    parser.add_argument("--update-reports", action="store_true",
                        help=f"write into this checkout's reports/ folder ({ROOT / 'reports'}), replacing the "
                             "committed packing report")


def _check(args):
    """Every option and the checkpoint, before any long work -> (policy, robots, boxes)."""
    for name in ("episodes", "test_episodes", "search_episodes", "saliency_episodes"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    for name in ("time_limit", "test_time_limit"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name.replace('_', '-')} must be > 0 (s), got {getattr(args, name)}")
    robots, boxes = parse_counts(args.robots, "--robots"), parse_counts(args.boxes, "--boxes")
    policy = load_packing_policy(args.checkpoint)
    packing_env_kwargs(policy, 4, 4, args.test_time_limit)          # the layout check
    return policy, robots, boxes


def run(args) -> int:
    t_start = time.perf_counter()
    policy, robots, boxes = _check(args)
    out = pathlib.Path(report_folder(args, "runs/reproduce_packing", ROOT / "reports"))
    media = out / "packing"
    kw = lambda R, B, T: packing_env_kwargs(policy, R, B, T)          # noqa: E731
    timings = {}

    print(f"grid: {len(robots)} x {len(boxes)} cells, {args.episodes} episodes each, {args.time_limit:g} s")
    grid, t0 = {}, time.perf_counter()
    cost = {(R, B): R + 1 for R in robots for B in boxes}          # ~ time per cell, for the ETA
    done = 0
    for B in boxes:
        for R in robots:
            res, _ = run_packing_batched(kw(R, B, args.time_limit), policy, args.episodes, args.seed)
            grid[(R, B)] = packing_report.summarize_cell(res)
            done += cost[(R, B)]
            el = time.perf_counter() - t0
            print(f"  {R} robots x {B} boxes: success {grid[(R, B)]['success_rate']:.0%}, ETA "
                  f"{el / done * (sum(cost.values()) - done):.0f} s", flush=True)
    timings["grid_s"] = time.perf_counter() - t0

    print(f"test: 4 robots x 4 boxes, {args.test_episodes} episodes, {args.test_time_limit:g} s")
    t0 = time.perf_counter()
    test_res, _ = run_packing_batched(kw(4, 4, args.test_time_limit), policy, args.test_episodes, args.seed,
                                      progress="test")
    test = packing_report.summarize_cell(test_res)
    timings["test_s"] = time.perf_counter() - t0

    media.mkdir(parents=True, exist_ok=True)
    print(f"searching {args.search_episodes} episodes each for the side push and the squeeze")
    t0 = time.perf_counter()
    side = _search_side_push(kw(1, 1, args.time_limit), policy, args, media)
    squeeze = _search_squeeze(kw(2, 1, args.time_limit), policy, args, media)
    timings["search_s"] = time.perf_counter() - t0

    print(f"saliency over {args.saliency_episodes} episodes")
    t0 = time.perf_counter()
    sal = _saliency(kw(4, 4, args.test_time_limit), policy, args, media)
    timings["saliency_s"] = time.perf_counter() - t0

    packing_report.heatmaps(grid, media / "success_heatmap.png", media / "time_heatmap.png", args.time_limit,
                            args.episodes)
    write_json_atomic(media / "results.json", {
        "checkpoint": _checkpoint_info(args.checkpoint, policy), "seed": args.seed, "episodes": args.episodes,
        "time_limit_s": args.time_limit, "grid": [dict(robots=R, boxes=B, **s) for (R, B), s in grid.items()],
        "test": dict(test, robots=4, boxes=4, time_limit_s=args.test_time_limit),
        "side_push": {k: v for k, v in side.items() if k != "path"},
        "squeeze": {k: v for k, v in squeeze.items() if k != "path"},
        "saliency": {"pooled": sal["pooled"], "figure_seed": sal["seed"], "figure_checks": sal["checks"]},
        "timings_s": timings}, indent=1)
    L = (_header(args, policy, robots, boxes) + _grid_section(args, grid) + packing_report.claims(grid, _trained_max_robots(policy))
         + _test_section(args, test) + _gif_section(args, side, squeeze) + _saliency_section(args, sal)
         + _timing_section(timings, time.perf_counter() - t_start))
    write_text_atomic(out / "packing.md", "\n".join(L) + "\n")
    print(f"outputs in {out}/ (packing.md, packing/)")
    return 0


def _checkpoint_info(path, policy):
    p = pathlib.Path(path).resolve()
    digest = hashlib.sha256(p.read_bytes()).hexdigest()[:12]
    try:
        shown = str(p.relative_to(ROOT))
    except ValueError:
        shown = str(p)
    return {"path": shown, "sha256_12": digest, "iteration": policy.spec.get("iteration"),
            "agent_steps": policy.spec.get("agent_steps"),
            "env_options": policy.spec.get("extra", {}).get("env_options", {})}


# ---- the GIF searches ----------------------------------------------------------------------------

def _best(results, flags_of):
    """(episode index, run length, run start) with the longest run of ``flags_of(k)``; successes first."""
    scored = [(bool(r["success"]), *longest_run(flags_of(k)), k) for k, r in enumerate(results)]
    s, n, start, k = max(scored, key=lambda x: (x[1] > 0 and x[0], x[1], -x[3]))
    return k, n, start


def _search_side_push(env_kwargs, policy, args, media):
    log = ContactLog()
    res, envs = run_packing_batched(env_kwargs, policy, args.search_episodes, args.seed, record=True, after=log)
    side = sum(int(log.side_push(k).sum()) for k in range(len(res)))
    front = sum(int(log.front_push(k).sum()) for k in range(len(res)))
    k, n, start = _best(res, log.side_push)
    r, dt = res[k], envs[k].dt
    found = {"episodes": len(res), "successes": sum(x["success"] for x in res), "side_decisions": side,
             "front_decisions": front, "seed": r["seed"], "success": r["success"],
             "completion_time_s": r["completion_time_s"], "longest_side_s": n * dt, "start_s": start * dt,
             "episode_side_s": float(log.side_push(k).sum() * dt),
             "episode_front_s": float(log.front_push(k).sum() * dt),
             "side": log.side_of(k, range(start, start + n)) if n else None, "path": None}
    if n and not args.no_gifs:
        found["path"] = envs[k].render(path=str(media / "side_push.gif"))
    return found


def _search_squeeze(env_kwargs, policy, args, media):
    log = ContactLog()
    res, envs = run_packing_batched(env_kwargs, policy, args.search_episodes, args.seed, record=True, after=log)
    runs = [longest_run(log.squeeze(k))[0] for k in range(len(res))]
    k, n, start = _best(res, log.squeeze)
    r, dt = res[k], envs[k].dt
    with_sq = [x["completion_time_s"] for x, m in zip(res, runs) if m >= SQUEEZE_MIN and x["success"]]
    without = [x["completion_time_s"] for x, m in zip(res, runs) if m < SQUEEZE_MIN and x["success"]]
    found = {"episodes": len(res), "successes": sum(x["success"] for x in res),
             "episodes_with_squeeze": sum(m >= SQUEEZE_MIN for m in runs),
             "episodes_with_any_joint_contact": sum(m > 0 for m in runs),
             "time_with_squeeze_s": float(np.mean(with_sq)) if with_sq else None, "n_with": len(with_sq),
             "time_without_squeeze_s": float(np.mean(without)) if without else None, "n_without": len(without),
             "seed": r["seed"], "success": r["success"], "completion_time_s": r["completion_time_s"],
             "longest_s": n * dt, "start_s": start * dt,
             "opposite_sides": (float(np.mean([log.opposite_sides(k, t) for t in range(start, start + n)]))
                                if n else None), "found": n >= SQUEEZE_MIN, "path": None}
    if n >= SQUEEZE_MIN and not args.no_gifs:
        found["path"] = envs[k].render(path=str(media / "squeeze.gif"))
    return found


# ---- saliency ------------------------------------------------------------------------------------

def _saliency(env_kwargs, policy, args, media):
    traces = packing_saliency.record(policy, env_kwargs, args.saliency_episodes, args.seed)
    checks = [packing_saliency.check_observations(t) for t in traces]
    pooled = packing_saliency.summarize_observations(checks)
    pick = next((c["seed"] for c in checks if c["joins"] and c["last_box"] is not None), checks[0]["seed"])
    trace = packing_saliency.record(policy, env_kwargs, 1, pick)[0]            # alone, as `multientity saliency`
    moments, labels = packing_saliency.choose_moments(trace)
    packing_saliency.draw_figure(trace, moments, labels, media / "saliency.png")
    return {"seed": pick, "checks": packing_saliency.check_observations(trace), "pooled": pooled,
            "moments_s": [m * trace["dt"] for m in moments], "labels": labels, "result": trace["result"]}


# ---- the report's sections ------------------------------------------------------------------------

def _header(args, policy, robots, boxes):
    info = _checkpoint_info(args.checkpoint, policy)
    default = pathlib.Path(args.checkpoint).resolve() == DEFAULT_CHECKPOINT.resolve()
    return ["# Box packing: the robots × boxes grid, the 4 × 4 test, side pushes and squeezes, saliency", "",
            f"Written by `multientity reproduce packing{' --update-reports' if args.update_reports else ''}"
            f"{'' if default else ' --checkpoint ' + info['path']}`"
            f" (options: `--episodes {args.episodes} --robots {args.robots} --boxes {args.boxes} --time-limit "
            f"{args.time_limit:g} --test-episodes {args.test_episodes} --test-time-limit {args.test_time_limit:g} "
            f"--search-episodes {args.search_episodes} --saliency-episodes {args.saliency_episodes} --seed "
            f"{args.seed}`); rerun it to regenerate every number here.", "",
            f"Policy: `{info['path']}` (sha256 {info['sha256_12']}…, iteration {info['iteration']}, "
            f"{info['agent_steps'] or 0:,} agent-steps; trained with {json.dumps(info['env_options'])}). Actions are "
            "deterministic (the Beta mean). Every episode spawns over the full range (robots 2–10 m, boxes "
            "1.5–10 m from the 1.5 m site, no curriculum); episode k of every evaluation below is "
            f"`reset(seed={args.seed} + k)`, so the cells, the test and the searches start from the same seeds "
            "(which differ per cell only through the robot and box counts). The episodes of one evaluation are "
            "stepped together (`multientity/packing_eval.py`). Success intervals are Wilson 95 %; completion "
            "times are over the successful episodes."]


def _grid_section(args, grid):
    n = len(grid)
    return ["", f"## Robots × boxes ({n} cells, {args.episodes} episodes each, {args.time_limit:g} s limit)", "",
            "The paper's Fig. \"number_impact_packing\" A: one policy, trained on 1–4 robots × 1–4 boxes, run "
            "with every combination.", "",
            "![success rate](packing/success_heatmap.png) ![completion time](packing/time_heatmap.png)"] \
        + packing_report.tables(grid)


def _test_section(args, s):
    lo, hi = s["success_ci95"]
    ct = ("n/a" if s["time_mean_s"] is None else
          f"{s['time_mean_s']:.1f} ± {s['time_std_s']:.1f} s (median {s['time_median_s']:.1f} s)")
    target = "meets" if s["success_rate"] >= 0.8 else "misses"
    return ["", f"## 4 robots × 4 boxes, {args.test_time_limit:g} s ({s['episodes']} episodes)", "",
            "| success (95 % CI) | completion time (mean ± std of successful episodes) | "
            "boxes in the site at the end |",
            "|---|---|---|",
            f"| {100 * s['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] ({s['successes']}/{s['episodes']}) | "
            f"{ct} | {100 * s['boxes_in_site_fraction']:.1f} % |", "",
            f"The issue's target is ≥ 80 % success: this policy {target} it"
            + (" (the lower end of the interval is above 80 %)." if lo >= 0.8 else
               " (the interval reaches 80 %)." if hi >= 0.8 and s["success_rate"] < 0.8 else
               " (the interval includes values below 80 %)." if s["success_rate"] >= 0.8 else ".")]


def _gif_section(args, side, sq):
    L = ["", "## How robots push: one robot's side, two robots squeezing", "",
         f"Searched over {side['episodes']} episodes each (seeds {args.seed} + k, {args.time_limit:g} s). A decision "
         "counts as a *side push* when the robot touches the box (outside the site) with one of its long sides "
         "(the box's centre in the body frame nearer the side than the front face, scaled by the half-extents "
         "0.65 m × 0.5 m of robot plus box) while the box moves towards the site at > 0.3 m/s; a *front push* "
         "likewise with the front or back face; a *squeeze* when two robots touch the same box outside the site "
         f"at once, for ≥ {SQUEEZE_MIN / 10:g} s in a row (`multientity/packing_eval.py`). The GIFs "
         "(`sim/render.py`) draw the 1.5 m site as a green disk and count the boxes inside it in the title.", "",
         "### 1 robot × 1 box: pushing with its side (paper Fig. \"number_impact_packing\" B)", ""]
    total = side["side_decisions"] + side["front_decisions"]
    if total:
        L.append(f"Over the {side['episodes']} episodes ({side['successes']} successes), the box was pushed "
                 f"towards the site with the robot's side in {side['side_decisions']} decisions and with its front "
                 f"or back in {side['front_decisions']}: {100 * side['side_decisions'] / total:.0f} % of the "
                 "pushing is sideways"
                 + (", as the paper describes." if side["side_decisions"] > side["front_decisions"]
                    else "; the paper's sideways push is not what this policy does most."))
    else:
        L.append(f"In none of the {side['episodes']} episodes did the robot push the box towards the site.")
    if side["longest_side_s"] > 0:
        outcome = (f"and the box is in the site at {side['completion_time_s']:.1f} s" if side["success"]
                   else "but the box is not in the site within the limit")
        L += ["", f"Seed {side['seed']}: the robot pushes the box with its {side['side']} side for "
              f"{side['longest_side_s']:.1f} s without a break (from t = {side['start_s']:.1f} s; "
              f"{side['episode_side_s']:.1f} s sideways and {side['episode_front_s']:.1f} s with its front or "
              f"back in the whole episode), {outcome}."
              + (" ![side push](packing/side_push.gif)" if side["path"] else " (GIF not rendered: --no-gifs)")]
    L += ["", "### 2 robots × 1 box: squeezing the box between them (paper Fig. \"number_impact_packing\" C)", ""]
    L.append(f"Over the {sq['episodes']} episodes ({sq['successes']} successes), both robots touched the box at "
             f"once in {sq['episodes_with_any_joint_contact']} episodes, for ≥ {SQUEEZE_MIN / 10:g} s in a row in "
             f"{sq['episodes_with_squeeze']}."
             + (f" Mean completion time with a squeeze {sq['time_with_squeeze_s']:.1f} s ({sq['n_with']} episodes), "
                f"without {sq['time_without_squeeze_s']:.1f} s ({sq['n_without']})."
                if sq["time_with_squeeze_s"] is not None and sq["time_without_squeeze_s"] is not None else ""))
    if sq["found"]:
        outcome = (f"the box is in the site at {sq['completion_time_s']:.1f} s" if sq["success"]
                   else "the box is not in the site within the limit")
        L += ["", f"Seed {sq['seed']}: both robots touch the box at once for {sq['longest_s']:.1f} s (from t = "
              f"{sq['start_s']:.1f} s), on opposite sides of it in {100 * sq['opposite_sides']:.0f} % of those "
              f"decisions; {outcome}."
              + (" ![squeeze](packing/squeeze.gif)" if sq["path"] else " (GIF not rendered: --no-gifs)")]
    else:
        L += ["", f"No episode had both robots on the box for {SQUEEZE_MIN / 10:g} s (the longest joint contact: "
              f"{sq['longest_s']:.1f} s, seed {sq['seed']}), so there is no squeeze GIF: this policy does not show "
              "the paper's squeeze in these episodes."]
    return L


def _saliency_section(args, sal):
    p, r = sal["pooled"], sal["result"]
    outcome = (f"succeeds in {r['completion_time_s']:.1f} s" if r["success"]
               else f"ends with {r['boxes_in_site']}/{r['n_boxes']} boxes in the site")
    fmt = lambda x: "n/a" if x is None else f"{100 * x:.0f} %"         # noqa: E731
    L = ["", f"## Saliency (paper Fig. \"saliency\"; 4 robots × 4 boxes, {args.test_time_limit:g} s)", "",
         "Saliency of robot r for an entity: the norm of the gradient of r's GEE output for that category "
         "w.r.t. the entity's state (`ActorCritic.saliency`). A max-pool passes gradient only to the entity that "
         "wins a channel, so an entity winning none of the 16 channels has saliency exactly 0 (notebook 07).", "",
         f"The figure is seed {sal['seed']} (the first of the {p['episodes']} saliency episodes with a robot "
         "joining another on a box and a last-box phase, else the first), re-run alone: "
         f"`multientity saliency {args.checkpoint} --seed {sal['seed']}"
         + ("" if args.test_time_limit == 45 else f" --time-limit {args.test_time_limit:g}")
         + f"` draws the same figure. The episode {outcome}; the panels are at t = "
         + ", ".join(f"{t:.1f} s ({lab})" for t, lab in zip(sal["moments_s"], sal["labels"])) + ".", "",
         "![saliency](packing/saliency.png)", "", "On this episode:", ""]
    L += packing_saliency.observation_lines(sal["checks"])
    L += ["", f"Pooled over the {p['episodes']} saliency episodes (seeds {args.seed} + k, stepped together):", "",
          f"- joins (a robot starting to touch a box another robot touched within 1 s): {p['joins']}"
          + (f"; in the 2 s before, the partner was the joiner's most salient neighbour in "
             f"{fmt(p['join_top_neighbor'])}"
             f" of the decisions on average (also its nearest neighbour in {fmt(p['join_nearest'])}), the box its "
             f"most salient box in {fmt(p['join_top_box'])}; the partner was the top neighbour in more than half "
             f"of the window in {p['join_held']} of {p['joins']} joins" if p["joins"] else
             ": no robot joined another on a box, so the paper's first observation does not show in these episodes")
          + ".",
          f"- last-box phases: {p['last_box_episodes']} episodes"
          + (f"; the last box was each robot's most salient box in {fmt(p['last_box_top'])} of the decisions "
             f"(chance 25 %), with {fmt(p['last_box_share'])} of its box saliency on average "
             f"({fmt(p['last_box_share_before'])} in the 2 s before); every robot's attention was on it (> 50 % "
             f"of the decisions) in {p['last_box_all_robots']} of {p['last_box_episodes']} episodes"
             if p["last_box_episodes"] else "") + ".",
          f"- touching: over {p['touching_decisions']} robot-decisions touching one box outside the site, that box "
          f"was the robot's most salient box in {fmt(p['touching_top_box'])}."]
    return L


def _timing_section(timings, total):
    return ["", "## Runtime", "",
            f"Grid {timings['grid_s']:.0f} s, test {timings['test_s']:.0f} s, searches {timings['search_s']:.0f} s, "
            f"saliency {timings['saliency_s']:.0f} s; the whole report {total:.0f} s "
            "(wall time on the machine that wrote it)."]
