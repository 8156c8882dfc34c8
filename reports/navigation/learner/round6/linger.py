"""How long a navigation policy spends near a goal before touching it.

For each of the first N cross-corridor test episodes (seeds 1000 + k, 4 robots, 3 goals, Beta-mean
actions), and each goal: the time a robot first came within NEAR_M of it (touch distance, as the
task measures reaching) and the time it was reached; the gap is time spent close to a goal without
taking it -- what the paper's per-decision distance term pays for.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round6/linger.py [POLICY] [--episodes 30]
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.navigation import goal_touch_distance  # noqa: E402

NEAR_M = 1.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", nargs="?", default="checkpoints/navigation_gee.npz")
    ap.add_argument("--episodes", type=int, default=30)
    args = ap.parse_args()
    path = pathlib.Path(args.policy)
    policy = load_policy(path if path.exists() else ROOT / path)       # relative to here, else to the checkout
    gaps, last_gaps, times = [], [], []
    for k in range(args.episodes):
        env = sim.make("navigation", n_robots=4, n_goals=3, terrain="cross_corridor", record=False)
        obs = env.reset(seed=1000 + k)
        G = env.n_goals
        near_t, reach_t = np.full(G, np.nan), np.full(G, np.nan)
        while not env.done:
            obs = env.step(policy.act(obs, deterministic=True))[0]
            t = env.steps * env.dt
            d = goal_touch_distance(env.world.robot_pos, env.world.robot_yaw, env.goals).min(0)
            near_t[np.isnan(near_t) & (d <= NEAR_M)] = t
            reach_t[np.isnan(reach_t) & env.reached] = t
        ok = ~np.isnan(reach_t)
        gaps += list(reach_t[ok] - near_t[ok])
        if ok.all():
            last = int(np.argmax(reach_t))
            last_gaps.append(reach_t[last] - near_t[last])
            times.append(reach_t.max())
    gaps, last_gaps = np.array(gaps), np.array(last_gaps)
    print(f"{args.policy}: {args.episodes} cross-corridor test episodes (seeds 1000 + k), "
          f"{len(times)} successes, completion {np.mean(times):.1f} s")
    print(f"  within {NEAR_M} m of a goal before reaching it (s): every reached goal: mean {gaps.mean():.2f}, "
          f"median {np.median(gaps):.2f}, max {gaps.max():.2f}")
    print(f"  the last goal of each success: mean {last_gaps.mean():.2f}, median {np.median(last_gaps):.2f}, "
          f"max {last_gaps.max():.2f}; sum over the episode's goals per success: "
          f"{gaps.sum() / max(len(times), 1):.2f}")


if __name__ == "__main__":
    main()
