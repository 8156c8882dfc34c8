"""The packing figures of reports/packing/README.md: each seed's final policy on 4 robots x 4 boxes
over the full spawn range (robots 2-10 m, boxes 1.5-10 m from the site), 45 s limit, the same 200
seeded episodes (env k of a batch of 200, seed 7000), with the Beta mean (deterministic) and with
sampled actions; Wilson 95 % intervals; completion time of the successes.

    OPENBLAS_NUM_THREADS=1 python reports/packing/evaluate_seeds.py [--episodes 200]

Policies: checkpoints/packing_gee.npz (the shipped one: seed 0's final checkpoint, chosen before
any evaluation) and reports/packing/runs/<run>/policy.npz for every seed.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.evaluation import wilson_interval  # noqa: E402
from rl import evaluate, load_policy  # noqa: E402


def episodes(policy, n, seed, sampled):
    opts = {k: v for k, v in policy.spec["extra"]["env_options"].items()
            if k not in ("n_robots", "n_boxes", "curriculum", "curriculum_level")}
    venv = sim.make_vec("packing", n_envs=n, seed=seed, record=False, n_robots=4, n_boxes=4, curriculum=False,
                        **opts)
    return evaluate(policy, venv, deterministic=not sampled, seed=seed)["first_episodes"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7000)
    args = ap.parse_args()
    shipped = ROOT / "checkpoints" / "packing_gee.npz"
    paths = [shipped] + [p for p in sorted((ROOT / "reports" / "packing" / "runs").glob("*/policy.npz"))
                         if p.read_bytes() != shipped.read_bytes()]          # the shipped seed once
    print(f"4 robots x 4 boxes, full range, 45 s, {args.episodes} episodes (seed {args.seed}):")
    print("| policy | actions | success (95 % interval) | completion time of successes (s, mean) | boxes in site |")
    print("|---|---|---|---|---|")
    for path in paths:
        policy = load_policy(path)
        for sampled in (False, True):
            eps = episodes(policy, args.episodes, args.seed, sampled)
            k = sum(e["success"] for e in eps)
            lo, hi = wilson_interval(k, len(eps))
            t = [e["completion_time_s"] for e in eps if e["success"]]
            frac = np.mean([e["boxes_in_site"] / e["n_boxes"] for e in eps])
            print(f"| `{path.relative_to(ROOT)}` | {'sampled' if sampled else 'Beta mean'} | "
                  f"{k / len(eps):.1%} ({lo:.1%}-{hi:.1%}) | {np.mean(t) if t else float('nan'):.1f} | {frac:.1%} |",
                  flush=True)


if __name__ == "__main__":
    main()
