"""Who the progress shaping sends to the diagonal goal, decision by decision, on the cross-corridor test.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round22/matching_stability.py POLICY ... \
        [--episodes 20] [--seed 1000]

The matching shaping (``shaping_target="matching"``, ``sim.navigation.greedy_matching`` on the geodesic
robot-goal distances) pays each robot its progress towards the goal the matching gives it at that
decision. For each policy and episode ``reset(seed=--seed + k)`` (Beta-mean actions, the policy's own
training options) this records, at every decision until the diagonal goal (goal 1, top-left room) is
reached, which robot the matching gives that goal; then counts how often that robot changes before and
after the team's first goal, and whether the robot that reaches the diagonal goal is the one matched to
it at the start. Also, per episode, the share of decisions before the first goal on which the robot
matched to the diagonal goal gains on it (geodesic distance falls).
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.navigation import greedy_matching  # noqa: E402

DIAGONAL_GOAL = 1


def episode(policy, env, seed):
    """(matched (T,) int robot per decision before the diagonal goal is reached, first_goal_step int,
    reached_by int, gaining (T,) bool) of the episode ``env.reset(seed=seed)``."""
    obs = env.reset(seed=seed)
    matched, gaining, first, by = [], [], None, -1
    while True:
        d0 = env._path_d.copy()                                                   # (R, G) m, geodesic
        open_ = ~env.reached
        if not open_[DIAGONAL_GOAL]:
            break
        m = greedy_matching(d0[None], np.ones((1, env.n_agents), bool), open_[None])[0]
        r = int(np.flatnonzero(m == DIAGONAL_GOAL)[0]) if (m == DIAGONAL_GOAL).any() else -1
        obs, _, term, trunc, _ = env.step(policy.act(obs, deterministic=True))
        matched.append(r)
        gaining.append(r >= 0 and env._path_d[r, DIAGONAL_GOAL] < d0[r, DIAGONAL_GOAL] - 1e-9)
        if first is None and env.reached.any():
            first = len(matched)
        if env.reached[DIAGONAL_GOAL]:
            by = int(np.argmin(np.linalg.norm(env.world.robot_pos - env.goals[DIAGONAL_GOAL], axis=1)))
        if term[0] or trunc[0]:
            break
    return np.array(matched), (first if first is not None else len(matched)), by, np.array(gaining)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000)
    args = ap.parse_args()
    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    print(f"Cross-corridor test, 4 robots, 3 goals, episodes {args.seed} + k for k < {args.episodes}, Beta mean; "
          "the matching of the progress shaping (greedy, geodesic distances), the diagonal goal's robot.\n")
    print("| policy | changes of the diagonal goal's robot before the first goal (mean; episodes with none) | "
          "changes after it (mean) | its robot at the start reaches it | decisions before the first goal on "
          "which the matched robot gains on it |")
    print("|---|---|---|---|---|")
    for path in args.policies:
        policy = load_policy(path)
        opts = {k: v for k, v in policy.spec["extra"]["env_options"].items()
                if k not in ("n_robots", "n_goals", "terrain", "curriculum_replay", "curriculum_level")}
        opts.update(n_robots=4, n_goals=3, terrain="cross_corridor", record=False, shaping=True,
                    shaping_metric="geodesic")
        env = sim.make("navigation", **opts)
        before, after, same, gain = [], [], 0, []
        for k in range(args.episodes):
            m, first, by, g = episode(policy, env, args.seed + k)
            ch = np.flatnonzero(m[1:] != m[:-1]) + 1
            before.append(int((ch < first).sum()))
            after.append(int((ch >= first).sum()))
            same += int(len(m) > 0 and by == m[0])
            gain.append(float(g[:first].mean()) if first else float("nan"))
        print(f"| `{path}` | {np.mean(before):.1f} ({sum(b == 0 for b in before)} of {args.episodes}) | "
              f"{np.mean(after):.1f} | {same} of {args.episodes} | {100 * np.nanmean(gain):.0f} % |")


if __name__ == "__main__":
    main()
