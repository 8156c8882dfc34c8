"""Would averaging a run's recent parameters hold its validation? An offline check on saved snapshots.

    python reports/navigation/learner/round11/snapshot_average.py RUN [RUN ...] [--window 3]

For every validation snapshot ``RUN/snapshots/it_<i>.npz`` (or, for a two-stage run, those of
``RUN/stage1/`` then ``RUN/stage2/``), the policy whose parameters are the mean of that snapshot and
the ``window - 1`` before it is scored as training's validation scores a snapshot: 50 cross-corridor
episodes, seeds 5000 + k, Beta-mean actions (``multientity.cmd_train.cross_corridor_validation``,
whose other two settings are scored too and not printed). The raw snapshot's own validation is read
from the run's ``validation.csv``. Prints one markdown table per run, then per run whether each curve
holds >= 90 % after its first >= 90 % (``multientity.cmd_compare_runs.curve_stats``).
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib

import numpy as np

from multientity.cmd_compare_runs import curve_stats
from multientity.cmd_train import cross_corridor_validation
from rl import load_policy


def snapshots(run: pathlib.Path):
    """(iteration counted over the whole run, path) of every snapshot, in order."""
    stages = [f for f in (run / "stage1", run / "stage2") if f.is_dir()] or [run]
    out, offset = [], 0
    for folder in stages:
        paths = sorted((folder / "snapshots").glob("it_*.npz"))
        out += [(offset + int(p.stem[3:]), p) for p in paths]
        offset += int(json.loads((folder / "run.json").read_text())["settings"]["iterations"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--window", type=int, default=3, help="snapshots averaged (the current one and those before)")
    args = ap.parse_args()
    for run in map(pathlib.Path, args.runs):
        raw = {int(float(r["iteration"])): float(r["success_rate"]) for r in csv.DictReader(open(run / "validation.csv"))}
        snaps = snapshots(run)
        stage1 = json.loads(((run / "stage1") if (run / "stage1").is_dir() else run).joinpath("run.json").read_text())
        validate = cross_corridor_validation(stage1["env_options"], 50, 5000)
        print(f"\n{run} (window {args.window}):\n\n| iteration | snapshot | mean of the last {args.window} |\n|---|---|---|")
        curve_raw, curve_avg = [], []
        for k, (it, path) in enumerate(snaps):
            if k + 1 < args.window:
                continue
            policies = [load_policy(p) for _, p in snaps[k + 1 - args.window:k + 1]]
            avg = policies[-1]
            for name, v in avg.ac.params.items():
                v[...] = np.mean([q.ac.params[name].astype(np.float64) for q in policies], axis=0)
            s = validate(avg)["success_rate"]
            curve_raw.append({"iteration": it, "minutes": 0.0, "agent_steps": 0, "success": raw[it]})
            curve_avg.append({"iteration": it, "minutes": 0.0, "agent_steps": 0, "success": s})
            print(f"| {it} | {100 * raw[it]:.0f} % | {100 * s:.0f} % |", flush=True)
        for name, curve in (("snapshot", curve_raw), ("mean", curve_avg)):
            st = curve_stats(curve, 0.9)
            print(f"\n{name}: held >= 90 % after the first: {st['held']}; lowest after: "
                  + ("never reached" if st["low_after_first"] is None else f"{100 * st['low_after_first']:.0f} %"))


if __name__ == "__main__":
    main()
