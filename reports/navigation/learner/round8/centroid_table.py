"""The RL rows of each round-8 centroid run's compare-mpc report, side by side, and the seed spread.

    python reports/navigation/learner/round8/centroid_table.py > centroid_table.md

Reads ``<run>/compare_mpc.md`` (written by ``multientity compare-mpc --checkpoint <run>/policy.npz
--scaling --no-gif``, 10 trials of 15 s per robot count) for every run folder beside this script,
and prints success (pairs never closer than 1.6 m and the centroid within 0.1 m at the end), tracking
error and the smallest pair distance at 4 and 10 robots; then min / median / max of the successes
over the seeds of the collision-scale recipe.
"""

import pathlib
import re
import statistics

HERE = pathlib.Path(__file__).resolve().parent
ROW = re.compile(r"^\| RL \(GEE\) \| (\d+)(?: \(unseen\))? \| (\d+)/(\d+) \| ([0-9.]+) ± ([0-9.]+) \|.*\| ([0-9.]+) \|$")


def rows(path):
    out = {}
    for line in path.read_text().splitlines():
        m = ROW.match(line)
        if m:
            R, ok, n, err, err_sd, dmin = m.groups()
            out[int(R)] = (int(ok), int(n), float(err), float(err_sd), float(dmin))
    return out


def main():
    print("RL rows of `compare_mpc.md` of each run (10 trials, 15 s); written by `centroid_table.py`.\n")
    print("| run | 4 robots: success | tracking error (m) | min distance (m) | 10 robots (unseen): success | "
          "tracking error (m) | min distance (m) |")
    print("|---|---|---|---|---|---|---|")
    spread = {4: [], 10: []}
    for folder in sorted(p for p in HERE.iterdir() if (p / "compare_mpc.md").is_file()):
        r = rows(folder / "compare_mpc.md")
        cells = []
        for R in (4, 10):
            ok, n, err, sd, dmin = r[R]
            cells += [f"{ok}/{n}", f"{err:.4f} ± {sd:.4f}", f"{dmin:.3f}"]
            if "col50" in folder.name:
                spread[R].append(ok)
        print(f"| `{folder.name}` | " + " | ".join(cells) + " |")
    if spread[4]:
        print(f"\nCollision scale -50, {len(spread[4])} seeds, successes out of 10, min / median / max: "
              + "; ".join(f"{R} robots {min(v)} / {statistics.median(v):g} / {max(v)}" for R, v in spread.items()))


if __name__ == "__main__":
    main()
