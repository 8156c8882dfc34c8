"""``multientity eval AGENT``: seeded navigation episodes for a policy
checkpoint (or ``greedy`` / ``greedy-grid``, the scripted baseline), with
success rate (Wilson 95 % interval) and completion time.

    multientity eval checkpoints/navigation_gee.npz --terrain cross_corridor --episodes 200
    multientity eval greedy --terrain cross_corridor --episodes 200
    multientity eval runs/navigation_gee/snap_*.npz --episodes 100 --csv curve.csv   # several, one row each

Episode k is ``reset(seed=seed + k)``: agents evaluated with the same seed
face the same episodes. Writes ``eval.json`` (summary + every episode) into
the folder it names at the end. With several agents, each gets its own
``eval.json`` (in ``--out``/<k>_<agent name>) and ``--csv`` collects one row per
agent: the checkpoint's training iteration, training wall time,
agent-steps and environment options (from its spec) beside its success,
interval, completion time and goals reached.
"""

from __future__ import annotations

import json
import pathlib

from gee.checkpoint import write_json_atomic
from multientity.evaluation import (add_episode_arguments, episode_env_kwargs, format_summary, make_agent,
                                    run_episodes, summarize)
from rl.trainer import write_csv_atomic

HELP = "evaluate a policy checkpoint or the greedy baseline on seeded navigation episodes"


def add_arguments(parser):
    parser.add_argument("agent", nargs="+", help="policy checkpoint(s) (.npz), 'greedy' or 'greedy-grid'")
    add_episode_arguments(parser, terrain="cross_corridor", episodes=200, seed=1000,
                          out_help="output folder (default runs/eval_<agent>_<terrain>)")
    parser.add_argument("--csv", default=None, help="also write one summary row per agent to this CSV file")


CSV_FIELDS = ["agent", "iteration", "training_min", "agent_steps", "episodes", "success_rate", "ci95_low",
              "ci95_high", "completion_time_mean_s", "goals_reached_fraction", "train_env_options"]


def run(args) -> int:

    env_kwargs = episode_env_kwargs(args, record=args.gif)
    several = len(args.agent) > 1
    rows = []
    for k, name in enumerate(args.agent):
        env, agent, label = make_agent(name, env_kwargs)
        stem = pathlib.Path(name).stem
        if several:                # numbered: runs/a/checkpoint.npz and runs/b/checkpoint.npz both fit
            out = pathlib.Path(args.out or f"runs/eval_{args.terrain}") / f"{k:02d}_{stem}"
        else:
            out = pathlib.Path(args.out or f"runs/eval_{stem}_{args.terrain}")
        out.mkdir(parents=True, exist_ok=True)
        results = run_episodes(env, agent, args.episodes, args.seed, progress=label,
                               gif_path=out / "episode0.gif" if args.gif else None)
        summary = summarize(results)
        print(format_summary(label, summary))
        record = {"agent": name, "label": label, "env": env_kwargs, "seed": args.seed,
                  "summary": summary, "episodes": results}
        write_json_atomic(out / "eval.json", record, indent=1)
        print(f"outputs in {out}/")
        spec = getattr(agent, "spec", {}) or {}
        rows.append({"agent": name, "iteration": spec.get("iteration", ""),
                     "training_min": round(spec["elapsed_s"] / 60, 2) if "elapsed_s" in spec else "",
                     "agent_steps": spec.get("agent_steps", ""), "episodes": summary["episodes"],
                     "success_rate": summary["success_rate"], "ci95_low": summary["success_ci95"][0],
                     "ci95_high": summary["success_ci95"][1],
                     "completion_time_mean_s": summary["completion_time_mean_s"]
                     if summary["completion_time_mean_s"] is not None else "",
                     "goals_reached_fraction": summary["goals_reached_fraction"],
                     "train_env_options": json.dumps(spec.get("extra", {}).get("env_options", {}),
                                                     sort_keys=True)})
        if args.csv:               # rewritten after every agent: a later failure keeps the rows so far
            write_csv_atomic(args.csv, rows, CSV_FIELDS)
    if args.csv:
        print(f"summary rows in {args.csv}")
    return 0

