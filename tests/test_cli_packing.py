"""``multientity reproduce packing`` and ``multientity saliency``.

- bad inputs (a missing checkpoint, a policy of another task, bad robot/box ranges, bad counts and
  times) are one line ``multientity <cmd>: error: ...`` with exit 2, before any folder is made;
- a tiny run (2 x 2 grid, 2 episodes per cell, an untrained tiny policy, 2 s episodes) writes the
  report, its heat maps, the saliency figure and results.json, and leaves no temporary file;
- the writers are atomic: a PNG whose drawing fails leaves the previous file and no temporary one;
- the contact features and the claim checks on constructed inputs;
- the saliency figure renders for any seed.
"""

import json
import pathlib

import numpy as np
import pytest

from gee import ActorCritic
from multientity import cli, packing_report
from multientity.packing_eval import ContactLog, contact_faces, longest_run
from rl import PPOConfig
from rl.policy import save_checkpoint
from sim.packing import PackingEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]


def write_packing_policy(path, task="packing"):
    """An untrained packing policy with a tiny network (fast to run)."""
    env = PackingEnv()
    arch = dict(local_dim=env.local_dim, entity_dims=dict(env.entity_dims), action_dim=env.action_dim,
                encoder="gee", encoder_hidden=[8], encoder_out=4, policy_hidden=[16], value_hidden=[16],
                seed=1, dtype="float32")
    ac = ActorCritic.from_spec(arch)
    params = {k: v * 3.0 if k.endswith("weight") else v for k, v in ac.params.items()}
    spec = {"architecture": arch, "entity_order": list(arch["entity_dims"]),
            "obs_layout": {"local_dim": env.local_dim, "entity_dims": dict(env.entity_dims),
                           "action_dim": env.action_dim},
            "action_low": env.action_low.tolist(), "action_high": env.action_high.tolist(),
            "config": PPOConfig().to_dict(), "iteration": 0, "agent_steps": 0,
            "extra": {"task": task, "encoder": "gee",
                      "env_options": {"n_robots": [1, 4], "n_boxes": [1, 4], "curriculum": True}}}
    save_checkpoint(str(path), params, spec)
    return str(path)


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return write_packing_policy(tmp_path_factory.mktemp("packing") / "tiny.npz")


def _error_line(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (argv, err)
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"multientity {argv[0]}: error: "), err
    return err


def _no_temp_files(folder):
    return [p.name for p in pathlib.Path(folder).rglob("*") if ".tmp" in p.name]


TINY = ["--robots", "1-2", "--boxes", "1-2", "--episodes", "2", "--time-limit", "2", "--test-episodes", "2",
        "--test-time-limit", "2", "--search-episodes", "2", "--saliency-episodes", "1", "--no-gifs"]


def test_reproduce_packing_bad_inputs_fail_before_any_folder(tmp_path, capsys, policy):
    out = tmp_path / "report"
    base = ["reproduce", "packing", "--out", str(out)]
    err = _error_line(capsys, base + ["--checkpoint", str(tmp_path / "none.npz")])
    assert "no packing checkpoint at" in err and "--checkpoint" in err
    err = _error_line(capsys, base + ["--checkpoint", str(ROOT / "checkpoints" / "navigation_gee.npz")])
    assert "a policy for task 'navigation', not packing" in err
    not_a_checkpoint = tmp_path / "notes.npz"
    not_a_checkpoint.write_text("hello")
    assert str(not_a_checkpoint) in _error_line(capsys, base + ["--checkpoint", str(not_a_checkpoint)])
    for option, value, message in (("--robots", "0-3", "--robots must lie in 1..10"),
                                   ("--boxes", "5-2", "--boxes must lie in 1..10 with MIN <= MAX"),
                                   ("--robots", "1-11", "--robots must lie in 1..10"),
                                   ("--boxes", "many", "--boxes must be N or MIN-MAX"),
                                   ("--episodes", "0", "--episodes must be >= 1"),
                                   ("--time-limit", "0", "--time-limit must be > 0"),
                                   ("--test-episodes", "-1", "--test-episodes must be >= 1")):
        assert message in _error_line(capsys, base + ["--checkpoint", policy, option, value]), option
    assert "--out and --update-reports exclude each other" in _error_line(
        capsys, base + ["--checkpoint", policy, "--update-reports"])
    assert not out.exists()


def test_tiny_reproduce_packing_writes_the_report_and_figures(tmp_path, capsys, policy):
    out = tmp_path / "report"
    assert cli.main(["reproduce", "packing", "--checkpoint", policy, "--out", str(out)] + TINY) == 0
    text = (out / "packing.md").read_text()
    for needle in ("## Robots × boxes (4 cells, 2 episodes each, 2 s limit)", "## The paper's claims",
                   "4 robots × 4 boxes, 2 s (2 episodes)", "`reset(seed=1000 + k)`", "## Saliency",
                   "packing/success_heatmap.png", "packing/time_heatmap.png", "packing/saliency.png",
                   "1. **As the number of robots increases", "No episode had both robots on the box"):
        assert needle in text, needle
    for name in ("success_heatmap.png", "time_heatmap.png", "saliency.png"):
        assert (out / "packing" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    results = json.loads((out / "packing" / "results.json").read_text())
    assert len(results["grid"]) == 4 and all(c["episodes"] == 2 for c in results["grid"])
    assert results["test"]["episodes"] == 2 and results["seed"] == 1000
    assert not _no_temp_files(out) and not list((out / "packing").glob("*.gif"))
    assert f"outputs in {out}/" in capsys.readouterr().out


def test_a_failing_figure_leaves_the_previous_file_and_no_temporary_one(tmp_path, monkeypatch):
    import matplotlib.figure
    grid = {(r, b): packing_report.summarize_cell([{"success": True, "completion_time_s": 3.0 * b / r,
                                                    "boxes_in_site": b, "n_boxes": b}] * 3)
            for r in (1, 2) for b in (1, 2)}
    s, t = tmp_path / "s.png", tmp_path / "t.png"
    packing_report.heatmaps(grid, s, t, 20.0, 3)
    before = s.read_bytes()

    def broken(self, fname, *a, **k):
        pathlib.Path(fname).write_bytes(b"half a png")
        raise RuntimeError("disk full")
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        packing_report.heatmaps(grid, s, t, 20.0, 3)
    assert s.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["s.png", "t.png"]


def test_saliency_command_renders_a_figure(tmp_path, capsys, policy):
    out = tmp_path / "fig.png"
    assert cli.main(["saliency", policy, "--seed", "3", "--time-limit", "2", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    assert "episode seed 3: 4 robots x 4 boxes" in text and "*All attention moves to the last box*" in text
    assert not _no_temp_files(tmp_path)
    for argv, message in (([str(tmp_path / "none.npz"), "--seed", "0"], "CHECKPOINT: no packing checkpoint"),
                          ([policy, "--seed", "0", "--robots", "1"], "--robots must be >= 2"),
                          ([policy, "--seed", "0", "--moments", "1,2"], "--moments must be three times"),
                          ([policy, "--seed", "0", "--boxes", "0"], "--boxes must lie in 1..10"),
                          ([policy, "--seed", "0", "--boxes", "2-4"], "--boxes must be one number")):
        assert message in _error_line(capsys, ["saliency"] + argv), argv


def test_contact_faces_tell_the_side_from_the_front():
    env = PackingEnv(n_robots=1, n_boxes=2)
    # robot at the origin facing +x; one box touching its left side, one touching its front
    env.reset_to([[0.0, 5.0]], [0.0], [[0.0, 5.49], [0.64, 5.0]])
    log = ContactLog()
    for _ in range(3):
        env.step(np.zeros((1, 3)))
        log([0], [env])
    faces = contact_faces(env)
    assert faces.shape == (1, 2)
    assert faces[0, 0] == 2 and faces[0, 1] == 1, faces
    assert log.side_of(0, range(3)) == "left"
    assert longest_run([False, True, True, False, True]) == (2, 1) and longest_run([]) == (0, 0)


def test_claims_say_where_a_trend_does_not_hold():
    def cell(p, t):
        n = 20
        return packing_report.summarize_cell(
            [{"success": k < p * n, "completion_time_s": t if k < p * n else None, "boxes_in_site": 1,
              "n_boxes": 1} for k in range(n)])
    # success rises with robots for 1 box, falls for 2 boxes; time falls for 1 box
    grid = {}
    for r in (1, 2, 3, 4, 5):
        grid[(r, 1)] = cell(0.2 * r, 10.0 / r)
        grid[(r, 2)] = cell(1.0 - 0.2 * (r - 1), 10.0)
    text = "\n".join(packing_report.claims(grid))
    assert "| 1 | 20 % [" in text
    assert "holds (significant) for 1 of 2 box counts (1); does not hold for 2 boxes." in text
    assert "4. **Completion time decreases with more robots even with one box**: holds (τ = -1.00" in text
    assert "shows no trend (the same value at every robot count) for 2 boxes" in text
    assert "so for success it does not hold (more robots do not raise success with many boxes)" in text
    assert packing_report.elasticity([(1, 8.0), (2, 4.0), (4, 2.0)])[0] == pytest.approx(-1.0)


def test_claim_3_needs_a_significant_gain_for_many_boxes():
    def cell(wins, n=20):
        return packing_report.summarize_cell(
            [{"success": k < wins, "completion_time_s": 10.0 if k < wins else None, "boxes_in_site": 1,
              "n_boxes": 1} for k in range(n)])
    def claim3(gain_many):
        grid = {}
        for b in (1, 2, 3, 4):
            few = b <= 2
            grid[(1, b)] = cell(10)
            grid[(3, b)] = cell(10 if few else 10 + gain_many)
        return next(l for l in packing_report.claims(grid) if l.startswith("3."))
    # +1 episode of 20 in each many-box row: the claimed direction, far from significant
    assert "goes the claimed way but is not significant" in claim3(1)
    # +9 of 20: z of the mean gain and of the difference both above 1.96
    assert "so for success it holds (both z > 1.96" in claim3(9)
    t = packing_report.gain_test({1: (0.0, 0.01), 2: (0.5, 0.01)}, [1], [2])
    assert t["z_many"] == pytest.approx(5.0) and t["z_diff"] == pytest.approx(0.5 / np.sqrt(0.02))
    # a cell at 100 % keeps a variance (rule of succession), so z stays finite
    assert packing_report.gain_variance(cell(20), cell(20)) > 0


def test_claim_1_split_at_the_trained_robot_count():
    """Success rises with robots up to the 3 trained with and falls beyond, for every box count."""
    def cell(wins, n=20):
        return packing_report.summarize_cell(
            [{"success": k < wins, "completion_time_s": 10.0 if k < wins else None, "boxes_in_site": 1,
              "n_boxes": 1} for k in range(n)])
    grid = {(r, b): cell(20 - 4 * abs(r - 3) - b) for r in range(1, 7) for b in (1, 2, 3)}
    text = "\n".join(packing_report.claims(grid, trained_max_robots=3))
    assert ("inside the training range (1–3 robots): success rises (τ > 0) for 3 of the 3 box counts whose "
            "success varies (sign test p = 0.250)") in text
    assert "beyond it (3–6 robots): success rises (τ > 0) for 0 of the 3" in text
    assert "Split at" not in "\n".join(packing_report.claims(grid))
    assert packing_report.sign_test(7, 7) == pytest.approx(2 * 0.5 ** 7)


def test_saliency_observations_on_a_constructed_episode():
    """Robot 1 pushes box 0 from t = 0.5 s; box 1 is in the site from t = 3 s (the last-box phase);
    robot 0, whose saliency points at robot 1 and box 0 throughout, joins it at t = 4 s."""
    from multientity import packing_saliency
    T, R, B = 50, 3, 2
    touch = np.zeros((T, R, B), bool)
    touch[5:, 1, 0] = True
    touch[40:, 0, 0] = True
    inside = np.zeros((T, B), bool)
    inside[30:, 1] = True
    boxes = np.tile([[0.9, 0.1], [0.2, 0.8], [0.4, 0.6]], (T, 1, 1))          # robot 0 -> box 0 first
    nbs = np.tile([[np.nan, 0.9, 0.1], [0.5, np.nan, 0.5], [0.5, 0.5, np.nan]], (T, 1, 1))
    snaps = [{"robot_pos": np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])} for _ in range(T)]
    trace = {"seed": 7, "boxes": boxes, "neighbors": nbs, "snaps": snaps, "touch": touch, "inside": inside,
             "dt": 0.1}
    assert packing_saliency.join_events(trace) == [(40, 0, 1, 0)]
    moments, labels = packing_saliency.choose_moments(trace)
    assert moments == [10, 30, 40] and labels == ["the beginning", "all boxes but one in the site",
                                                  "robot 0 joins robot 1 on box 0"]
    c = packing_saliency.check_observations(trace)
    assert c["joins"][0]["top_neighbor"] == 1.0 and c["joins"][0]["top_box"] == 1.0
    assert c["last_box"]["box"] == 0 and c["last_box"]["top"] == [1.0, 0.0, 0.0]
    lines = "\n".join(packing_saliency.observation_lines(c))
    assert "robot 0 joins robot 1 on box 0 at t = 4.0 s" in lines and "holds for 1 of 3 robots." in lines
