"""The console command: help lists what exists; gradcheck passes."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

from multientity import cli
from rl import load_policy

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
    assert cli.main(["demo", "--out", str(tmp_path), "--episodes", "4"]) == 0
    out = capsys.readouterr().out
    assert "success:" in out and "completion time" in out
    assert "over 4 episodes (seeds 0-3, one batch): success" in out
    assert (tmp_path / "episode.gif").stat().st_size > 1000


def test_demo_success_rate_counts_the_seeded_episodes(tmp_path, capsys):
    """The batch's success rate equals that of the same seeds played one by one (the first
    episode is the GIF's); --episodes 0 skips it; a negative count is a user error."""
    from multientity.evaluation import make_agent, run_episodes, summarize
    assert cli.main(["demo", "--no-gif", "--out", str(tmp_path), "--episodes", "3", "--seed", "7"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if "over 3 episodes" in ln][0]
    env, policy, _ = make_agent(str(ROOT / "checkpoints" / "navigation_gee.npz"),
                                dict(n_robots=3, n_goals=5, terrain="open", record=False))
    s = summarize(run_episodes(env, policy, 3, 7))
    assert f"success {s['success_rate']:.1%}" in line
    assert cli.main(["demo", "--no-gif", "--out", str(tmp_path), "--episodes", "0"]) == 0
    assert "episodes (seeds" not in capsys.readouterr().out
    assert "--episodes must be >= 0" in _error_line(capsys, ["demo", "--no-gif", "--episodes", "-1",
                                                             "--out", str(tmp_path)])


def test_demo_refuses_a_bad_checkpoint(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a checkpoint")
    assert cli.main(["demo", "--checkpoint", str(bad), "--no-gif", "--out", str(tmp_path)]) == 2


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


def test_eval_refuses_a_checkpoint_of_another_task(tmp_path, capsys):
    assert cli.main(["eval", str(ROOT / "checkpoints" / "centroid_gee.npz"), "--episodes", "1",
                     "--out", str(tmp_path)]) == 2
    assert "a policy for task 'centroid', not navigation" in capsys.readouterr().err


def _error_line(capsys, argv):
    """Run the command; it must fail with exit 2 and exactly one line on stderr, no traceback."""
    code = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (argv, err)
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"multientity {argv[0]}: error: "), err
    return err


def test_user_errors_are_one_line_with_exit_2(tmp_path, capsys):
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    centroid = str(ROOT / "checkpoints" / "centroid_gee.npz")
    gee_ckpt = str(ROOT / "checkpoints" / "navigation_gee.npz")
    readonly = tmp_path / "ro"
    readonly.mkdir()
    readonly.chmod(0o500)
    cases = [
        (["demo", "--checkpoint", str(text), "--no-gif", "--out", str(tmp_path / "d")], "another kind of file"),
        (["demo", "--checkpoint", str(empty), "--no-gif", "--out", str(tmp_path / "d")], "not a readable"),
        (["render", centroid, "--out", str(tmp_path / "r")], "not navigation"),
        (["eval", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "e")], "no such checkpoint"),
        (["eval", gee_ckpt, "--terrain", "moon", "--episodes", "1", "--out", str(tmp_path / "e")], "terrain"),
        (["eval", gee_ckpt, "--episodes", "0", "--out", str(tmp_path / "e")], "--episodes"),
        (["eval", gee_ckpt, "--robots", "0", "--episodes", "1", "--out", str(tmp_path / "e")], "n_robots"),
        (["baseline", "--goals", "0", "--episodes", "1", "--out", str(tmp_path / "b")], "n_goals"),
        (["train", "navigation", "--minutes", "0", "--out", str(tmp_path / "t")], "--minutes"),
        (["train", "navigation", "--envs", "0", "--out", str(tmp_path / "t")], "--envs"),
        (["demo", "--no-gif", "--out", str(text / "sub")], "not a writable folder"),     # under a file
    ]
    if os.geteuid() != 0:                      # root writes anywhere: the check cannot fail there
        cases.append((["demo", "--no-gif", "--out", str(readonly / "sub")], "not a writable folder"))
    for argv, needle in cases:
        assert needle in _error_line(capsys, argv), argv


def test_debug_shows_the_traceback(tmp_path):
    import pytest
    with pytest.raises(ValueError, match="--episodes"):
        cli.main(["--debug", "eval", str(ROOT / "checkpoints" / "navigation_gee.npz"), "--episodes", "0",
                  "--out", str(tmp_path)])


def test_train_folder_guard_resume_checks_and_replay_note(tmp_path, capsys):
    out = str(tmp_path / "run")
    small = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
             "--robots", "1-2", "--goals", "1", "--terrain", "open", "--out", out]
    assert cli.main(["train", "navigation", "--iterations", "1"] + small) == 0
    capsys.readouterr()
    err = _error_line(capsys, ["train", "navigation", "--iterations", "1"] + small)
    assert "already holds files" in err and "--overwrite" in err
    err = _error_line(capsys, ["train", "navigation", "--iterations", "2", "--resume", "--encoder", "concat",
                               "--out", out])
    assert "--encoder 'concat' (the run has 'gee')" in err
    assert cli.main(["train", "navigation", "--iterations", "2", "--resume", "--out", out]) == 0
    assert "resuming" in capsys.readouterr().out
    assert cli.main(["train", "navigation", "--iterations", "1", "--overwrite"] + small) == 0
    err = _error_line(capsys, ["train", "navigation", "--iterations", "3", "--resume",
                               "--out", str(tmp_path / "none")])
    assert "holds no run" in err
    # the own shaping credit: stored with the run, a run-defining option on resume
    own = str(tmp_path / "own")
    assert cli.main(["train", "navigation", "--iterations", "1", "--shaping-credit", "own"]
                    + small[:-1] + [own]) == 0
    import json
    assert json.loads(open(own + "/run.json").read())["env_options"]["shaping_credit"] == "own"
    err = _error_line(capsys, ["train", "navigation", "--iterations", "2", "--resume", "--shaping-credit", "team",
                               "--out", own])
    assert "--shaping-credit 'team' (the run has 'own')" in err
    err = _error_line(capsys, ["train", "navigation", "--iterations", "1", "--shaping-credit", "own",
                               "--shaping-target", "goals"] + small[:-1] + [str(tmp_path / "own2")])
    assert "per-robot shaping_target" in err


def test_resume_keeps_the_runs_validation_unless_told_otherwise(tmp_path, capsys):
    """A resumed run validates as its run.json says (a resume that silently dropped validation
    would leave a gap in validation.csv); an explicit --validate-every still wins."""
    out = tmp_path / "run"
    small = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
             "--robots", "1-2", "--goals", "1", "--terrain", "open", "--validate-every", "1",
             "--validate-episodes", "1", "--out", str(out)]
    assert cli.main(["train", "navigation", "--iterations", "1"] + small) == 0
    assert cli.main(["train", "navigation", "--iterations", "2", "--resume", "--out", str(out)]) == 0
    rows = (out / "validation.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2"]
    assert cli.main(["train", "navigation", "--iterations", "4", "--resume", "--validate-every", "3",
                     "--out", str(out)]) == 0
    rows = (out / "validation.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]      # every 3rd, and the end
    capsys.readouterr()


def test_report_commands_write_under_runs_unless_told_to_update_the_shipped_reports(tmp_path, monkeypatch, capsys):
    """A quick look (`compare-mpc --trials 1`) must not overwrite the committed reports/."""
    shipped = (ROOT / "reports" / "centroid.md").read_bytes()
    monkeypatch.chdir(tmp_path)
    assert cli.main(["compare-mpc", "--trials", "1", "--robots", "2", "--time-limit", "0.5", "--scaling",
                     "--no-gif"]) == 0
    assert (tmp_path / "runs" / "compare_mpc" / "centroid.md").is_file()
    assert (ROOT / "reports" / "centroid.md").read_bytes() == shipped
    for cmd in (["compare-mpc"], ["reproduce", "navigation"]):
        err = _error_line(capsys, cmd + ["--update-reports", "--out", str(tmp_path / "x")])
        assert "--out and --update-reports exclude each other" in err, cmd


def test_compare_mpc_spread_adds_the_other_checkpoints_rl_rows_and_refuses_a_wrong_task(tmp_path, capsys):
    out = tmp_path / "cmp"
    other = ROOT / "reports" / "centroid" / "previous_450" / "policy.npz"
    assert cli.main(["compare-mpc", "--trials", "2", "--robots", "2", "--time-limit", "0.5", "--scaling",
                     "--no-gif", "--spread", str(other), "--out", str(out)]) == 0
    report = (out / "centroid.md").read_text()
    assert "## Seed spread" in report and "`reports/centroid/previous_450/policy.npz`" in report
    assert "--spread reports/centroid/previous_450/policy.npz" in report
    line = next(x for x in report.splitlines() if x.startswith("Successes out of 2 over these 2 checkpoints"))
    lo, med, hi = (float(v) for v in line.split("2 robots ")[1].split(" / "))
    assert 0 <= lo <= med <= hi <= 2
    bad = tmp_path / "bad"
    err = _error_line(capsys, ["compare-mpc", "--spread", str(ROOT / "checkpoints" / "navigation_gee.npz"),
                               "--out", str(bad)])
    assert "compare-mpc needs a centroid policy" in err and not bad.exists()


def test_train_packing_stores_its_task_options(tmp_path):
    import json
    out = tmp_path / "pack"
    assert cli.main(["train", "packing", "--iterations", "1", "--envs", "2", "--steps-per-env", "8",
                     "--num-mini-batches", "2", "--num-learning-epochs", "1", "--robots", "1-2", "--boxes", "2",
                     "--out", str(out)]) == 0
    opts = json.loads((out / "run.json").read_text())["env_options"]
    assert opts["n_boxes"] == 2 and opts["curriculum"] is True and opts["reward_form"] == "potential"
    assert opts["reward_gamma"] == 0.99
    assert (out / "policy.npz").is_file()


def test_train_packing_validates_on_4_by_4_full_range_and_centroid_refuses(tmp_path, capsys):
    import csv
    out = tmp_path / "pack"
    assert cli.main(["train", "packing", "--iterations", "2", "--envs", "2", "--steps-per-env", "8",
                     "--num-mini-batches", "2", "--num-learning-epochs", "1", "--validate-every", "2",
                     "--validate-episodes", "2", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert len(rows) == 1 and rows[0]["iteration"] == "2"
    assert {"success_rate", "boxes_in_site_fraction", "completion_time_mean_s", "success_rate_sampled",
            "boxes_in_site_fraction_sampled"} <= set(rows[0])
    assert 0.0 <= float(rows[0]["boxes_in_site_fraction"]) <= 1.0
    assert (out / "snapshots" / "it_000002.npz").is_file()
    capsys.readouterr()
    assert cli.main(["train", "centroid", "--iterations", "1", "--validate-every", "1",
                     "--out", str(tmp_path / "c")]) == 2
    assert "navigation, packing and soccer only" in capsys.readouterr().err


def test_train_centroid_stores_its_reward_options_and_compare_mpc_drops_them(tmp_path, capsys):
    """--terminate-on-collision, --collision-margin, --collision-credit, --time-limit and --reward-scale
    are centroid training options (stored in run.json and the policy); compare-mpc runs every trial to its time limit
    without them; other tasks refuse them."""
    import json
    from multientity.cmd_compare_mpc import _centroid_policy
    out = tmp_path / "cen"
    assert cli.main(["train", "centroid", "--iterations", "1", "--envs", "2", "--steps-per-env", "8",
                     "--num-mini-batches", "2", "--num-learning-epochs", "1", "--robots", "2",
                     "--terminate-on-collision", "--reward-scale", "collision=-50", "--collision-margin", "0.2",
                     "--collision-credit", "own", "--collision-shape", "ramp", "--time-limit", "15",
                     "--comm-radius", "4", "--out", str(out)]) == 0
    opts = json.loads((out / "run.json").read_text())["env_options"]
    assert opts["terminate_on_collision"] is True and opts["reward_scales"] == {"collision": -50.0}
    assert opts["collision_margin"] == 0.2 and opts["collision_credit"] == "own" and opts["time_limit_s"] == 15.0
    assert opts["collision_shape"] == "ramp" and opts["comm_radius"] == 4.0
    assert json.loads((out / "run.json").read_text())["settings"]["time_limit"] == 15.0
    _, env_opts = _centroid_policy(out / "policy.npz")
    assert not {"terminate_on_collision", "reward_scales", "collision_margin", "collision_credit",
                "collision_shape", "time_limit_s"} & set(env_opts)
    assert env_opts["comm_radius"] == 4.0            # what the policy sees is not training-only: compare-mpc keeps it
    # compare-mpc runs it (its own trial length) and marks the robot counts it never trained with
    assert cli.main(["compare-mpc", "--checkpoint", str(out / "policy.npz"), "--trials", "1", "--robots", "2", "3",
                     "--time-limit", "0.3", "--scaling", "--no-gif", "--out", str(tmp_path / "cmp")]) == 0
    rows = [x for x in (tmp_path / "cmp" / "centroid.md").read_text().splitlines() if x.startswith("| RL (GEE)")]
    assert rows[0].startswith("| RL (GEE) | 2 |") and rows[1].startswith("| RL (GEE) | 3 (unseen) |")
    for bad, msg in ((["packing", "--reward-scale", "collision=-5"], "--reward-scale: only for navigation"),
                     (["navigation", "--terminate-on-collision"], "--terminate-on-collision: only for centroid"),
                     (["soccer", "--collision-margin", "0.2"], "--collision-margin: only for centroid"),
                     (["navigation", "--collision-credit", "own"], "--collision-credit: only for centroid"),
                     (["soccer", "--time-limit", "15"], "--time-limit: only for centroid"),
                     (["navigation", "--collision-shape", "ramp"], "--collision-shape: only for centroid"),
                     (["centroid", "--collision-shape", "ramp"], "needs collision_margin > 0"),
                     (["centroid", "--time-limit", "0"], "time_limit_s must be"),
                     (["centroid", "--collision-margin", "-1"], "collision_margin must be"),
                     (["centroid", "--comm-radius", "0"], "comm_radius must be"),
                     (["soccer", "--comm-radius", "4"], "--comm-radius: only for centroid, navigation and packing"),
                     (["centroid", "--shaping-credit", "own"], "--shaping-credit: only for navigation"),
                     (["centroid", "--reward-scale", "bogus=1"], "unknown terms"),
                     (["navigation", "--ball-features"], "--ball-features: only for soccer"),
                     (["soccer", "--init-pad-entity-inputs"], "--init-pad-entity-inputs: only with --init-policy")):
        err = _error_line(capsys, ["train"] + bad + ["--iterations", "1", "--out", str(tmp_path / "bad")])
        assert msg in err, bad
    capsys.readouterr()


def test_train_soccer_self_play_logs_the_pool_and_validates_against_the_bot(tmp_path):
    import csv
    import json
    out = tmp_path / "soc"
    small = ["--envs", "2", "--steps-per-env", "16", "--num-mini-batches", "2", "--num-learning-epochs", "1"]
    assert cli.main(["train", "soccer", "--iterations", "2", "--validate-every", "2", "--validate-episodes", "2",
                     "--out", str(out)] + small) == 0
    rows = list(csv.DictReader(open(out / "progress.csv")))
    assert rows[-1]["pool_size"] == "1" and "pool_win_rate" in rows[-1]
    val = list(csv.DictReader(open(out / "validation.csv")))
    rates = [float(val[0][f"{o}_rate_bot"]) for o in ("win", "draw", "loss")]
    assert sum(rates) == pytest.approx(1.0) and float(val[0]["success_rate"]) == rates[0]
    still = [float(val[0][f"{o}_rate_still"]) for o in ("win", "draw", "loss")]   # 3 v 3 against still robots
    assert sum(still) == pytest.approx(1.0)
    opts = json.loads((out / "run.json").read_text())["env_options"]
    assert opts["n_opponents"] == [0, 3] and "opponent" not in opts
    # the unaware ablation stores its flags; a fixed opponent is an env option
    out2 = tmp_path / "unaware"
    assert cli.main(["train", "soccer", "--iterations", "1", "--unaware", "--opponent", "bot",
                     "--out", str(out2)] + small) == 0
    opts = json.loads((out2 / "run.json").read_text())["env_options"]
    assert opts["observe_teammates"] is False and opts["observe_opponents"] is False and opts["opponent"] == "bot"


def test_a_command_that_fails_its_checks_leaves_no_folder(tmp_path, capsys):
    t0, c500 = tmp_path / "t0", tmp_path / "c500"
    assert "--iterations must be >= 1" in _error_line(capsys, ["train", "navigation", "--iterations", "0",
                                                         "--out", str(t0)])
    assert "n_robots must lie in" in _error_line(capsys, ["compare-mpc", "--robots", "500", "--out", str(c500)])
    assert not t0.exists() and not c500.exists()


def test_ctrl_c_says_what_was_saved_and_the_resume_works(tmp_path):
    """SIGINT during training: exit 130, one line naming the checkpoint's iteration and the
    command that continues; that command does continue the run."""
    import signal
    import time
    out = tmp_path / "run"
    small = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
             "--robots", "1-2", "--goals", "1", "--terrain", "open", "--checkpoint-every", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "multientity.cli", "train", "navigation", "--iterations", "100000"]
                            + small, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
                            # a suite started in the background (`cmd &`) inherits SIGINT ignored, and so
                            # would the child: give it the default disposition, as a terminal would
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.npz").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    line = [ln for ln in err.splitlines() if "interrupted" in ln][-1]
    assert line.startswith("multientity train: interrupted; the checkpoint in") and "--resume" in line, line
    it = int(line.split("is at iteration ")[1].split(";")[0])
    assert it >= 1
    assert cli.main(["train", "navigation", "--iterations", str(it + 1), "--resume", "--out", str(out)]) == 0
    rows = (out / "progress.csv").read_text().splitlines()
    assert rows[-1].split(",")[0] == str(it + 1)


def test_reproduce_soccer_plays_every_pairing_and_refuses_wrong_policies(tmp_path, capsys):
    import json
    small = ["--iterations", "1", "--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2",
             "--num-learning-epochs", "1", "--opponent", "still"]
    aware, unaware = tmp_path / "aware", tmp_path / "unaware"
    assert cli.main(["train", "soccer", "--out", str(aware)] + small) == 0
    assert cli.main(["train", "soccer", "--unaware", "--out", str(unaware)] + small) == 0
    a, u = str(aware / "policy.npz"), str(unaware / "policy.npz")
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "soccer", "--aware", a, "--unaware", u, "--matches", "1", "--no-gif",
                     "--out", str(out)]) == 0
    res = json.loads((out / "soccer" / "results.json").read_text())
    assert set(res["pairings"]) == {"aware_vs_unaware", "unaware_vs_aware", "aware_vs_bot", "unaware_vs_bot",
                                    "aware_vs_still", "unaware_vs_still"}
    both = res["aware_vs_unaware_both_roles"]
    assert both["matches"] == 2 and both["win"] + both["draw"] + both["loss"] == 2
    assert "86.4%" in (out / "soccer.md").read_text()
    # the header names every option that changes the report, so the line reruns it
    assert "`multientity reproduce soccer --matches 1 --no-gif`" in (out / "soccer.md").read_text()
    # both files are policy.npz: the header names their folders too
    assert "`aware/policy.npz` (aware) and `unaware/policy.npz` (unaware)" in (out / "soccer.md").read_text()
    assert both["decided"] == both["win"] + both["loss"]
    # the event search: one match per event, each row says whether and where it found one
    out2 = tmp_path / "rep2"
    assert cli.main(["reproduce", "soccer", "--aware", a, "--unaware", u, "--matches", "1", "--event-matches", "1",
                     "--jobs", "2", "--out", str(out2)]) == 0
    res2 = json.loads((out2 / "soccer" / "results.json").read_text())
    assert res2["pairings"] == res["pairings"]             # worker processes: the same seeded outcomes
    events = res2["events"]
    assert [e["event"] for e in events] == ["pass", "rebound", "collision"]
    assert all(e["searched"] == 1 and (not e["found"] or (out2 / "soccer" / e["gif"]).is_file()) for e in events)
    assert "## Moments" in (out2 / "soccer.md").read_text() and (out2 / "soccer" / "aware_vs_unaware.gif").is_file()
    assert "`multientity reproduce soccer --matches 1 --event-matches 1`" in (out2 / "soccer.md").read_text()
    capsys.readouterr()
    assert cli.main(["reproduce", "soccer", "--aware", a, "--unaware", u, "--event-matches", "-1",
                     "--out", str(tmp_path / "z")]) == 2
    assert "--event-matches" in capsys.readouterr().err and not (tmp_path / "z").exists()
    assert cli.main(["reproduce", "soccer", "--aware", a, "--unaware", u, "--jobs", "0",
                     "--out", str(tmp_path / "z")]) == 2
    assert "--jobs" in capsys.readouterr().err and not (tmp_path / "z").exists()
    assert cli.main(["reproduce", "soccer", "--aware", u, "--unaware", u, "--out", str(tmp_path / "x")]) == 2
    assert "--aware" in capsys.readouterr().err
    nav = str(ROOT / "checkpoints" / "navigation_gee.npz")
    assert cli.main(["reproduce", "soccer", "--aware", a, "--unaware", nav, "--out", str(tmp_path / "y")]) == 2
    assert "not a soccer one" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    # a policy trained with --ball-features plays the scripted opponents in its own layout, and cannot
    # meet one trained without them (one env, one observation layout)
    rich = tmp_path / "rich"
    assert cli.main(["train", "soccer", "--ball-features", "--out", str(rich)] + small) == 0
    from multientity.cmd_reproduce_soccer import play
    assert len(play((load_policy(rich / "policy.npz"), (True, True)), "bot", 2, 0)) == 2
    capsys.readouterr()
    assert cli.main(["reproduce", "soccer", "--aware", str(rich / "policy.npz"), "--unaware", u,
                     "--out", str(tmp_path / "w")]) == 2
    assert "ball_features" in capsys.readouterr().err and not (tmp_path / "w").exists()
    # a policy trained on the slope field plays on it, and the report refuses a pair from two fields
    sloped = tmp_path / "sloped"
    assert cli.main(["train", "soccer", "--field-edge", "slope", "--out", str(sloped)] + small) == 0
    slope_policy = load_policy(sloped / "policy.npz")
    assert slope_policy.spec["extra"]["env_options"]["field_edge"] == "slope"
    from multientity.cmd_reproduce_soccer import field_edge
    assert field_edge(slope_policy, "bot") == "slope" and field_edge(load_policy(u), "still") == "wall"
    capsys.readouterr()
    assert cli.main(["reproduce", "soccer", "--aware", str(sloped / "policy.npz"), "--unaware", u,
                     "--out", str(tmp_path / "v")]) == 2
    assert "different fields" in capsys.readouterr().err and not (tmp_path / "v").exists()
    assert cli.main(["train", "navigation", "--field-edge", "slope", "--out", str(tmp_path / "n")] + small[:-2]) == 2
    assert "--field-edge" in capsys.readouterr().err
    # a policy trained with kicks plays with them, and the report refuses a pair with two balls
    kicked = tmp_path / "kicked"
    assert cli.main(["train", "soccer", "--kick-restitution", "0.8", "--out", str(kicked)] + small) == 0
    kick_policy = load_policy(kicked / "policy.npz")
    assert kick_policy.spec["extra"]["env_options"]["kick_restitution"] == 0.8
    from multientity.cmd_reproduce_soccer import match_options
    assert match_options(kick_policy, "bot")["kick_restitution"] == 0.8
    assert match_options(load_policy(u), "still")["kick_restitution"] == 0.0
    capsys.readouterr()
    assert cli.main(["reproduce", "soccer", "--aware", str(kicked / "policy.npz"), "--unaware", u,
                     "--out", str(tmp_path / "k")]) == 2
    assert "kick restitutions" in capsys.readouterr().err and not (tmp_path / "k").exists()
    for bad in ("1.5", "-0.1", "nan"):
        assert cli.main(["train", "soccer", "--kick-restitution", bad, "--out", str(tmp_path / "b")] + small) == 2
        assert "kick_restitution" in capsys.readouterr().err
    assert cli.main(["train", "navigation", "--kick-restitution", "0.5", "--out", str(tmp_path / "n")] + small[:-2]) == 2
    assert "--kick-restitution" in capsys.readouterr().err


def test_soccer_report_names_policies_by_as_many_folders_as_tell_them_apart():
    from multientity.cmd_reproduce_soccer import policy_labels
    assert policy_labels("checkpoints/soccer_gee.npz", "/x/soccer_unaware.npz") == ("soccer_gee.npz",
                                                                                     "soccer_unaware.npz")
    assert policy_labels("/r/a/s0/policy.npz", "/r/b/s0/policy.npz") == ("a/s0/policy.npz", "b/s0/policy.npz")
    assert policy_labels("run/policy.npz", "/abs/run/policy.npz") == ("run/policy.npz", "abs/run/policy.npz")


def test_soccer_play_sampled_actions_are_seeded_and_the_mean_is_the_default(monkeypatch):
    """play(..., deterministic=False) samples the team's actions from a generator seeded by the
    VecEnv seed: the same seed gives the same outcomes; the default is the Beta mean."""
    from multientity import cmd_reproduce_soccer
    from rl import load_policy
    policy = load_policy(ROOT / "checkpoints" / "soccer_gee.npz")
    team = (policy, (True, True))
    calls, evaluate = [], cmd_reproduce_soccer.evaluate
    monkeypatch.setattr(cmd_reproduce_soccer, "evaluate",
                        lambda p, v, det, seed: calls.append((det, seed)) or evaluate(p, v, det, seed))
    play = cmd_reproduce_soccer.play
    assert play(team, "still", 3, 4) == play(team, "still", 3, 4, deterministic=True)
    sampled = play(team, "still", 3, 4, deterministic=False)
    assert sampled == play(team, "still", 3, 4, deterministic=False)
    assert len(sampled) == 3 and set(sampled) <= {"win", "draw", "loss"}
    assert calls == [(True, 4), (True, 4), (False, 4), (False, 4)]


def test_reproduce_navigation_seed_spread_and_training_validation_of_a_final_checkpoint(tmp_path, capsys):
    """The navigation report's seed spread scores every <encoder>_s<seed>/policy.npz under --seed-runs
    (both settings, min / median / max), and a trainer's validation.csv is shown as the shipped run's
    curve with the check that the shipped checkpoint is the run's final iteration."""
    import argparse
    import shutil
    from multientity import cmd_reproduce
    run = tmp_path / "run"
    assert cli.main(["train", "navigation", "--iterations", "2", "--envs", "2", "--steps-per-env", "8",
                     "--num-mini-batches", "2", "--num-learning-epochs", "1", "--robots", "1-2", "--goals", "1",
                     "--terrain", "curriculum", "--curriculum-replay", "--validate-every", "1",
                     "--validate-episodes", "2", "--out", str(run)]) == 0
    header = (run / "validation.csv").read_text().splitlines()[0].split(",")
    assert {"success_rate", "success_rate_sampled", "demo_success_rate", "demo_goals_reached_fraction"} <= set(header)
    assert json.loads((run / "run.json").read_text())["env_options"]["curriculum_replay"] is True
    logs, seeds = tmp_path / "logs", tmp_path / "seed_runs"
    logs.mkdir()
    shipped_run = seeds / "gee_s0"           # the shipped run: its logs, no policy.npz (--gee is its final one)
    shipped_run.mkdir(parents=True)
    for name in ("progress.csv", "validation.csv", "run.json"):
        shutil.copy(run / name, shipped_run / name)
    for s in (1, 2):              # the shipped policy twice (it reaches goals, so the numbers are not all 0)
        (seeds / f"gee_s{s}").mkdir(parents=True)
        shutil.copy(ROOT / "checkpoints" / "navigation_gee.npz", seeds / f"gee_s{s}" / "policy.npz")
    (seeds / "concat_s0").mkdir()                 # 4 entity slots: no demo setting (5 goals)
    shutil.copy(ROOT / "checkpoints" / "navigation_concat.npz", seeds / "concat_s0" / "policy.npz")
    args = argparse.Namespace(seed_runs=str(seeds), episodes=2, zero_shot_episodes=2, seed=1000, logs=str(logs),
                              gee=str(run / "policy.npz"), concat=str(run / "policy.npz"), gee_run=str(shipped_run))
    spread = cmd_reproduce._seed_spread(args)
    assert sorted(spread["gee"]) == ["gee_s0", "gee_s1", "gee_s2"] and list(spread["concat"]) == ["concat_s0"]
    assert spread["gee"]["gee_s0"]["demo setting"]["iteration"] == 2          # --gee stands in for the folder
    for by in spread["gee"].values():
        assert by["cross-corridor test"]["episodes"] == 2 and by["demo setting"]["seed"] == 0
    assert list(spread["concat"]["concat_s0"]) == ["cross-corridor test"]
    # the same policy twice: the same episodes, the same outcomes (seeded, batched)
    a, b = spread["gee"]["gee_s1"], spread["gee"]["gee_s2"]
    assert a == b and a["demo setting"]["goals_reached_fraction"] > 0
    text = "\n".join(cmd_reproduce._seed_spread_section(args, spread))
    shipped_iteration = load_policy(ROOT / "checkpoints" / "navigation_gee.npz").spec["iteration"]
    assert f"| gee | gee_s1 | {shipped_iteration} |" in text and "| gee | demo setting | 3 |" in text
    assert "| concat | concat_s0 |" in text and "— | — |" in text and "| concat | demo setting |" not in text
    text = "\n".join(cmd_reproduce._curve_sections(args))
    assert "### Validation during training (gee)" in text
    assert "Check: gee ships iteration 2; its training log ends at iteration 2." in text
    assert "every 1 iterations" in text.lower() and "on 2 cross-corridor episodes" in text
    assert "the validation plays no part in choosing it" in text
    assert cmd_reproduce._seed_spread(argparse.Namespace(seed_runs="")) == {}
    # a concatenation run validates without the demo setting (it cannot take 5 goals)
    crun = tmp_path / "crun"
    assert cli.main(["train", "navigation", "--encoder", "concat", "--iterations", "1", "--envs", "2",
                     "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
                     "--robots", "1-2", "--goals", "1", "--terrain", "open", "--validate-every", "1",
                     "--validate-episodes", "1", "--out", str(crun)]) == 0
    header = (crun / "validation.csv").read_text().splitlines()[0].split(",")
    assert "success_rate" in header and "demo_success_rate" not in header
    # flags that would be ignored are refused
    for bad, msg in ((["navigation", "--terrain", "open", "--curriculum-replay"], "--curriculum-replay"),
                     (["soccer", "--ball-shaping-point", "behind"], "--ball-shaping-point"),
                     (["navigation", "--mix-bot", "0.2"], "--mix-bot"),
                     (["soccer", "--opponent", "bot", "--mix-still", "0.2"], "--mix-still"),
                     (["soccer", "--mix-bot-strength-max", "0.5"], "--mix-bot-strength-min/-max/-step"),
                     (["soccer", "--mix-bot-strength-step", "0.1"], "only with --mix-bot > 0"),
                     (["soccer", "--mix-bot", "0.7", "--mix-still", "0.5"], "p_bot + p_still")):
        err = _error_line(capsys, ["train"] + bad + ["--iterations", "1", "--out", str(tmp_path / "bad")])
        assert msg in err, bad
    capsys.readouterr()


def test_resume_refuses_a_new_option_the_older_run_never_had(tmp_path, capsys):
    """A run.json from before an option existed ran at that option's default: resuming it with the
    option set would change the run midway, so it is refused like any contradicting option."""
    out = tmp_path / "run"
    small = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
             "--robots", "1", "--goals", "1", "--out", str(out)]
    assert cli.main(["train", "navigation", "--iterations", "1"] + small) == 0
    meta = json.loads((out / "run.json").read_text())
    del meta["settings"]["curriculum_replay"]                      # as written before the option existed
    (out / "run.json").write_text(json.dumps(meta))
    err = _error_line(capsys, ["train", "navigation", "--iterations", "2", "--resume", "--curriculum-replay",
                               "--out", str(out)])
    assert "contradict" in err and "--curriculum-replay True (the run has None)" in err
    assert cli.main(["train", "navigation", "--iterations", "2", "--resume", "--out", str(out)]) == 0
    capsys.readouterr()


def test_navigations_default_reward_is_the_capped_form_and_an_older_run_resumes_in_the_tables(tmp_path, capsys):
    """Without --reward-form, navigation trains in the capped form and says so in run.json's settings
    and env options (evaluation rebuilds the reward from the latter); a run from when the table's form
    was the default (its settings name no form) resumes in the table's form, not the new default."""
    small = ["--envs", "2", "--steps-per-env", "8", "--num-mini-batches", "2", "--num-learning-epochs", "1",
             "--robots", "1", "--goals", "1"]
    new, old = tmp_path / "new", tmp_path / "old"
    assert cli.main(["train", "navigation", "--iterations", "1", *small, "--out", str(new)]) == 0
    meta = json.loads((new / "run.json").read_text())
    assert meta["settings"]["reward_form"] == "capped" and meta["env_options"]["reward_form"] == "capped"
    assert load_policy(new / "policy.npz").spec["extra"]["env_options"]["reward_form"] == "capped"
    assert cli.main(["train", "navigation", "--iterations", "1", *small, "--reward-form", "paper",
                     "--out", str(old)]) == 0
    meta = json.loads((old / "run.json").read_text())
    meta["settings"]["reward_form"] = None                 # as an omitted flag was stored before the change
    (old / "run.json").write_text(json.dumps(meta))
    assert cli.main(["train", "navigation", "--iterations", "2", "--resume", "--out", str(old)]) == 0
    assert load_policy(old / "policy.npz").spec["extra"]["env_options"]["reward_form"] == "paper"
    capsys.readouterr()


def test_reproduce_navigation_takes_the_concatenation_seeds_from_their_own_folder(tmp_path):
    """--concat-seed-runs: the concatenation runs of the seed spread come from there, the GEE's from
    --seed-runs, and the section names both folders; without it, both come from --seed-runs."""
    from multientity import cmd_reproduce
    gee_seeds, concat_seeds = tmp_path / "gee_seeds", tmp_path / "concat_seeds"
    for folder, run in ((gee_seeds, "gee_s0"), (gee_seeds, "concat_s7"), (concat_seeds, "concat_s1"),
                        (concat_seeds, "gee_s9")):
        (folder / run).mkdir(parents=True)
        (folder / run / "policy.npz").write_bytes(b"")            # only listed here, never loaded
    argv = ["reproduce", "navigation", "--seed-runs", str(gee_seeds)]
    args = cli.build_parser().parse_args(argv + ["--concat-seed-runs", str(concat_seeds)])
    runs = cmd_reproduce._seed_runs(args)
    assert [r for r, _ in runs["gee"]] == ["gee_s0"] and [r for r, _ in runs["concat"]] == ["concat_s1"]
    text = "\n".join(cmd_reproduce._seed_spread_section(args, {"gee": {}, "concat": {}}))
    assert f"`{gee_seeds}` (GEE) and `{concat_seeds}` (concatenation)" in text
    runs = cmd_reproduce._seed_runs(cli.build_parser().parse_args(argv))
    assert [r for r, _ in runs["concat"]] == ["concat_s7"]
    assert cmd_reproduce._seed_runs(cli.build_parser().parse_args(argv + ["--concat-seed-runs", ""])).keys() == {"gee"}


def test_reproduce_navigation_says_when_the_shipped_run_started_from_another_policy(tmp_path):
    """A two-stage recipe: the "Time to train" row reads the second stage's log only, so the section
    says which policy that run started from; a run from a fresh init gets no such line."""
    import argparse
    import json
    from multientity import cmd_reproduce
    run = tmp_path / "gee_s0"
    run.mkdir()
    (run / "progress.csv").write_text("iteration,agent_steps,time_s,episodes,success_rate\n300,730000,600,100,0.8\n")
    settings = {"init_policy": "reports/navigation/seed_runs/gee_s0/policy.npz"}
    (run / "run.json").write_text(json.dumps({"settings": settings}))
    ckpt = str(ROOT / "checkpoints" / "navigation_gee.npz")
    args = argparse.Namespace(logs=str(tmp_path / "none"), gee_run=str(run), concat_run=None, gee=ckpt, concat=ckpt)
    text = "\n".join(cmd_reproduce._training_section(args))
    assert "| gee | 300 |" in text
    assert "The gee run started from the parameters of `reports/navigation/seed_runs/gee_s0/policy.npz`" in text
    assert "concat run started" not in text
    (run / "run.json").write_text(json.dumps({"settings": {"init_policy": None}}))
    assert "started from the parameters" not in "\n".join(cmd_reproduce._training_section(args))


def test_reproduce_navigation_reads_the_concatenation_run_from_concat_run(tmp_path):
    """--concat-run does for the concatenation policy what --gee-run does for the GEE one: its folder's logs
    stand in for <logs>/concat_*, and in the seed spread the shipped checkpoint stands in for its policy.npz."""
    import json
    from multientity import cli, cmd_reproduce
    seeds = tmp_path / "seed_runs"
    run = seeds / "concat_s0"                 # the shipped run: its logs, no policy.npz
    run.mkdir(parents=True)
    (run / "progress.csv").write_text("iteration,agent_steps,time_s,episodes,success_rate\n2000,20400000,6900,100,0.7\n")
    (run / "run.json").write_text(json.dumps({"settings": {"init_policy": None}}))
    (seeds / "concat_s1").mkdir()             # a run without a policy that is not the shipped one: left out
    ckpt = str(ROOT / "checkpoints" / "navigation_concat.npz")
    args = cli.build_parser().parse_args(["reproduce", "navigation", "--concat", ckpt, "--concat-run", str(run),
                                          "--seed-runs", str(seeds), "--logs", str(tmp_path / "none")])
    assert args.concat_run == str(run) and args.gee_run is None
    assert cmd_reproduce._log(args, "concat", "progress") == run / "progress.csv"
    assert cmd_reproduce._log(args, "concat", "run") == run / "run.json"
    assert cmd_reproduce._log(args, "gee", "progress") == tmp_path / "none" / "gee_progress.csv"
    assert cmd_reproduce._seed_runs(args) == {"concat": [("concat_s0", pathlib.Path(ckpt))]}
    assert "| concat | 2000 | 115.0 | 20,400,000 |" in "\n".join(cmd_reproduce._training_section(args))


def test_compare_mpc_marks_unseen_robot_counts_only_when_the_policy_says_what_it_trained_with():
    from types import SimpleNamespace

    from multientity.cmd_compare_mpc import _table_rows, _trained_max
    def policy(opts):
        return SimpleNamespace(spec={"extra": {"env_options": opts}})
    assert _trained_max(policy({"n_robots": [1, 6]})) == 6 and _trained_max(policy({"n_robots": 4})) == 4
    assert _trained_max(policy({})) is None and _trained_max(SimpleNamespace(spec={})) is None
    r = {k: [0.0] for k in ("success", "tracking_error_m", "settling_time_s", "centroid_travel_m", "compute_ms",
                            "min_distance_m")}
    assert _table_rows("rl", 10, r, 6)[0].startswith("| RL (GEE) | 10 (unseen) |")
    assert _table_rows("rl", 10, r, None)[0].startswith("| RL (GEE) | 10 |")
