"""multientity compare-runs: per-seed statistics of validation curves, on constructed curves."""

import csv

import pytest

from multientity import cli
from multientity.cmd_compare_runs import curve_stats, every_minutes, parse_recipe, read_curve


def _write(path, successes, minutes_col="time_s"):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["iteration", "agent_steps", minutes_col, "success_rate"])
        w.writeheader()
        for k, s in enumerate(successes):
            w.writerow({"iteration": 100 * (k + 1), "agent_steps": 250_000 * (k + 1),
                        minutes_col: 300 * (k + 1) if minutes_col == "time_s" else 5 * (k + 1),
                        "success_rate": s})
    return path


def test_curve_stats_first_held_and_lowest_after_first(tmp_path):
    rows = read_curve(_write(tmp_path / "a.csv", [0.2, 0.92, 0.95, 0.88, 0.97]))
    st = curve_stats(rows, 0.9)
    assert st["last"] == 0.97 and st["best"] == 0.97
    assert st["first_minutes"] == 10.0 and st["first_agent_steps"] == 500_000
    assert st["held"] is False and st["low_after_first"] == 0.88          # one dip below 90 % counts
    held = curve_stats(read_curve(_write(tmp_path / "b.csv", [0.5, 0.9, 0.91], "training_min")), 0.9)
    assert held["held"] is True and held["first_minutes"] == 10.0
    never = curve_stats(read_curve(_write(tmp_path / "c.csv", [0.1, 0.2])), 0.9)
    assert never["first_minutes"] is None and never["held"] is False
    late = curve_stats(read_curve(_write(tmp_path / "d.csv", [0.1, 0.95])), 0.9)
    assert late["held"] is True and late["first_is_last"] is True and held["first_is_last"] is False
    out = tmp_path / "late.md"
    assert cli.main(["compare-runs", f"r={tmp_path / 'd.csv'},{tmp_path / 'b.csv'}", "--out", str(out)]) == 0
    assert "| 2 of 2 (1 only at the last snapshot) |" in out.read_text()


def test_compare_runs_writes_table_and_plot_and_rejects_bad_input(tmp_path, capsys):
    (tmp_path / "run1").mkdir()
    _write(tmp_path / "run1" / "validation.csv", [0.5, 0.95, 0.96])
    _write(tmp_path / "run2.csv", [0.4, 0.93, 0.86])
    out = tmp_path / "cmp" / "table.md"
    assert cli.main(["compare-runs", f"new={tmp_path / 'run1'},{tmp_path / 'run2.csv'}",
                     "--out", str(out)]) == 0
    text = out.read_text()
    assert "| new | 2 | 3, 3 | 86 / 91 / 96 |" in text and "1 of 2" in text
    assert out.with_suffix(".png").stat().st_size > 1000
    with pytest.raises(ValueError, match="LABEL=RUN"):
        parse_recipe("no-label")
    with pytest.raises(ValueError, match="validation.csv"):
        read_curve(tmp_path / "missing")
    (tmp_path / "empty.csv").write_text("iteration,agent_steps,time_s,success_rate\n")
    with pytest.raises(ValueError, match="no validation rows"):
        read_curve(tmp_path / "empty.csv")


def test_training_at_tabulates_progress_rows_and_lists_runs_without_validation(tmp_path, capsys):
    """--training-at: success, level and return at the named iterations (the last row of a
    replayed iteration counts); a run stopped before its first validation is listed there only."""
    def progress(folder, rows):
        folder.mkdir()
        with open(folder / "progress.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["iteration", "success_rate", "level_mean", "return_mean"])
            w.writeheader()
            for it, s, lv, r in rows:
                w.writerow({"iteration": it, "success_rate": s, "level_mean": lv, "return_mean": r})
    progress(tmp_path / "a", [(25, 0.2, 0.1, 50.0), (50, 0.1, 0.5, 40.0), (50, 0.4, 0.9, 59.4)])
    _write(tmp_path / "a" / "validation.csv", [0.62])
    progress(tmp_path / "b", [(25, 0.0, 0.0, 43.0)])                   # stopped before validation
    out = tmp_path / "t.md"
    assert cli.main(["compare-runs", f"x={tmp_path / 'a'}", f"y={tmp_path / 'b'}", "--training-at", "25,50",
                     "--out", str(out)]) == 0
    text = out.read_text()
    assert f"| x | `{tmp_path / 'a'}` | 20 %, L 0.1, R 50 | 40 %, L 0.9, R 59 |" in text
    assert f"| y | `{tmp_path / 'b'}` | 0 %, L 0.0, R 43 | - |" in text
    assert "| y | 1 |" not in text                                     # not in the validation table
    capsys.readouterr()
    for bad in ("x", "0,5", ","):
        assert cli.main(["compare-runs", f"x={tmp_path / 'a'}", "--training-at", bad, "--out", str(out)]) == 2
        assert "--training-at" in capsys.readouterr().err
    assert cli.main(["compare-runs", f"y={tmp_path / 'b'}", "--training-at", "25", "--out", str(out)]) == 2
    assert "no run has validation rows" in capsys.readouterr().err


def test_metric_reads_the_sampled_column_and_skips_rows_without_it(tmp_path):
    path = tmp_path / "v.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["iteration", "agent_steps", "time_s", "success_rate",
                                          "success_rate_sampled"])
        w.writeheader()
        w.writerow({"iteration": 100, "agent_steps": 1, "time_s": 60, "success_rate": 0.1,
                    "success_rate_sampled": ""})                         # before the column existed
        w.writerow({"iteration": 200, "agent_steps": 2, "time_s": 120, "success_rate": 0.2,
                    "success_rate_sampled": 0.9})
    assert [r["success"] for r in read_curve(path)] == [0.1, 0.2]
    assert [(r["iteration"], r["success"]) for r in read_curve(path, metric="success_rate_sampled")] == [(200, 0.9)]
    out = tmp_path / "t.md"
    assert cli.main(["compare-runs", f"x={path}", "--metric", "success_rate_sampled", "--out", str(out)]) == 0
    assert "sampled actions, column `success_rate_sampled`" in out.read_text()


def test_the_demo_setting_metric_is_named_as_what_it_scores(tmp_path):
    path = tmp_path / "v.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["iteration", "agent_steps", "time_s", "success_rate", "demo_success_rate"])
        w.writeheader()
        w.writerow({"iteration": 100, "agent_steps": 1, "time_s": 60, "success_rate": 0.1, "demo_success_rate": 0.7})
    out = tmp_path / "t.md"
    assert cli.main(["compare-runs", f"x={path}", "--metric", "demo_success_rate", "--out", str(out)]) == 0
    text = out.read_text()
    assert "the demo's setting, Beta-mean actions, column `demo_success_rate`" in text and "sampled" not in text


def test_every_minutes_keeps_the_first_snapshot_of_each_period_and_the_last(tmp_path, capsys):
    """Snapshots every 1.2 min judged every 5 min: those at 6.0, 10.8, 15.6 min and the last (16.8);
    a dip at 8.4 min is unseen there, so the run holds on that view and not on every snapshot."""
    path = tmp_path / "v.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["iteration", "agent_steps", "time_s", "success_rate"])
        w.writeheader()
        for k, s in enumerate([0.1, 0.3, 0.5, 0.92, 0.95, 0.9, 0.8, 0.96, 0.94, 0.98, 0.9, 0.92, 0.96, 0.94], 1):
            w.writerow({"iteration": 100 * k, "agent_steps": 250_000 * k, "time_s": 72 * k, "success_rate": s})
    rows = read_curve(path)
    kept = every_minutes(rows, 5)
    assert [r["iteration"] for r in kept] == [500, 900, 1300, 1400]
    assert curve_stats(rows, 0.9)["held"] is False and curve_stats(kept, 0.9)["held"] is True
    assert curve_stats(kept, 0.9)["first_minutes"] == 6.0
    out = tmp_path / "t.md"
    assert cli.main(["compare-runs", f"r={path}", "--every-minutes", "5", "--out", str(out)]) == 0
    text = out.read_text()
    assert "every 5 minutes of training" in text and text.count("| r | 1 |") == 2
    assert "| r | 1 | 4 |" in text and "| 1 of 1 |" in text and "| 0 of 1 |" in text
    capsys.readouterr()
    assert cli.main(["compare-runs", f"r={path}", "--every-minutes", "0", "--out", str(out)]) == 2
    assert "--every-minutes must be > 0" in capsys.readouterr().err
    with pytest.raises(ValueError, match="every-minutes"):
        every_minutes(rows, -1)
