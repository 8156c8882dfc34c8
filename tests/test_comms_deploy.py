"""multientity/deploy.py and ``multientity deploy``: decentralized navigation over the hub.

- the robot's neighbour entities, rebuilt from shared states, equal the env's rows bit for bit;
- sync mode over gRPC (hub process + one process per robot) reproduces the
  in-process episode bit for bit (positions and actions at every decision);
- a robot killed mid-episode: the others go on, it leaves their neighbour sets
  after the hub time-out and never comes back, its body is held;
- free-running mode steps the episode to its end and reports latencies;
- bad arguments fail with a message naming the argument, before any process starts;
- no process is left behind.
"""

import json
import multiprocessing as mp

import numpy as np
import pytest

from gee import ActorCritic
from multientity import cli
from multientity.deploy import deploy, load_navigation_policy, robot_observation, run_in_process
from rl import PPOConfig
from rl.policy import save_checkpoint
from sim.navigation import NavigationEnv, neighbor_features, robot_states, state_dim


def write_policy(path, task="navigation", seed=3, scale=4.0, env_options=None):
    """An untrained navigation policy file (weights scaled up so that actions vary a lot)."""
    env = NavigationEnv()
    arch = dict(local_dim=env.local_dim, entity_dims=dict(env.entity_dims), action_dim=env.action_dim,
                encoder="gee", seed=seed, dtype="float32")
    ac = ActorCritic.from_spec(arch)
    params = {k: v * scale if k.endswith("weight") else v for k, v in ac.params.items()}
    spec = {"architecture": arch, "entity_order": list(arch["entity_dims"]),
            "obs_layout": {"local_dim": env.local_dim, "entity_dims": dict(env.entity_dims),
                           "action_dim": env.action_dim},
            "action_low": env.action_low.tolist(), "action_high": env.action_high.tolist(),
            "config": PPOConfig().to_dict(),
            "extra": {"task": task, "encoder": "gee",
                      "env_options": env_options or {"n_robots": [1, 4], "n_goals": [1, 4]}}}
    save_checkpoint(str(path), params, spec)
    return str(path)


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return write_policy(tmp_path_factory.mktemp("deploy") / "policy.npz")


@pytest.fixture(autouse=True)
def no_leftover_processes():
    yield
    left = mp.active_children()
    for p in left:
        p.kill()
        p.join(5)
    assert not left, f"processes left behind: {left}"


# ---- the shared function ------------------------------------------------------

@pytest.mark.parametrize("opts", [dict(), dict(comm_radius=4.0), dict(history_steps=0),
                                  dict(history_steps=2, history_stride=1, local_map="none")])
def test_robot_rebuilds_the_env_observation_bit_for_bit_from_shared_states(opts):
    env = NavigationEnv(n_robots=4, n_goals=3, terrain="obstacles", seed=1, record=False, **opts)
    rng = np.random.default_rng(0)
    obs, seen_masked = env.reset(), False
    for _ in range(40):
        obs, *_ = env.step(rng.uniform(-2, 2, (4, 2)))
        states = env.robot_states()
        assert states.shape == (4, state_dim(env.H))
        for i in range(4):
            others = states[[j for j in range(4) if j != i]]          # robot-id order, ego left out
            mine = robot_observation(obs["local"][i], obs["goals"][i], obs["goals_mask"][i], states[i],
                                     others, env.H, env.comm_radius)
            for k, v in obs.items():
                assert mine[k].shape == v[i:i + 1].shape and np.array_equal(mine[k], v[i:i + 1]), k
        seen_masked |= not obs["neighbors_mask"].all()
    assert seen_masked == (env.comm_radius is not None)


def test_shared_state_layout_and_empty_neighbour_set():
    pos, yaw, vel = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([0.5, -1.0]), np.array([[0.1, 0.2], [0.3, 0.4]])
    hist = np.arange(7 * 2 * 2, dtype=float).reshape(7, 2, 2)          # T = 7 decisions, newest last
    goal = np.array([[9.0, 8.0], [7.0, 6.0]])
    s = robot_states(pos, yaw, vel, hist, goal, history_steps=2, history_stride=3)
    np.testing.assert_array_equal(s[1], [3, 4, -1, 0.3, 0.4, *hist[-4, 1], *hist[-7, 1], 7, 6])
    nb, mask = neighbor_features(s[:1], s[1:][None], 2)
    assert nb.shape == (1, 1, 12) and mask.all()
    nb, mask = neighbor_features(s[:1], np.zeros((1, 0, 11)), 2)
    assert nb.shape == (1, 0, 12) and mask.shape == (1, 0)
    with pytest.raises(ValueError, match="history_steps=3"):
        neighbor_features(s[:1], s[1:][None], 3)


# ---- sync mode ------------------------------------------------------------------

def test_sync_deployment_equals_the_in_process_episode_bit_for_bit(policy):
    res = deploy(policy, 3, 3, "open", seed=5, mode="sync", time_limit_s=3.0, timeout_s=3.0, record=False,
                 progress=False)                    # a long hub time-out: no robot is dropped under load
    ref = run_in_process(policy, 3, 3, "open", seed=5, time_limit_s=3.0)
    a, s = res["arrays"], res["summary"]
    assert s["ticks"] == ref["ticks"] == 30 and not s["dropped"] and s["sync_states_left_out"] == 0
    assert a["pos"].shape == ref["pos"].shape == (31, 3, 2)
    assert np.array_equal(a["pos"], ref["pos"]) and np.array_equal(a["yaw"], ref["yaw"])
    assert np.array_equal(a["actions"], ref["actions"])
    assert np.linalg.norm(a["pos"][-1] - a["pos"][0], axis=1).min() > 0.3      # the robots did move
    assert np.array_equal(a["nb_seen"], np.broadcast_to(~np.eye(3, dtype=bool), (30, 3, 3)))
    assert (a["action_tick"] == np.arange(30)[:, None]).all()                  # every action of its own tick
    assert s["latency"]["neighbour_state_age_max"]["max"] == 0.0


def test_deploy_command_writes_trajectory_gif_and_confirms_equality(policy, tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["deploy", "--robots", "2", "--goals", "2", "--checkpoint", policy, "--seed", "2",
                   "--time-limit", "2", "--timeout", "3", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "bit-identical" in text and f"outputs in {out}/" in text and "[sync] t" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["in_process_reference"]["bit_identical_positions"] is True
    doc = json.loads((out / "trajectory.json").read_text())
    with np.load(out / "trajectory.npz") as z:
        assert z["pos"].shape == (21, 2, 2) and np.array_equal(np.array(doc["trajectory"]["pos_m"]), z["pos"])
    assert (out / "episode.gif").stat().st_size > 1000


def test_sync_kill_one_robot_others_continue_and_it_leaves_their_neighbour_sets(policy):
    res = deploy(policy, 3, 3, "open", seed=5, mode="sync", time_limit_s=3.0, timeout_s=0.5,
                 kill={1: 1.0}, record=False, progress=False)
    a, s = res["arrays"], res["summary"]
    assert s["ticks"] == 30 and s["sync_states_left_out"] == 0        # the episode went on to its end
    assert s["killed"]["1"]["tick"] == 10 and set(s["dropped"]) == {"1"}
    k = s["dropped"]["1"]["tick"]
    assert k in (10, 11)
    assert a["live"][:k].all() and not a["live"][k:, 1].any() and a["live"][:, [0, 2]].all()
    for j in (0, 2):
        rows = a["nb_seen"][:, j]
        assert rows[:10, 1].all()                                      # saw it before the kill
        assert not rows[11:, 1].any() and rows[:, 2 - j].all()         # gone from tick 11 on, partner stays
        sel = a["msg_robot"] == j
        assert (a["msg_tick"][sel] == np.arange(30)).all()             # one action per tick, none missed
    delays = s["vanished_from_neighbour_sets"]["1"]
    assert all(d is not None and d <= 0.5 + 2.0 for d in delays.values())   # hub time-out + generous slack
    held = a["pos"][k + 10:, 1]
    assert np.abs(held - held[0]).max() < 0.05                         # its body is held where it stopped
    # before the kill, the episode is the in-process one
    ref = run_in_process(policy, 3, 3, "open", seed=5, time_limit_s=3.0)
    assert np.array_equal(a["pos"][:11], ref["pos"][:11])


# ---- free-running mode ------------------------------------------------------------

def test_free_mode_runs_at_own_rates_survives_a_kill_and_reports_latency(policy):
    res = deploy(policy, 3, 2, "open", seed=1, mode="free", time_limit_s=3.0, timeout_s=0.5,
                 rates_hz=[10.0, 6.0, 15.0], kill={2: 1.0}, record=False, progress=False)
    a, s = res["arrays"], res["summary"]
    assert s["ticks"] == 30 and set(s["dropped"]) == {"2"} and s["killed"]["2"]["tick"] == 10
    counts = {j: int((a["msg_robot"] == j).sum()) for j in range(3)}
    assert counts[1] < counts[0]                                       # the 6 Hz robot acts less than the 10 Hz one
    t_kill, delays = s["killed"]["2"]["wall_s"], s["vanished_from_neighbour_sets"]["2"]
    for j in (0, 1):
        sel = a["msg_robot"] == j
        seen, wall = a["msg_nb"][sel][:, 2], a["msg_wall"][sel]
        assert seen[wall < t_kill].any() and not seen[-5:].any()       # seen before the kill, gone at the end
        d = delays[str(j)]                                             # from the kill to "gone for good"
        assert d is not None and d <= 0.5 + 1.5                        # hub time-out + generous slack
        assert not seen[wall >= t_kill + d].any()
        partner = a["msg_nb"][sel][:, 1 - j]            # free running: it may join a little later ...
        assert partner.any() and partner[np.argmax(partner):].all()   # ... then stays
    lat = s["latency"]
    for key in ("obs_to_action_round_trip", "robot_hub_calls", "robot_policy", "neighbour_state_age_max"):
        assert lat[key]["n"] > 0 and lat[key]["p50"] >= 0
    assert lat["applied_action_age_ticks"]["unit"] == "ticks"


# ---- bad arguments ----------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--robots", "0"], "--robots: expected an int in [1, 10], got 0"),
    (["--robots", "2", "--goals", "11"], "--goals"),
    (["--checkpoint", "/nonexistent/policy.npz"], "--checkpoint: no such file"),
    (["--kill", "7@1"], "--kill"),
    (["--kill", "x"], "--kill: expected ID@SECONDS"),
    (["--rates", "10,5"], "--rates"),
])
def test_deploy_command_rejects_bad_arguments(policy, argv, message, capsys):
    if "--checkpoint" not in argv:
        argv = argv + ["--checkpoint", policy]
    assert cli.main(["deploy", *argv]) == 2
    err = capsys.readouterr().err
    assert "multientity deploy: error:" in err and message in err, err


def test_checkpoint_of_another_task_or_layout_is_refused(tmp_path, capsys):
    wrong = write_policy(tmp_path / "packing.npz", task="packing")
    assert cli.main(["deploy", "--robots", "2", "--checkpoint", wrong]) == 2
    assert "a policy for task 'packing', not navigation" in capsys.readouterr().err
    other_layout = write_policy(tmp_path / "full_map.npz", env_options={"local_map": "full"})
    with pytest.raises(ValueError, match="trained on observation layout"):
        load_navigation_policy(other_layout, 2, 2, "open", record=False)


def test_deploy_function_checks_its_arguments(policy):
    for kw, message in ((dict(mode="async"), "mode"), (dict(timeout_s=0.0), "timeout_s"),
                        (dict(kill={5: 1.0}), "kill"), (dict(rates_hz=[10.0]), "rates_hz"),
                        (dict(n_robots=0), "n_robots"), (dict(terrain="moon"), "terrain"),
                        (dict(mode="free", rates_hz=1.0), "twice per hub time-out")):
        args = dict(checkpoint=policy, n_robots=2, n_goals=1, progress=False, record=False)
        args.update(kw)
        with pytest.raises(ValueError, match=message):
            deploy(**args)
