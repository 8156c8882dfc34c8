"""Picture of the first seconds of the compare-mpc trials in which a centroid policy breaks 1.6 m.

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round12/centroid_start.py CKPT OUT.png [--robots R]

Runs the 10 trials of ``multientity compare-mpc`` (15 s, ``reset(seed=k)``, Beta mean) at R robots
(default 4) and, for each trial with a pair closer than 1.6 m, draws every robot's world-frame path
over the first 4 s (a dot at the start, the goal as a cross) and rings the close pair at its first
close decision (circles of 0.8 m radius: two such circles overlap exactly when the centres are
closer than 1.6 m).
"""

import argparse
import pathlib
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.mpc_driver import run_episode  # noqa: E402
from rl import load_policy  # noqa: E402
from sim.centroid import pair_sq_distances  # noqa: E402

SHOW_S, MIN_DISTANCE = 4.0, 1.6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--robots", type=int, default=4)
    args = ap.parse_args()
    policy = load_policy(args.checkpoint)
    failing = []
    for k in range(10):
        env = sim.make("centroid", n_robots=args.robots, time_limit_s=15.0, record=False)
        log = run_episode(policy, env, seed=k)
        close = np.nonzero(np.asarray(log["step_min_distance"]) < MIN_DISTANCE)[0]
        if len(close):
            failing.append((k, np.asarray(log["positions"]), int(close[0]) + 1, env.goal.copy()))
    if not failing:
        print("no trial breaks 1.6 m")
        return
    fig, axes = plt.subplots(1, len(failing), figsize=(4.2 * len(failing), 4.2), squeeze=False)
    n_show = int(round(SHOW_S / 0.1)) + 1
    for ax, (k, pos, t_close, goal) in zip(axes[0], failing):
        for i in range(pos.shape[1]):
            ax.plot(pos[:n_show, i, 0], pos[:n_show, i, 1], "-", lw=1.5)
            ax.plot(pos[0, i, 0], pos[0, i, 1], "ko", ms=3)
        dd = pair_sq_distances(pos[t_close])
        a, b = np.unravel_index(np.argmin(dd), dd.shape)
        for j in (a, b):
            ax.add_patch(plt.Circle(pos[t_close, j], MIN_DISTANCE / 2, fill=False, color="r"))
        ax.plot(*goal, "kx", ms=8)
        ax.set_title(f"trial {k}: pair {a}-{b} at {np.sqrt(dd[a, b]):.2f} m, t = {0.1 * t_close:.1f} s",
                     fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, world)")
        ax.set_ylabel("y (m, world)")
    ckpt = pathlib.Path(args.checkpoint)
    fig.suptitle(f"{ckpt.parent.name}/{ckpt.name}, {args.robots} robots: first {SHOW_S:g} s of the trials "
                 "with a close pair", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out} ({len(failing)} trials)")


if __name__ == "__main__":
    main()
