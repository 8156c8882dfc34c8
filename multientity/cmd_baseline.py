"""``multientity baseline``: the scripted greedy-assignment navigation baseline, evaluated.

    multientity baseline --terrain open --episodes 100
    multientity baseline --terrain cross_corridor --robots 4 --goals 3 --episodes 100 --planner grid

Prints success rate and completion time (mean +- std over successful
episodes) and writes ``summary.json`` (+ one GIF with ``--gif``) into the
output folder it names at the end. Episode ``k`` uses ``reset(seed=seed + k)``.
"""

from __future__ import annotations

import pathlib

from gee.checkpoint import write_json_atomic
from multientity.evaluation import (add_episode_arguments, episode_env_kwargs, format_summary, make_agent,
                                    run_episodes, summarize)

HELP = "evaluate the scripted greedy nearest-goal navigation baseline (success rate, completion time)"


def add_arguments(parser):
    add_episode_arguments(parser, terrain="open", episodes=100, seed=0,
                          out_help="output folder (default runs/baseline_<terrain>_<planner>)")
    parser.add_argument("--planner", choices=("straight", "grid"), default="straight",
                        help="straight lines (the plain heuristic) or privileged grid shortest paths")


def run(args) -> int:

    env_kwargs = episode_env_kwargs(args, record=bool(args.gif))
    R, G = env_kwargs["n_robots"], env_kwargs["n_goals"]
    agent_name = "greedy-grid" if args.planner == "grid" else "greedy"
    env, agent, label = make_agent(agent_name, env_kwargs)
    out = pathlib.Path(args.out or f"runs/baseline_{args.terrain}_{args.planner}")
    out.mkdir(parents=True, exist_ok=True)
    results = run_episodes(env, agent, args.episodes, args.seed, progress=f"baseline[{args.planner}]",
                           gif_path=out / "episode0.gif" if args.gif else None)
    summary = summarize(results)
    record = {"terrain": args.terrain, "planner": args.planner, "robots": R, "goals": G, "seed": args.seed,
              "difficulty": args.difficulty, "summary": summary, "episodes": results}
    write_json_atomic(out / "summary.json", record, indent=1)
    print(format_summary(f"baseline[{args.planner}] on {args.terrain}, {R} robots, {G} goals", summary))
    print(f"wrote {out}")
    return 0
