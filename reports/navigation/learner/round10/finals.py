"""Round 10's table: each run's final checkpoint on the cross-corridor test (4 robots, 3 goals,
200 episodes, seeds 1000 + k) and in the demo's setting (3 robots, 5 goals, open, 100 episodes,
seeds 0 + k as ``multientity demo --episodes 100``; ``--demo-seed``, ``--demo-episodes``: other
episodes), Beta-mean actions, Wilson 95 % intervals;
min / median / max per recipe.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round10/finals.py "LABEL=RUN,RUN,RUN" ...

A RUN is a training folder (its policy.npz, the final checkpoint) or a .npz file. Episodes of one
setting are stepped together (``run_episodes_batched``): a figure can differ from a one-at-a-time
evaluation by a few episodes (BLAS rounds batched rows differently and some trajectories part).
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "reports" / "navigation"))

from evaluate_seeds import score  # noqa: E402
from rl import load_policy  # noqa: E402

SETTINGS = (("cross-corridor test", "cross_corridor", 4, 3, 200, 1000), ("demo setting", "open", 3, 5, 100, 0))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recipes", nargs="+", help="LABEL=RUN,RUN,...")
    ap.add_argument("--demo-seed", type=int, default=0,
                    help="first episode seed of the demo setting (default 0, as `multientity demo`; another "
                         "value gives episodes that chose no recipe)")
    ap.add_argument("--demo-episodes", type=int, default=100)
    ap.add_argument("--demo-only", action="store_true", help="skip the cross-corridor test")
    args = ap.parse_args()
    settings = [s[:4] + (args.demo_episodes, args.demo_seed) if s[0] == "demo setting" else s
                for s in SETTINGS if not (args.demo_only and s[0] != "demo setting")]
    spread = []
    print("| recipe | run | " + " | ".join(f"{s[0]}: success (95 %) | completion (s)" for s in settings) + " |")
    print("|---|---|" + "---|---|" * len(settings))
    for recipe in args.recipes:
        label, _, runs = recipe.partition("=")
        if not runs:
            ap.error(f"{recipe!r}: expected LABEL=RUN,RUN,...")
        rates = {s[0]: [] for s in settings}
        times = {s[0]: [] for s in settings}
        for run in runs.split(","):
            path = pathlib.Path(run)
            policy = load_policy(path / "policy.npz" if path.is_dir() else path)
            cells = []
            for name, terrain, robots, goals, n, seed in settings:
                s = score(policy, terrain, robots, goals, n, seed, sampled=False)
                lo, hi = s["success_ci95"]
                ct = s["completion_time_mean_s"]
                rates[name].append(s["success_rate"])
                times[name].append(ct if ct is not None else np.nan)
                cells.append(f"{s['success_rate']:.1%} [{lo:.1%}, {hi:.1%}] | {'—' if ct is None else f'{ct:.1f}'}")
            print(f"| {label} | `{run}` | " + " | ".join(cells) + " |", flush=True)
        spread.append((label, len(rates[settings[0][0]]), rates, times))
    print()
    print("| recipe | runs | " + " | ".join(f"{s[0]}: success min / median / max | completion median (s)"
                                            for s in settings) + " |")
    print("|---|---|" + "---|---|" * len(settings))
    for label, k, rates, times in spread:
        cells = [f"{min(rates[s[0]]):.1%} / {np.median(rates[s[0]]):.1%} / {max(rates[s[0]]):.1%} | "
                 f"{np.nanmedian(times[s[0]]):.1f}" for s in settings]
        print(f"| {label} | {k} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
