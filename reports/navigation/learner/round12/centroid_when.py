"""When the centroid policies break the 1.6 m constraint: on the way to the goal, or while holding it.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round12/centroid_when.py CKPT [CKPT ...]

For each checkpoint and 4 and 10 robots, the trials of ``multientity compare-mpc`` (10 episodes of
15 s, ``reset(seed=k)``, Beta-mean actions, through ``multientity.mpc_driver.run_episode``), and per
robot count prints: the trials with a pair closer than 1.6 m; the median time (s) of each such trial's
first close decision and the median centroid error (m) at it; and, over all close decisions, the
share that came while the centroid was farther than 0.5 m from the goal (approach) rather than within
it (holding).
"""

import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.mpc_driver import run_episode  # noqa: E402
from rl import load_policy  # noqa: E402

MIN_DISTANCE, NEAR_GOAL = 1.6, 0.5          # m


def main(paths):
    print("| checkpoint | robots | trials with a close pair | first close decision, median (s) | "
          "centroid error then, median (m) | close decisions | of them on the approach (error > 0.5 m) |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        policy = load_policy(path)
        for R in (4, 10):
            first_t, first_err, n_close, n_approach, trials = [], [], 0, 0, 0
            for k in range(10):
                env = sim.make("centroid", n_robots=R, time_limit_s=15.0, record=False)
                log = run_episode(policy, env, seed=k)
                close = np.nonzero(np.asarray(log["step_min_distance"]) < MIN_DISTANCE)[0]
                if len(close) == 0:
                    continue
                err = np.asarray(log["centroid_error"])[close + 1]      # error after each close decision
                trials += 1
                first_t.append(0.1 * (close[0] + 1))
                first_err.append(err[0])
                n_close += len(close)
                n_approach += int(np.count_nonzero(err > NEAR_GOAL))
            med = (lambda v: f"{np.median(v):.1f}" if v else "—")
            med2 = (lambda v: f"{np.median(v):.2f}" if v else "—")
            share = f"{100 * n_approach / n_close:.0f} %" if n_close else "—"
            print(f"| `{path}` | {R} | {trials}/10 | {med(first_t)} | {med2(first_err)} | {n_close} | {share} |")


if __name__ == "__main__":
    main(sys.argv[1:])
