"""``multientity compare-mpc``: the paper's centroid-control table, RL vs MPC,
both driving the same pymunk cuboids through the same low-level tracking at
the same 10 Hz decision rate.

    multientity compare-mpc                          # 10 trials x {4, 10} cuboids: runs/compare_mpc/centroid.md
    multientity compare-mpc --trials 2 --robots 4    # a quick look
    multientity compare-mpc --update-reports         # regenerate the shipped reports/centroid.md
    multientity compare-mpc --spread runs/c_s1/policy.npz runs/c_s2/policy.npz   # + other seeds' RL rows

For each robot count and trial k (the env's ``reset(seed + k)``: both
controllers start from the same spawn) it runs the RL policy
(``checkpoints/centroid_gee.npz``, GEE over neighbours, trained on 1–6
cuboids, so 10 is zero-shot) and the MPC (``multientity.mpc_driver.MPCController``:
the paper's OCP with ``rho + rho_margin``), and reports mean ± std of:

- tracking error (m): mean centroid error over the last second of the episode,
- settling time (s): first time after which the error stays within 0.1 m,
- centroid travel (m): path length of the centroid,
- compute per control step (ms, mean over the trial): the MPC's solve time,
  the policy's batched forward pass for all robots (one 0.1 s decision),

beside the paper's numbers. ``--spread CKPT ...`` adds the RL trials of other
checkpoints (other seeds of the same command) on the same spawns, and the
min / median / max of the successes over them and the main one. It also
times both controllers for R = 2…10 (a short episode each) for the
compute-vs-R plot, and writes one GIF per controller (R = 4, trial 0).
"""

from __future__ import annotations

import json
import pathlib
import time

import numpy as np

import sim
from gee.checkpoint import write_text_atomic
from multientity.cli import checkout_relative, report_folder
from multientity.mpc_driver import MPCController, run_episode
from rl import load_policy
from rl.plotting import save_figure

HELP = "RL vs MPC on the centroid task: the paper's table, compute-vs-R plot, GIFs"
ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = {  # (tracking error m, settling s, travel m, compute ms): mean, std
    ("rl", 4): ((0.0168, 0.0085), (4.70, 1.48), (10.11, 3.03), (0.51, 0.03)),
    ("mpc", 4): ((0.0070, 0.0030), (5.35, 0.92), (10.38, 1.90), (9.61, 0.29)),
    ("rl", 10): ((0.0478, 0.0249), (8.02, 0.78), (10.53, 1.82), (0.77, 0.07)),
    ("mpc", 10): ((0.0044, 0.0020), (5.90, 1.35), (11.18, 2.44), (91.03, 5.52)),
}
METRICS = (("tracking_error_m", "tracking error (m)", "%.5f"), ("settling_time_s", "settling (s)", "%.2f"),
           ("centroid_travel_m", "centroid travel (m)", "%.2f"), ("compute_ms", "compute / step (ms)", "%.2f"))


def add_arguments(parser):
    parser.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "centroid_gee.npz"))
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--robots", type=int, nargs="+", default=[4, 10])
    parser.add_argument("--time-limit", type=float, default=15.0, help="episode length (s)")
    parser.add_argument("--seed", type=int, default=0, help="trial k uses reset(seed + k)")
    parser.add_argument("--scaling", type=int, nargs="*", default=[2, 4, 6, 8, 10],
                        help="robot counts for the compute-vs-R plot (empty: skip)")
    parser.add_argument("--scaling-steps", type=int, default=30, help="decisions per robot count in the plot")
    parser.add_argument("--out", default=None,
                        help="report folder (default runs/compare_mpc; the shipped reports: --update-reports)")
    parser.add_argument("--update-reports", action="store_true",
                        help=f"write into this checkout's reports/ folder ({ROOT / 'reports'}), replacing the "
                             "committed report")
    parser.add_argument("--no-gif", action="store_true")
    parser.add_argument("--spread", nargs="+", default=[], metavar="CKPT",
                        help="other centroid checkpoints (e.g. the other seeds of the shipped command): their RL "
                             "trials on the same spawns and the seed spread of the successes in the report")


def _ms(log):
    """Mean compute per control step over the episode (ms)."""
    return float(np.mean(log["solve_ms"]))


def _fmt(values, fmt):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return "n/a"
    return f"{fmt % v.mean()} ± {fmt % v.std()}" + ("" if len(v) == len(values) else f" ({len(v)}/{len(values)})")


def run(args) -> int:
    if args.trials < 1 or any(r < 1 for r in args.robots):
        raise ValueError("--trials and --robots must be >= 1")
    policy, env_opts = _centroid_policy(pathlib.Path(args.checkpoint))
    others = [(path, *_centroid_policy(pathlib.Path(path))) for path in args.spread]   # refused before any file
    for R in set(args.robots) | set(args.scaling or ()):      # every robot count, before any file is made
        sim.make("centroid", n_robots=R, **env_opts)
    out = pathlib.Path(report_folder(args, "runs/compare_mpc", ROOT / "reports"))
    media = out / "centroid"
    media.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    def episode(name, R, seed, record=False, max_steps=None):
        """One episode of controller ``name`` ("rl" or "mpc") with R robots -> (env, log)."""
        env = sim.make("centroid", n_robots=R, time_limit_s=args.time_limit, record=record, **env_opts)
        ctrl = policy if name == "rl" else MPCController(env)
        return env, run_episode(ctrl, env, seed=seed, max_steps=max_steps)

    rows, trials = _run_trials(args, episode, media, t_start)
    spread = _spread_trials(args, others)
    trials["spread"] = {path: {str(R): r for R, r in per_R.items()} for path, per_R in spread.items()}
    scaling = _time_scaling(args, episode)
    if scaling:
        _plot_scaling(scaling, media)
    L = _report(args, rows, scaling, t_start, spread, trained_max=_trained_max(policy))
    write_text_atomic(media / "results.json", json.dumps(
        {"trials": trials, "scaling_ms": {str(k): v for k, v in scaling.items()},
         "settings": {k: v for k, v in vars(args).items() if not k.startswith("_")}}, indent=1))
    write_text_atomic(out / "centroid.md", "\n".join(L))
    print("\n".join(L[6:6 + 4 * len(args.robots) + 2]))
    print(f"outputs in {out}/ (centroid.md, centroid/)")
    return 0


def _centroid_policy(ckpt):
    """The policy of checkpoint ``ckpt`` and its env options (without n_robots); it must be a
    centroid policy."""
    policy = load_policy(ckpt)
    extra = policy.spec.get("extra", {})
    if extra.get("task") != "centroid":
        raise ValueError(f"{ckpt}: a policy for task {extra.get('task')!r}; compare-mpc needs a centroid policy")
    # training-only options: every trial runs to its time limit and is scored by the same metrics
    training_only = ("n_robots", "terminate_on_collision", "collision_margin", "collision_credit", "collision_shape",
                     "reward_scales", "time_limit_s")
    return policy, {k: v for k, v in extra.get("env_options", {}).items() if k not in training_only}


def _trained_max(policy) -> int | None:
    """The largest robot count a loaded centroid policy trained with (its run's ``n_robots``), or None
    when its file does not say (then no row is marked unseen: nothing is claimed that is not known)."""
    n = policy.spec.get("extra", {}).get("env_options", {}).get("n_robots")
    if n is None:
        return None
    return int(max(n)) if isinstance(n, (list, tuple)) else int(n)


def _run_trials(args, episode, media, t_start):
    """RL and MPC over ``args.trials`` seeded episodes per robot count (GIFs of R = 4, trial 0).
    Returns rows {(name, R): {metric: [per trial]}} and the same keyed "name_R" for the JSON."""
    rows, trials = {}, {}
    n_runs = len(args.robots) * args.trials * 2
    done = 0
    for R in args.robots:
        for name in ("rl", "mpc"):
            logs = []
            for k in range(args.trials):
                env, log = episode(name, R, args.seed + k, record=(k == 0 and R == 4 and not args.no_gif))
                log["compute_ms"] = _ms(log)
                logs.append(log)
                if env.record:
                    env.render(path=str(media / f"{name}_R{R}_trial0.gif"))
                done += 1
                el = time.perf_counter() - t_start
                print(f"  {name.upper():3s} R={R:2d} trial {k}: success {bool(log['success'])}, "
                      f"tracking {log['tracking_error_m']:.4f} m, settling {log['settling_time_s']:.2f} s, "
                      f"min distance {log['min_distance_m']:.3f} m, {log['compute_ms']:.2f} ms/step "
                      f"[{done}/{n_runs}, ETA {el / done * (n_runs - done):.0f} s]", flush=True)
            rows[(name, R)] = trials[f"{name}_R{R}"] = _row(logs)
    return rows, trials


def _row(logs):
    """One table row's per-trial values from ``run_episode`` logs (``compute_ms`` set):
    {metric: [float], "success": [bool], "min_distance_m": [float]}."""
    row = {m: [float(lg[m]) for lg in logs] for m, _, _ in METRICS}
    row["success"] = [bool(lg["success"]) for lg in logs]
    row["min_distance_m"] = [float(lg["min_distance_m"]) for lg in logs]
    return row


def _spread_trials(args, others):
    """The RL trials of each ``--spread`` checkpoint on the same spawns (seed + k) and robot counts:
    {path: {R: row}}, rows as :func:`_row`."""
    spread = {}
    for path, policy, opts in others:
        spread[path] = {}
        for R in args.robots:
            logs = [run_episode(policy, sim.make("centroid", n_robots=R, time_limit_s=args.time_limit,
                                                 record=False, **opts), seed=args.seed + k)
                    for k in range(args.trials)]
            for lg in logs:
                lg["compute_ms"] = _ms(lg)
            spread[path][R] = _row(logs)
            print(f"  spread: {checkout_relative(path)} R={R:2d}: {sum(spread[path][R]['success'])}/{args.trials}",
                  flush=True)
    return spread


def _time_scaling(args, episode):
    """Compute per decision vs R: {R: {name: (median ms, 90th percentile ms)}} over the first
    ``args.scaling_steps`` decisions of trial 0's spawn."""
    scaling = {}
    for R in args.scaling:
        scaling[R] = {}
        for name in ("rl", "mpc"):
            _, log = episode(name, R, args.seed, max_steps=args.scaling_steps)
            scaling[R][name] = (float(np.median(log["solve_ms"])), float(np.percentile(log["solve_ms"], 90)))
        print(f"  compute vs R: R={R:2d}  RL {scaling[R]['rl'][0]:.2f} ms  MPC {scaling[R]['mpc'][0]:.1f} ms",
              flush=True)
    return scaling


def _plot_scaling(scaling, media):
    """media/compute_vs_robots.png: median compute per step vs R, bars to the 90th percentile."""
    import matplotlib                                     # optional and heavy: only when plotting
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    Rs = sorted(scaling)
    for name, label in (("rl", "RL policy (GEE), batched forward"), ("mpc", "MPC (SLSQP)")):
        med = [scaling[R][name][0] for R in Rs]
        p90 = [scaling[R][name][1] for R in Rs]
        ax.errorbar(Rs, med, yerr=[np.zeros(len(Rs)), np.subtract(p90, med)], marker="o", label=label,
                    capsize=3)
    ax.set(xlabel="robots R", ylabel="compute per control step (ms)", yscale="log",
           title="median (bar: 90th percentile)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, media / "compute_vs_robots.png", dpi=90)


def _report(args, rows, scaling, t_start, spread, trained_max):
    """The lines of reports/centroid.md; RL rows above ``trained_max`` robots (None: unknown) are marked unseen."""
    L = ["# Centroid control: RL vs MPC", "",
         f"Written by `multientity compare-mpc` from `{checkout_relative(args.checkpoint)}`"
         + (" with `--spread " + " ".join(checkout_relative(p) for p in args.spread) + "`" if args.spread else "")
         + "; rerun it to regenerate every "
         f"number. {args.trials} seeded trials per row (trial k = `reset(seed={args.seed} + k)`, the same spawn for "
         f"both controllers), {args.time_limit:g} s episodes, spawn 5–15 m from the goal. Both controllers drive the "
         "same pymunk cuboids through the same force-limited tracking at 10 Hz. Compute is the mean per control "
         "step over a trial (MPC: the SLSQP solve, warm-started; RL: one batched forward pass for all robots), "
         "then mean ± std over trials; most of a 15 s trial is spent holding the goal, where warm-started solves "
         "are cheap. Machine: 2 shared cores; timings are noisy.", "",
         "| controller | robots | success | " + " | ".join(h for _, h, _ in METRICS) + " | min distance (m) |",
         "|---|---|---|" + "---|" * len(METRICS) + "---|"]
    for R in args.robots:
        for name in ("rl", "mpc"):
            L += _table_rows(name, R, rows[(name, R)], trained_max)
    L += ["", "Success: centroid within 0.1 m at the end and no pair ever closer than 1.6 m (robot centres).", ""]
    if spread:
        L += _spread_rows(args, rows, spread)
    if scaling:
        L += ["## Compute per control step vs number of robots", "",
              f"Median (90th percentile) over the first {args.scaling_steps} decisions after the spawn, the "
              "transient where the MPC works hardest (trial 0's spawn for each R).", "",
              "| robots | RL median (ms) | MPC median (ms) | MPC 90th percentile (ms) |", "|---|---|---|---|"]
        L += [f"| {R} | {scaling[R]['rl'][0]:.2f} | {scaling[R]['mpc'][0]:.1f} | {scaling[R]['mpc'][1]:.1f} |"
              for R in sorted(scaling)]
        L += ["", "![compute vs robots](centroid/compute_vs_robots.png)", ""]
    if not args.no_gif and 4 in args.robots:
        L += ["GIFs (R = 4, trial 0): ![RL](centroid/rl_R4_trial0.gif) ![MPC](centroid/mpc_R4_trial0.gif)", ""]
    L += ["The MPC plans with rho + 0.1 m (`multientity/mpc_driver.py`, `rho_margin`): with the paper's rho the "
          "closed loop through the force-limited pymunk tracking overshoots the 1.6 m limit "
          "(`python benchmarks/bench_sim.py --mpc --rho-margin 0 0.1`).", "",
          f"_Generated in {time.perf_counter() - t_start:.0f} s._", ""]
    return L


def _spread_rows(args, rows, spread):
    """The seed-spread section: each checkpoint's RL successes per robot count, then min / median / max."""
    L = ["## Seed spread", "",
         f"The RL rows of the other checkpoints given with `--spread` (e.g. the other seeds of the command that "
         f"trained the policy above), on the same {args.trials} spawns; success as above, tracking error mean ± std.",
         "", "| checkpoint | " + " | ".join(f"{R} robots: success | tracking error (m)" for R in args.robots) + " |",
         "|---|" + "---|---|" * len(args.robots)]
    table = [(f"`{checkout_relative(args.checkpoint)}` (the policy above)", {R: rows[("rl", R)] for R in args.robots})]
    table += [(f"`{checkout_relative(p)}`", per_R) for p, per_R in spread.items()]
    for name, per_R in table:
        L.append(f"| {name} | " + " | ".join(
            f"{sum(per_R[R]['success'])}/{len(per_R[R]['success'])} | {_fmt(per_R[R]['tracking_error_m'], '%.5f')}"
            for R in args.robots) + " |")
    L += ["", f"Successes out of {args.trials} over these {len(table)} checkpoints, min / median / max: "
          + "; ".join(f"{R} robots {min(c)} / {np.median(c):g} / {max(c)}"
                      for R in args.robots for c in [[sum(per_R[R]['success']) for _, per_R in table]]), ""]
    return L


def _table_rows(name, R, r, trained_max):
    """The table row of controller ``name`` at R robots, and the paper's row below it if it has one;
    an RL row with more robots than the policy trained with (``trained_max``) is marked unseen."""
    unseen = name == "rl" and trained_max is not None and R > trained_max
    out = [f"| {'RL (GEE)' if name == 'rl' else 'MPC'} | {R}{' (unseen)' if unseen else ''}"
           f" | {sum(r['success'])}/{len(r['success'])} | "
           + " | ".join(_fmt(r[m], f) for m, _, f in METRICS)
           + f" | {min(r['min_distance_m']):.3f} |"]
    paper = PAPER.get((name, R))
    if paper:
        out.append(f"| paper: {'RL' if name == 'rl' else 'MPC'} | {R} | — | "
                   + " | ".join(f"{f % mu} ± {f % sd}" for (mu, sd), (_, _, f) in zip(paper, METRICS)) + " | — |")
    return out

