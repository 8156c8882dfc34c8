"""The console command: help lists what exists; gradcheck passes."""

import pathlib
import subprocess
import sys

from multientity import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_help_lists_available_subcommands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for name in cli.available_subcommands():
        assert name in out


def test_gradcheck_subcommand_passes(capsys):
    assert cli.main(["gradcheck", "--seed", "3"]) == 0
    assert "all gradients agree" in capsys.readouterr().out


def test_console_script_entry_point_and_bad_command():
    proc = subprocess.run([sys.executable, "-m", "multientity.cli", "no-such-command"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr


def test_demo_runs_and_writes_a_gif(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "success:" in out and "completion time" in out
    assert (tmp_path / "episode.gif").stat().st_size > 1000


def test_demo_refuses_a_bad_checkpoint(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a checkpoint")
    import pytest
    with pytest.raises(ValueError, match="truncated or corrupted"):
        cli.main(["demo", "--checkpoint", str(bad), "--no-gif", "--out", str(tmp_path)])


def test_eval_several_checkpoints_writes_one_csv_row_each(tmp_path, capsys):
    import csv
    ckpt = str(ROOT / "checkpoints" / "navigation_gee.npz")
    table = tmp_path / "rows.csv"
    assert cli.main(["eval", ckpt, "greedy", "--terrain", "open", "--robots", "1", "--goals", "1",
                     "--episodes", "2", "--out", str(tmp_path / "ev"), "--csv", str(table)]) == 0
    rows = list(csv.DictReader(table.open()))
    assert [r["agent"] for r in rows] == [ckpt, "greedy"]
    assert int(rows[0]["iteration"]) > 0 and float(rows[0]["training_min"]) > 0   # from the checkpoint spec
    assert rows[1]["iteration"] == ""                                            # the baseline has none
    for r in rows:
        assert r["episodes"] == "2" and 0.0 <= float(r["success_rate"]) <= 1.0
        assert float(r["ci95_low"]) <= float(r["success_rate"]) <= float(r["ci95_high"])
    assert (tmp_path / "ev" / "00_navigation_gee" / "eval.json").is_file()
    assert (tmp_path / "ev" / "01_greedy" / "eval.json").is_file()
    assert rows[1]["train_env_options"] == "{}"


def test_eval_refuses_a_checkpoint_of_another_task(tmp_path):
    import pytest
    with pytest.raises(ValueError, match="a policy for task 'centroid', not navigation"):
        cli.main(["eval", str(ROOT / "checkpoints" / "centroid_gee.npz"), "--episodes", "1", "--out", str(tmp_path)])
