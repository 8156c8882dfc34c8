"""Why centroid episodes fail: a pair closer than 1.6 m, or the centroid off the goal at the end.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round8/centroid_failures.py CKPT [CKPT ...]

For each checkpoint (policy.npz or checkpoint.npz) and each of 2, 4, 6 and 10 robots: 20 episodes of
the training length (45 s, reset(seed=100 + k)), Beta-mean actions; prints the successes, the
episodes with a pair closer than 1.6 m at any physics step, those whose final tracking error (mean
centroid error over the last 1 s) is above 0.1 m, and the median of each episode's smallest pair
distance (m).
"""

import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from rl import load_policy  # noqa: E402


def main(paths):
    print("| checkpoint | iteration | robots | success | pair closer than 1.6 m | final error > 0.1 m | "
          "median smallest distance (m) |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        policy = load_policy(path)
        for R in (2, 4, 6, 10):
            ok = close = off = 0
            dmin = []
            for k in range(20):
                env = sim.make("centroid", n_robots=R, record=False)
                obs = env.reset(seed=100 + k)
                while True:
                    obs, _, term, trunc, _ = env.step(policy.act(obs, deterministic=True))
                    if term[0] or trunc[0]:
                        break
                m = env.episode_metrics()
                ok += bool(m["success"])
                close += m["min_distance_m"] < env.min_distance
                off += m["final_error_m"] > env.success_radius
                dmin.append(m["min_distance_m"])
            rel = pathlib.Path(path).resolve()
            try:
                rel = rel.relative_to(ROOT)
            except ValueError:
                pass
            print(f"| `{rel}` | {policy.spec['iteration']} | {R} | {ok}/20 | {close} | {off} | "
                  f"{np.median(dmin):.2f} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
