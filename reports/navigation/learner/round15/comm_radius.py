"""Centroid policies with a neighbour radius applied at test time only (round 15).

    OPENBLAS_NUM_THREADS=1 python reports/navigation/learner/round15/comm_radius.py CKPT [CKPT ...]

For each checkpoint and each radius (none, 3, 4, 5, 6 m: ``sim.make("centroid", comm_radius=...)``
masks the neighbours farther than that), the 10 trials of ``multientity compare-mpc`` (spawn seeds
0-9, 15 s, 4 and 10 robots, Beta mean, the checkpoint's own env options): successes and the smallest
pair distance over the 10 trials (m). The row without a radius is compare-mpc's. One line per checkpoint.
"""

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT))

import sim  # noqa: E402
from multientity.cmd_compare_mpc import _centroid_policy  # noqa: E402
from multientity.mpc_driver import run_episode  # noqa: E402

RADII_M = (None, 3.0, 4.0, 5.0, 6.0)


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for path in sys.argv[1:]:
        policy, opts = _centroid_policy(path)
        cells = []
        for radius in RADII_M:
            for R in (4, 10):
                logs = [run_episode(policy, sim.make("centroid", n_robots=R, time_limit_s=15.0,
                                                     **{**opts, "comm_radius": radius}), seed=k)
                        for k in range(10)]
                ok = sum(bool(lg["success"]) for lg in logs)
                cells.append(f"r={radius} R={R}: {ok}/10 (min {min(lg['min_distance_m'] for lg in logs):.2f})")
        print(path, "|", " ; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
