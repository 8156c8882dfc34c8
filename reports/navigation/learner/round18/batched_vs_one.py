"""The same seeded episodes evaluated one at a time (``run_episodes``, as ``multientity reproduce``) and
stepped together (``run_episodes_batched``, as ``evaluate_seeds.py``): how many outcomes differ, and how
many episodes both evaluations win end at the same instant (an identical trajectory, to the decision).

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round18/batched_vs_one.py POLICY [--episodes 40]

Cross-corridor test, 4 robots, 3 goals, episode k is ``reset(seed=1000 + k)``, Beta-mean actions.
"""

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[3]))
sys.path.insert(0, str(HERE.parents[1]))       # reports/navigation: evaluate_seeds.py

from evaluate_seeds import batched_env_kwargs  # noqa: E402
from multientity.evaluation import make_agent, run_episodes, run_episodes_batched  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=40)
    args = ap.parse_args()
    env, policy, _ = make_agent(args.policy, dict(n_robots=4, n_goals=3, terrain="cross_corridor", record=False))
    one = run_episodes(env, policy, args.episodes, 1000)
    batched = run_episodes_batched(batched_env_kwargs(policy, "cross_corridor", 4, 3), policy, args.episodes, 1000)
    differ = [1000 + k for k, (a, b) in enumerate(zip(one, batched)) if a["success"] != b["success"]]
    both = [(a, b) for a, b in zip(one, batched) if a["success"] and b["success"]]
    same = sum(1 for a, b in both if a["completion_time_s"] == b["completion_time_s"])
    print(f"{args.policy}, {args.episodes} cross-corridor test episodes (seeds 1000 + k):")
    print(f"  successes: one at a time {sum(r['success'] for r in one)}, batched {sum(r['success'] for r in batched)}")
    print(f"  outcome differs in {len(differ)} episodes: {differ}")
    print(f"  both succeed in {len(both)}; of these, {same} end at the same instant")


if __name__ == "__main__":
    main()
