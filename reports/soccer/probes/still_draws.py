"""How a soccer policy's matches against still robots end: per single 3-v-3 match, the outcome, when the
team last touched the ball, how far the ball moved in the last 10 s and how far the nearest robot of the
team stayed from it, and where the ball ended (and its distance from the goal the team attacks).

    OPENBLAS_NUM_THREADS=1 python reports/soccer/probes/still_draws.py CKPT [--matches 12]

Match k is ``record_match`` (``multientity/soccer_events.py``: Beta-mean actions, one match at a time) with
seed 10000 + k, 3 robots against 3 still ones, on the field and with the observations the policy was
trained with. Distances in metres, world frame; times in seconds from kick-off.
"""

import argparse
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))
sys.path.insert(0, str(HERE))

from multientity.cmd_reproduce_soccer import match_options  # noqa: E402
from multientity.soccer_events import record_match  # noqa: E402
from pass_drill import observes  # noqa: E402
from rl import load_policy  # noqa: E402

LAST_S = 10.0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--matches", type=int, default=12)
    args = ap.parse_args()
    policy = load_policy(args.checkpoint)
    kw = dict(n_robots=3, n_opponents=3, opponent="still", **match_options(policy), **observes(policy))
    print(f"{args.checkpoint} against still robots, {args.matches} matches (seeds 10000+k):")
    for k in range(args.matches):
        env, trace = record_match(policy, 10000 + k, kw)
        dt, A = trace["dt"], trace["n_team"]
        last = int(round(LAST_S / dt))
        touches = np.nonzero(trace["touch"][:, :A].any(axis=1))[0]
        ball = trace["ball_pos"]
        nearest = np.linalg.norm(trace["team_pos"] - ball[:, None], axis=-1).min(axis=1)
        last_touch = f"{touches[-1] * dt:5.1f} s" if len(touches) else "  never"
        print(f"  match {k:3d}: {trace['outcome']:4s} at {len(ball) * dt:5.1f} s; last team touch {last_touch}; "
              f"ball moved {np.linalg.norm(ball[-1] - ball[max(0, len(ball) - last)]):4.1f} m in the last "
              f"{LAST_S:.0f} s; nearest team robot to the ball over the last {LAST_S:.0f} s: "
              f"{nearest[-last:].mean():4.1f} m (mean); ball at ({ball[-1, 0]:5.1f}, {ball[-1, 1]:5.1f}) m, "
              f"{np.linalg.norm(ball[-1] - env.attack_goal):4.1f} m from the attacked goal", flush=True)


if __name__ == "__main__":
    main()
