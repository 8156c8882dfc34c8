"""Where a navigation policy's failures in the demo's setting go (3 robots, 5 goals, open terrain).

For every failed episode of ``--episodes`` (episode k: ``reset(seed=--seed + k)``; the default seed 0
is ``multientity demo``'s; ``--terrain cross_corridor --robots 4 --goals 3 --seed 1000`` is the test),
Beta-mean actions, one at a time: how many goals were reached, when the last one was touched (s),
and over the episode's last 5 s the smallest and the mean distance (m) from the open goals to their
nearest robot centre. About 1 m with a small mean is a team circling its last goal without
touching it (a goal counts at the footprint, 0.5 m); many metres is a team that ran out of time
on a far goal.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round10/demo_failures.py POLICY [--episodes 100]
        [--terrain open --robots 3 --goals 5 --seed 0]
"""

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[4]))

from multientity.evaluation import make_agent  # noqa: E402

LAST_DECISIONS = 50         # the last 5 s at the 10 Hz decision rate


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--terrain", default="open")
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--goals", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="episode k is reset(seed=SEED + k)")
    args = ap.parse_args()
    env, policy, _ = make_agent(args.policy, dict(n_robots=args.robots, n_goals=args.goals, terrain=args.terrain))
    failures = []
    for k in range(args.episodes):
        obs = env.reset(seed=args.seed + k)
        reached, last_touch_s, nearest = 0, 0.0, []
        while True:
            obs, _, term, trunc, info = env.step(policy.act(obs, deterministic=True))
            if env.reached.sum() > reached:
                reached, last_touch_s = int(env.reached.sum()), env.steps * env.dt
            open_goals = env.goals[~env.reached]
            if len(open_goals):
                d = np.linalg.norm(env.world.robot_pos[:, None, :2] - open_goals[None], axis=-1)
                nearest.append(d.min())
            if term[0] or trunc[0]:
                break
        if not info["success"]:
            tail = nearest[-LAST_DECISIONS:]
            failures.append((args.seed + k, reached, last_touch_s, min(tail), float(np.mean(tail))))
    print(f"{args.policy}: {len(failures)} failures in {args.episodes} episodes")
    for k, reached, t, dmin, dmean in failures:
        print(f"  episode {k:3d}: {reached}/{args.goals} goals, last touch at {t:4.1f} s; "
              f"open goal to nearest robot over the last 5 s: min {dmin:5.2f} m, mean {dmean:5.2f} m")
    near = sum(1 for f in failures if f[3] < 1.5)
    print(f"  within 1.5 m of an open goal in the last 5 s: {near} of {len(failures)}")


if __name__ == "__main__":
    main()
