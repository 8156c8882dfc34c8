"""``multientity demo``: one navigation episode (3 robots, 5 goals) on open
terrain with the shipped GEE policy, written as a GIF, and the success rate
of the same policy over ``--episodes`` seeded episodes of the same setting
(seeds ``seed + k``, stepped together in one batch).

    multientity demo                              # the GIF of seed 0, and the success rate over 20 episodes
    multientity demo --episodes 100 --no-gif      # the success rate over 100 episodes

Until a trained policy is shipped at ``checkpoints/navigation_gee.npz`` the
demo says so and runs the scripted greedy baseline (``sim.baseline``) in the
same world instead, so the command always shows the whole pipeline.
"""

from __future__ import annotations

import pathlib
import time

from multientity.evaluation import format_summary, make_agent, run_episodes, run_episodes_batched, summarize

HELP = "run one navigation episode (3 robots, 5 goals) with the shipped policy and write a GIF"
DEFAULT_CHECKPOINT = pathlib.Path(__file__).resolve().parents[1] / "checkpoints" / "navigation_gee.npz"


def add_arguments(parser):
    parser.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT),
                        help="policy checkpoint (default: the shipped navigation GEE policy)")
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--goals", type=int, default=5)
    parser.add_argument("--terrain", default="open")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/demo", help="output folder")
    parser.add_argument("--no-gif", action="store_true", help="skip writing the GIF")
    parser.add_argument("--episodes", type=int, default=20,
                        help="seeded episodes (seed + k) for the success rate, in one batch (0: skip)")


def run(args) -> int:

    if args.episodes < 0:
        raise ValueError(f"--episodes must be >= 0, got {args.episodes}")
    t0 = time.perf_counter()
    ckpt = pathlib.Path(args.checkpoint)
    options = dict(n_robots=args.robots, n_goals=args.goals, terrain=args.terrain, record=not args.no_gif)
    if ckpt.is_file():
        env, agent, who = make_agent(str(ckpt), options)
    else:
        print(f"No trained policy at {ckpt} yet: running the scripted greedy baseline instead.")
        env, agent, who = make_agent("greedy", options)
    obs = env.reset(seed=args.seed)
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(agent.act(obs, deterministic=True))
        steps += 1
        if steps % 50 == 0:
            print(f"  t = {steps * env.dt:5.1f} s, goals reached {int(env.reached.sum())}/{env.n_goals}")
        if term[0] or trunc[0]:
            break
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"{who}: {env.n_agents} robots, {env.n_goals} goals on {args.terrain!r} terrain, seed {args.seed}")
    ct = info.get("completion_time_s")
    print(f"success: {bool(info['success'])}; goals reached: {int(env.reached.sum())}/{env.n_goals}; "
          f"completion time: "
          f"{'%.1f s' % ct if info['success'] and ct is not None else 'n/a (time limit %.0f s)' % env.time_limit_s}")
    if not args.no_gif:
        gif = env.render(path=str(out / "episode.gif"))
        print(f"wrote {gif}")
    if args.episodes:
        spec = getattr(agent, "spec", None)
        if spec is not None:        # a policy: the options it was trained with, this setting on top
            kw = dict(spec.get("extra", {}).get("env_options", {}), **dict(options, record=False))
            kw.setdefault("reward_form", "paper")
            results = run_episodes_batched(kw, agent, args.episodes, args.seed)
        else:                       # the scripted baseline is bound to its env: one episode after another
            results = run_episodes(env, agent, args.episodes, args.seed)
        how = "one batch" if spec is not None else "one after another"
        print(format_summary(f"{who} over {args.episodes} episodes (seeds {args.seed}-{args.seed + args.episodes - 1},"
                             f" {how})", summarize(results)))
    print(f"outputs in {out}/ ({time.perf_counter() - t0:.1f} s)")
    return 0
