"""Round 7's figures that come straight from the runs' logs (learner.md, "Round 7").

    python reports/navigation/learner/round7/levels.py > reports/navigation/learner/round7/levels.txt

For each run: the curriculum level (``level_mean`` of progress.csv) at iterations 400, 700, 800, 1,200,
1,600 and 2,000; the most goals reached on a cross-corridor validation (``goals_reached_fraction``);
and the demo-setting validation (``demo_success_rate``, 50 episodes) at every snapshot.
"""

import csv
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
NAV = HERE.parents[1]
RUNS = {f"GEE table's form (round 5) s{s}": NAV / "seed_runs" / f"gee_s{s}" for s in range(3)}
RUNS.update({f"GEE potential form s{s}": HERE / f"gee_pot_s{s}" for s in range(2)})
RUNS["concat s0 (round 6)"] = NAV / "learner" / "round6" / "concat_s0"
RUNS.update({f"concat s{s}": HERE / f"concat_s{s}" for s in (1, 2)})

for name, folder in RUNS.items():
    rows = list(csv.DictReader(open(folder / "progress.csv")))
    val = list(csv.DictReader(open(folder / "validation.csv")))
    levels = ", ".join(f"{i}: {float(rows[i - 1]['level_mean']):.1f}" for i in (400, 700, 800, 1200, 1600, 2000))
    goals = max(float(v["goals_reached_fraction"]) for v in val)
    print(f"{name}: level at {levels}; most validation goals reached {goals:.0%}")
    if "demo_success_rate" in val[0]:
        print("  demo-setting validation %: " + " ".join(f"{float(v['demo_success_rate']) * 100:.0f}" for v in val))
