"""``multientity train ... --stage2-iterations N`` (multientity/two_stage.py): one command for a
run in two stages, equal to the two separate commands, resumable, with clear errors."""

import csv
import json
import shutil

import numpy as np
import pytest

from multientity import cli

BASE = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
        "--robots", "1-2", "--goals", "1", "--terrain", "open", "--seed", "3"]
SMALL = BASE + ["--validate-every", "2", "--validate-episodes", "1"]
STAGE2 = ["--stage2-iterations", "2", "--stage2-reward-form", "potential", "--stage2-gamma", "0.995",
          "--stage2-learning-rate", "1e-4"]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _error_line(capsys, argv):
    capsys.readouterr()
    assert cli.main(argv) == 2
    return capsys.readouterr().err


def test_the_capped_forms_budget_is_stored_with_its_stage_only(tmp_path, capsys):
    """--distance-cap-s goes into the env options of the stage in the capped form (so evaluation
    rebuilds that reward), not into a stage 2 in another form; without the capped form it is an error."""
    out = tmp_path / "cap"
    assert cli.main(["train", "navigation", "--iterations", "1", *BASE, "--reward-form", "capped",
                     "--distance-cap-s", "2", "--stage2-iterations", "1", "--stage2-reward-form", "potential",
                     "--out", str(out)]) == 0
    stage1 = json.loads((out / "stage1" / "run.json").read_text())["env_options"]
    stage2 = json.loads((out / "stage2" / "run.json").read_text())["env_options"]
    assert stage1["reward_form"] == "capped" and stage1["distance_cap_s"] == 2.0
    assert stage2["reward_form"] == "potential" and "distance_cap_s" not in stage2
    # the capped form is navigation's default, so the budget needs no --reward-form
    plain = tmp_path / "plain"
    assert cli.main(["train", "navigation", "--iterations", "1", *BASE, "--distance-cap-s", "2",
                     "--out", str(plain)]) == 0
    assert json.loads((plain / "run.json").read_text())["env_options"]["distance_cap_s"] == 2.0
    for bad, msg in ((["--reward-form", "paper", "--distance-cap-s", "2"],
                      "--distance-cap-s: only with --reward-form capped"),
                     (["--reward-form", "capped", "--distance-cap-s", "0"], "--distance-cap-s must be > 0")):
        err = _error_line(capsys, ["train", "navigation", "--iterations", "1", *BASE, *bad,
                                   "--out", str(tmp_path / "bad")])
        assert msg in err, bad


def test_two_stages_equal_the_two_separate_commands_and_merge_end_to_end(tmp_path):
    out = tmp_path / "two"
    assert cli.main(["train", "navigation", "--iterations", "2", *SMALL, *STAGE2, "--out", str(out)]) == 0
    # the same two stages as separate commands
    one, two = tmp_path / "one", tmp_path / "one_then"
    assert cli.main(["train", "navigation", "--iterations", "2", *SMALL, "--out", str(one)]) == 0
    assert cli.main(["train", "navigation", "--iterations", "2", *SMALL, "--reward-form", "potential",
                     "--gamma", "0.995", "--learning-rate", "1e-4", "--init-policy", str(one / "policy.npz"),
                     "--out", str(two)]) == 0
    for a, b in ((out / "stage1", one), (out / "stage2", two), (out, two)):
        pa, pb = np.load(a / "policy.npz"), np.load(b / "policy.npz")
        keys = [k for k in pa.files if pa[k].dtype.kind == "f"]
        assert keys and all(np.array_equal(pa[k], pb[k]) for k in keys), a
    stage2 = json.loads((out / "stage2" / "run.json").read_text())
    assert stage2["env_options"]["reward_form"] == "potential" and stage2["settings"]["gamma"] == 0.995
    assert stage2["settings"]["learning_rate"] == 1e-4
    stage1 = json.loads((out / "stage1" / "run.json").read_text())
    assert stage1["env_options"]["reward_form"] == "capped" and stage1["settings"]["gamma"] is None  # the default
    top = json.loads((out / "run.json").read_text())
    assert top["stages"][1]["changed"] == {"reward_form": "potential", "gamma": 0.995, "learning_rate": 1e-4}
    # end to end: stage 2's counters continue stage 1's last row
    prog, p1, p2 = (_rows(f / "progress.csv") for f in (out, out / "stage1", out / "stage2"))
    assert [r["iteration"] for r in prog] == ["1", "2", "3", "4"] and [r["stage"] for r in prog] == ["1", "1", "2", "2"]
    assert int(prog[3]["agent_steps"]) == int(p1[-1]["agent_steps"]) + int(p2[-1]["agent_steps"])
    assert float(prog[2]["time_s"]) == pytest.approx(float(p1[-1]["time_s"]) + float(p2[0]["time_s"]))
    val = _rows(out / "validation.csv")
    assert [r["iteration"] for r in val] == ["2", "4"]
    v2 = _rows(out / "stage2" / "validation.csv")[0]
    assert val[1]["success_rate"] == v2["success_rate"] and val[1]["stage"] == "2"
    assert float(val[1]["time_s"]) == pytest.approx(float(p1[-1]["time_s"]) + float(v2["time_s"]))
    assert (out / "learning_curves.png").stat().st_size > 0
    # the navigation report reads OUT/ as one run whose final checkpoint ships
    import argparse
    from multientity import cmd_reproduce
    args = argparse.Namespace(logs=str(tmp_path / "no_logs"), gee_run=str(out), gee=str(out / "policy.npz"),
                              concat=str(out / "policy.npz"))
    text = "\n".join(cmd_reproduce._curve_sections(args))
    assert "Check: gee ships iteration 2; its training log ends at iteration 2." in text
    text = "\n".join(cmd_reproduce._training_section(args))
    assert "| gee | 4 |" in text and "two stages in one command" in text
    assert "reward_form potential, gamma 0.995, learning_rate 0.0001" in text


def test_a_two_stage_run_resumes_where_it_stopped(tmp_path, capsys):
    """Both ways a run can stop in stage 2: with a checkpoint (resumed from it; navigation cannot save
    its episodes in flight, so not bit for bit) and before its first (started afresh from stage 1's
    policy: bit for bit the uninterrupted run)."""
    small = BASE
    out, full = tmp_path / "two", tmp_path / "full"
    for folder in (full, out):
        assert cli.main(["train", "navigation", "--iterations", "2", *small, *STAGE2, "--out", str(folder)]) == 0

    def same_as_full():
        pa, pb = np.load(out / "policy.npz"), np.load(full / "policy.npz")
        return all(np.array_equal(pa[k], pb[k]) for k in pa.files if pa[k].dtype.kind == "f")
    # stopped after stage 2's first iteration (the adaptive schedule does not depend on the length)
    assert cli.main(["train", "navigation", "--iterations", "1", *small, "--reward-form", "potential",
                     "--gamma", "0.995", "--learning-rate", "1e-4", "--init-policy",
                     str(out / "stage1" / "policy.npz"), "--overwrite", "--out", str(out / "stage2")]) == 0
    (out / "policy.npz").unlink()
    capsys.readouterr()
    with pytest.warns(UserWarning, match="cannot save its episodes in flight"):
        assert cli.main(["train", "navigation", "--resume", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "stage 1: done" in said and "(resumed)" in said and (out / "policy.npz").is_file()
    assert [r["stage"] for r in _rows(out / "progress.csv")] == ["1", "1", "2", "2"]
    # stopped before stage 2's first checkpoint
    shutil.rmtree(out / "stage2")
    (out / "policy.npz").unlink()
    assert cli.main(["train", "navigation", "--resume", "--out", str(out)]) == 0
    assert "stage 2 of 2" in capsys.readouterr().out and same_as_full()
    assert [r["iteration"] for r in _rows(out / "progress.csv")] == ["1", "2", "3", "4"]
    # a finished run trains nothing more; its stages keep their lengths and settings
    assert cli.main(["train", "navigation", "--resume", "--out", str(out)]) == 0
    assert "stage 2: done" in capsys.readouterr().out
    err = _error_line(capsys, ["train", "navigation", "--resume", "--stage2-iterations", "5", "--out", str(out)])
    assert "--stage2-iterations 5 (the run has 2)" in err
    err = _error_line(capsys, ["train", "navigation", "--resume", "--envs", "5", "--out", str(out)])
    assert "--envs 5 (the run has 2)" in err


def test_resume_keeps_a_finished_stage_whose_checkpoint_was_removed(tmp_path, capsys):
    """The report folders keep a stage's policy.npz and logs, not its checkpoint: --resume on such a
    copy trains stage 2 from that policy and leaves it alone; a stage-1 policy short of its last
    iteration with no checkpoint is a clear error, not a silent restart that deletes it."""
    out = tmp_path / "run"
    assert cli.main(["train", "navigation", "--iterations", "2", *BASE, *STAGE2, "--out", str(out)]) == 0
    (out / "stage1" / "checkpoint.npz").unlink()
    shutil.rmtree(out / "stage2")
    (out / "policy.npz").unlink()
    kept = (out / "stage1" / "policy.npz").read_bytes()
    assert cli.main(["train", "navigation", "--resume", "--out", str(out)]) == 0
    assert (out / "stage1" / "policy.npz").read_bytes() == kept
    assert [r["stage"] for r in _rows(out / "progress.csv")] == ["1", "1", "2", "2"]
    assert (out / "policy.npz").read_bytes() == (out / "stage2" / "policy.npz").read_bytes()
    short = tmp_path / "short"
    assert cli.main(["train", "navigation", "--iterations", "2", *BASE, *STAGE2, "--out", str(short)]) == 0
    run = json.loads((short / "run.json").read_text())
    run["stages"][0]["iterations"] = run["settings"]["iterations"] = 3      # as if stopped at 2 of 3
    (short / "run.json").write_text(json.dumps(run))
    (short / "stage1" / "checkpoint.npz").unlink()
    err = _error_line(capsys, ["train", "navigation", "--resume", "--out", str(short)])
    assert "holds a policy.npz at iteration 2 of 3 but no checkpoint.npz" in err
    assert (short / "stage1" / "policy.npz").is_file()


@pytest.mark.parametrize("extra, message", [
    (["--stage2-iterations", "-1"], "--stage2-iterations must be >= 0"),
    (["--stage2-gamma", "0.995"], "only with --stage2-iterations"),
    (["--stage2-iterations", "2", "--minutes", "5"], "--minutes: not with --stage2-iterations"),
    (["--stage2-iterations", "2", "--envs", "0"], "--envs and --steps-per-env must be >= 1"),
    (["--stage2-iterations", "2", "--resume", "--overwrite"], "exclude each other"),
])
def test_two_stage_bad_options_are_clear_errors(tmp_path, capsys, extra, message):
    err = _error_line(capsys, ["train", "navigation", "--iterations", "1", *SMALL, *extra,
                               "--out", str(tmp_path / "bad")])
    assert message in err
    bad = tmp_path / "bad"
    assert not bad.exists() or not any(bad.iterdir())      # a refused command leaves nothing to --resume


def test_two_stage_folder_guard_and_soccer_reward_form(tmp_path, capsys):
    out = tmp_path / "two"
    assert cli.main(["train", "navigation", "--iterations", "1", *SMALL, "--out", str(out)]) == 0
    err = _error_line(capsys, ["train", "navigation", "--iterations", "1", *SMALL, *STAGE2, "--out", str(out)])
    assert "already holds files" in err
    err = _error_line(capsys, ["train", "navigation", "--resume", "--stage2-iterations", "2", "--out", str(out)])
    assert "no two-stage run" in err
    err = _error_line(capsys, ["train", "soccer", "--iterations", "1", "--stage2-iterations", "1",
                               "--stage2-reward-form", "potential", "--out", str(tmp_path / "s")])
    assert "--stage2-reward-form: only for navigation and packing" in err
