"""The seed spread of navigation policies: each policy's final checkpoint on the cross-corridor test
(4 robots, 3 goals, 200 episodes), in the demo's setting (3 robots, 5 goals, open, 100 episodes) and
zero-shot with 6 and 8 robots on the cross-corridor map (100 episodes each), with the Beta mean
(deterministic) and with sampled actions; Wilson 95 % intervals; min / median / max over the policies.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/evaluate_seeds.py RUN_OR_POLICY ... [--seed 1000]

Each argument is a training folder (its policy.npz: the final checkpoint) or a .npz file. Episode k of
every setting is ``reset(seed=--seed + k)``, as ``multientity reproduce navigation``; the episodes
are stepped together (``run_episodes_batched``), so a figure can differ from the one-episode-at-a-time
evaluation of ``reproduce``: BLAS rounds batched rows differently, some trajectories part, and a policy far
from 0 and 100 % gains or loses a few episodes (the concatenation policy at about 90 %: 181 against 188 of 200).
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from multientity.evaluation import SampledActions, run_episodes_batched, summarize, wilson_interval  # noqa: E402
from rl import load_policy  # noqa: E402

SETTINGS = (("cross-corridor test", "cross_corridor", 4, 3, 200), ("demo setting", "open", 3, 5, 100),
            ("zero-shot 6 robots", "cross_corridor", 6, 3, 100), ("zero-shot 8 robots", "cross_corridor", 8, 3, 100))


def batched_env_kwargs(policy, terrain, robots, goals):
    """``run_episodes_batched``'s env kwargs: the policy's training options with this setting in place."""
    opts = {k: v for k, v in policy.spec["extra"]["env_options"].items() if k not in ("n_robots", "n_goals", "terrain")}
    return dict(opts, n_robots=robots, n_goals=goals, terrain=terrain, shaping=False)


def score(policy, terrain, robots, goals, episodes, seed, sampled):
    agent = SampledActions(policy, seed) if sampled else policy
    return summarize(run_episodes_batched(batched_env_kwargs(policy, terrain, robots, goals), agent, episodes, seed))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--scale", type=float, default=1.0, help="episodes x this (a quick look: 0.1)")
    ap.add_argument("--mean-only", action="store_true", help="Beta-mean actions only (no sampled-action rows)")
    ap.add_argument("--settings", default=None,
                    help="comma-separated setting labels to run (default all: " + ", ".join(s[0] for s in SETTINGS) + ")")
    args = ap.parse_args()
    paths = [pathlib.Path(p) / "policy.npz" if pathlib.Path(p).is_dir() else pathlib.Path(p) for p in args.policies]
    table = {}
    print("| policy | setting | actions | success (95 % interval) | completion time of successes (s, mean) |")
    print("|---|---|---|---|---|")
    for path in paths:
        policy = load_policy(path)
        wanted = None if args.settings is None else {x.strip() for x in args.settings.split(",")}
        for label, terrain, R, G, n in SETTINGS:
            if wanted is not None and label not in wanted:
                continue
            n = max(1, int(round(n * args.scale)))
            for sampled in ((False,) if args.mean_only else (False, True)):
                s = score(policy, terrain, R, G, n, args.seed, sampled)
                k = round(s["success_rate"] * n)
                lo, hi = wilson_interval(k, n)
                ct = s["completion_time_mean_s"]
                mode = "sampled" if sampled else "Beta mean"
                table.setdefault((label, mode), []).append(s["success_rate"])
                print(f"| `{path}` | {label} ({R} robots, {G} goals, {n} episodes) | {mode} | "
                      f"{s['success_rate']:.1%} ({lo:.1%}-{hi:.1%}) | "
                      f"{'—' if ct is None else f'{ct:.1f}'} |", flush=True)
    print()
    print(f"| setting | actions | success over {len(paths)} policies: min / median / max |")
    print("|---|---|---|")
    for (label, mode), xs in table.items():
        print(f"| {label} | {mode} | {min(xs):.1%} / {np.median(xs):.1%} / {max(xs):.1%} |")


if __name__ == "__main__":
    main()
