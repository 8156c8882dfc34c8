"""``multientity render AGENT``: one seeded navigation episode as a GIF.

    multientity render checkpoints/navigation_gee.npz --terrain dead_end --out runs/dead_end.gif
"""

from __future__ import annotations

import pathlib

from multientity.evaluation import (add_episode_arguments, episode_env_kwargs, format_summary, make_agent,
                                    run_episodes, summarize)

OUT_IS_FILE = True                      # --out names the file to write
HELP = "render one navigation episode of a policy (or the greedy baseline) as a GIF"


def add_arguments(parser):
    parser.add_argument("agent", help="policy checkpoint (.npz), 'greedy' or 'greedy-grid'")
    add_episode_arguments(parser, terrain="open", episodes=None, seed=0,
                          out_help="GIF path (default runs/render_<agent>_<terrain>.gif)")


def run(args) -> int:

    env, agent, label = make_agent(args.agent, episode_env_kwargs(args, record=True))
    out = pathlib.Path(args.out or f"runs/render_{pathlib.Path(args.agent).stem}_{args.terrain}.gif")
    out.parent.mkdir(parents=True, exist_ok=True)
    res = run_episodes(env, agent, 1, args.seed, gif_path=out)
    print(format_summary(label, summarize(res)))
    print(f"wrote {out}")
    return 0
