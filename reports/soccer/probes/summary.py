"""The training figures docs/soccer.md quotes for the mix probe, read from the runs' progress.csv.

    python reports/soccer/probes/summary.py > reports/soccer/probes/summary.txt

Per run: the iteration of its first training win, the iterations at which a snapshot joined the pool,
the highest win rate against the pool, and every 200 iterations the win rates of the mix's windows
(against the weakened bot and against still robots; ``mix_*`` columns, over the last 200 such matches).
The shipped unaware run (reports/soccer/runs/unaware) is printed beside them for its first win.
"""

import csv
import math
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
RUNS = {"mix_aware_s0": HERE / "mix_aware_s0", "mix_unaware_s0": HERE / "mix_unaware_s0",
        "shipped unaware": HERE.parent / "runs" / "unaware"}


def num(x):
    return float(x) if x not in ("", None) else math.nan


for name, folder in RUNS.items():
    rows = list(csv.DictReader(open(folder / "progress.csv")))
    first = next((r["iteration"] for r in rows if num(r["success_rate"]) > 0), "never")
    joined = [r["iteration"] for r in rows if r["snapshot_joined"] == "1"]
    best = max(num(r["pool_win_rate"]) for r in rows if not math.isnan(num(r["pool_win_rate"])))
    print(f"{name}: first training win at iteration {first}; snapshots joined at {joined or 'none'}; "
          f"highest win rate against the pool {best:.1%}")
    if "mix_bot_win_rate" in rows[0]:
        for r in rows[199::200]:
            print(f"  iteration {r['iteration']:>4}: vs weakened bot win {num(r['mix_bot_win_rate']):.0%} "
                  f"loss {num(r['mix_bot_loss_rate']):.0%}; vs still robots win {num(r['mix_still_win_rate']):.0%}")
