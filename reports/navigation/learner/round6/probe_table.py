"""The one-robot probe table of round 6: training success, return and episode length at a few
iterations of each probe run in reports/navigation/learner/round6/probes/<run>/progress.csv.

    python reports/navigation/learner/round6/probe_table.py > reports/navigation/learner/round6/probes.md
"""

import csv
import json
import pathlib

HERE = pathlib.Path(__file__).resolve().parent
AT = (50, 100, 200, 300)


def main():
    print("| encoder | goals | reward form | " + " | ".join(f"it {i}: success / return / length (s)" for i in AT)
          + " |")
    print("|---|---|---|" + "---|" * len(AT))
    for run in sorted((HERE / "probes").iterdir()):
        settings = json.loads((run / "run.json").read_text())["settings"]
        with open(run / "progress.csv", newline="") as f:
            rows = {int(r["iteration"]): r for r in csv.DictReader(f)}
        cells = []
        for i in AT:
            r = rows.get(i)
            cells.append("—" if r is None or r["success_rate"] == "" else
                         f"{100 * float(r['success_rate']):.0f} % / {float(r['return_mean']):.0f} / "
                         f"{float(r['episode_length_mean']) / 10:.1f}")
        print(f"| {settings['encoder']} | {settings['goals']} | {settings['reward_form'] or 'paper'} | "
              + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
