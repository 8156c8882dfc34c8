"""Where the shipped navigation policy loses time against the privileged planner: speed or route.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round8/paths.py [--episodes 30] > paths.txt

For the demo's setting (3 robots, 5 goals, open terrain, episode k = reset(seed=k)) and the
cross-corridor test (4 robots, 3 goals, reset(seed=1000 + k)), the shipped policy (Beta mean) and
the greedy planner with the grid planner (``sim.baseline.GreedyBaseline``, which reads the map) drive
the same episodes. Per controller: success, completion time (s; a failure counts as the 45 s limit),
the robots' mean speed (m/s, world frame, every robot at every decision), the team's path length (m,
summed over robots, from the positions after each decision) and that length per goal.
"""

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.baseline import GreedyBaseline  # noqa: E402

SETTINGS = (("demo setting", "open", 3, 5, 0), ("cross-corridor test", "cross_corridor", 4, 3, 1000))


def drive(env, obs, act):
    """One episode from its first observation ``obs``; ``act(obs) -> (A, 2)`` base-frame targets (m).
    Returns (success, time_s, mean speed m/s, team path m)."""
    path, speeds, prev = 0.0, [], env.world.robot_pos.copy()
    while True:
        obs, _, term, trunc, info = env.step(act(obs))
        cur = env.world.robot_pos.copy()
        path += float(np.linalg.norm(cur - prev, axis=1).sum())
        prev = cur
        speeds.append(np.linalg.norm(env.world.robot_vel, axis=1))
        if term[0] or trunc[0]:
            break
    t = info["completion_time_s"] if info["success"] else env.time_limit_s
    return bool(info["success"]), float(t), float(np.concatenate(speeds).mean()), path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "navigation_gee.npz"))
    args = ap.parse_args()
    policy = load_policy(args.checkpoint)
    opts = {k: v for k, v in policy.spec["extra"]["env_options"].items()
            if k not in ("n_robots", "n_goals", "terrain")}
    print(f"{args.episodes} episodes per setting; policy {pathlib.Path(args.checkpoint).name} (Beta mean) "
          f"and the greedy grid planner on the same seeds\n")
    print("| setting | controller | success | completion (s, failure = limit) | mean speed (m/s) | "
          "team path (m) | path per goal (m) |")
    print("|---|---|---|---|---|---|---|")
    for label, terrain, R, G, seed0 in SETTINGS:
        for name in ("policy", "greedy planner"):
            rows = []
            for k in range(args.episodes):
                env = sim.make("navigation", **dict(opts, n_robots=R, n_goals=G, terrain=terrain, shaping=False,
                                                    record=False))
                obs = env.reset(seed=seed0 + k)
                if name == "policy":
                    act = lambda o: policy.act(o, deterministic=True)  # noqa: E731
                else:
                    act = GreedyBaseline(env, planner="grid").act
                rows.append(drive(env, obs, act))
            ok, t, v, L = (np.array(c) for c in zip(*rows))
            print(f"| {label} | {name} | {ok.mean():.0%} | {t.mean():.1f} | {v.mean():.2f} | {L.mean():.1f} | "
                  f"{L.mean() / G:.1f} |")


if __name__ == "__main__":
    main()
