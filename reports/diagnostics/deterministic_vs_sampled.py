"""Is a validation collapse a collapse of the policy, or of its deterministic (Beta-mean) actions only?

Validation during training scores snapshots with deterministic actions (the Beta mean). This script
scores the same snapshots on the same validation episodes both ways -- the Beta mean and sampled
actions (the behaviour the policy was trained with) -- for snapshot pairs just before and after a
collapse of the validation curve.

    OPENBLAS_NUM_THREADS=1 python reports/diagnostics/deterministic_vs_sampled.py [--episodes 50] RUN:IT ...

RUN is a training folder with snapshots/it_<IT>.npz (navigation: cross-corridor validation layout;
packing: 4 robots x 4 boxes, full range), IT the iteration. Prints one line per snapshot and mode.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.cmd_compare_runs import read_curve  # noqa: E402
from multientity.evaluation import SampledActions, run_episodes_batched, summarize  # noqa: E402
from rl import evaluate, load_policy  # noqa: E402


def score(policy, episodes, seed, sampled):
    opts = dict(policy.spec["extra"]["env_options"])
    agent = SampledActions(policy, seed) if sampled else policy
    if policy.spec["extra"]["task"] == "navigation":
        kw = {k: v for k, v in opts.items() if k not in ("n_robots", "n_goals", "terrain")}
        kw.update(n_robots=4, n_goals=3, terrain="cross_corridor", shaping=False)
        return summarize(run_episodes_batched(kw, agent, episodes, seed))["success_rate"]
    kw = {k: v for k, v in opts.items() if k not in ("n_robots", "n_boxes", "curriculum", "curriculum_level")}
    venv = sim.make_vec("packing", n_envs=episodes, seed=seed, record=False, n_robots=4, n_boxes=4,
                        curriculum=False, **kw)
    return evaluate(policy, venv, deterministic=not sampled, seed=seed)["success_rate"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("snapshots", nargs="+", metavar="RUN:IT")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=5000, help="episode k uses seed + k (the validation seeds)")
    ap.add_argument("--all", action="store_true",
                    help="RUN alone: every snapshot of the run; the Beta-mean figure is read from its "
                         "validation.csv (same episodes) instead of being recomputed")
    args = ap.parse_args()
    items = []
    for item in args.snapshots:
        if args.all:
            items += [(item, r["iteration"], r["success"]) for r in read_curve(item)]
        else:
            run, _, it = item.rpartition(":")
            items.append((run, int(it), None))
    for run, it, det in items:
        policy = load_policy(pathlib.Path(run) / "snapshots" / f"it_{it:06d}.npz")
        if det is None:
            det = score(policy, args.episodes, args.seed, sampled=False)
        smp = score(policy, args.episodes, args.seed, sampled=True)
        print(f"{run} it {it}: success over {args.episodes} episodes: Beta mean {det:.0%}, sampled {smp:.0%}",
              flush=True)


if __name__ == "__main__":
    main()
