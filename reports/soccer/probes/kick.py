"""Can a robot kick the ball? A robot 1.5 m behind a resting ball drives at it at 2 m/s for 1 s, then stops.

For each robot-ball restitution (``kick_restitution`` of ``sim.make("soccer")``; 0 is the default) this
prints the ball's top speed, its speed when the robot stops, how far it rolls, and the time it takes
the ball to travel 4 m from where the robot stopped against the 2 s a robot dribbling at 2 m/s takes.

    python reports/soccer/probes/kick.py > reports/soccer/probes/kick.md
"""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[3]))
import sim  # noqa: E402

PASS_M = 4.0


def drive(restitution, drive_s=1.0, total_s=12.0):
    env = sim.make("soccer", n_robots=1, n_opponents=0, seed=0, time_limit_s=total_s + 1, record=False,
                   kick_restitution=restitution)
    # on the halfway line, facing +x; the ball 1.5 m ahead; the attacked goal (x = +8) never reached
    env.reset_to([[-8.0, 3.0]], [0.0], np.zeros((0, 2)), np.zeros(0), [-6.5, 3.0])
    speeds, xs = [], []
    for k in range(int(total_s / 0.1)):
        env.step(np.array([[2.0 if k * 0.1 < drive_s else 0.0, 0.0, 0.0]]))
        speeds.append(float(np.hypot(*env.world.ball_vel)))
        xs.append(float(env.world.ball_pos[0]))
    k_stop = int(drive_s / 0.1) - 1
    x0 = xs[k_stop]
    beyond = [k for k, x in enumerate(xs) if x >= x0 + PASS_M]
    t4 = (beyond[0] - k_stop) * 0.1 if beyond else float("nan")
    return max(speeds), speeds[k_stop], xs[-1] - x0, t4


def main():
    print("A robot drives at a resting ball at 2 m/s for 1 s and stops (`reports/soccer/probes/kick.py`).\n")
    print(f"| robot-ball restitution | ball's top speed (m/s) | ball speed when the robot stops (m/s) "
          f"| ball rolls on (m) | ball covers {PASS_M:.0f} m in (s; dribbling at 2 m/s: 2.0) |")
    print("|---|---|---|---|---|")
    for e in (0.0, 0.5, 0.8):
        top, at_stop, roll, t4 = drive(e)
        label = f"{e:.1f}" + (" (default)" if e == 0 else "")
        print(f"| {label} | {top:.2f} | {at_stop:.2f} | {roll:.1f} | "
              + ("never" if t4 != t4 else f"{t4:.1f}") + " |")


if __name__ == "__main__":
    main()
