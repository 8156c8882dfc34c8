"""rl.train: logs, checkpoints, bit-identical resume after a kill, load_policy, early errors."""

import csv
import os

import numpy as np
import pytest

import gee
from rl import PPOConfig, beta, load_policy, train
from rl.pointmass import PointMassVecEnv
from rl.trainer import CSV_FIELDS

NET = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(16,), value_hidden=(16,))
CFG = PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2)


def _env(**kw):
    return PointMassVecEnv(n_envs=4, seed=11, max_steps=12, **kw)


class Killed(Exception):
    pass


class KillAfter:
    """Wraps a venv and raises after ``n`` steps: a run killed mid-rollout."""

    def __init__(self, venv, n):
        self.venv, self.n = venv, n

    def __getattr__(self, name):
        return getattr(self.venv, name)

    def step(self, actions):
        self.n -= 1
        if self.n < 0:
            raise Killed()
        return self.venv.step(actions)


def _params(ac):
    return {k: v.copy() for k, v in ac.params.items()}


def test_resume_after_kill_is_bit_identical(tmp_path):
    full = train(_env(), tmp_path / "full", iterations=6, config=CFG, network=NET, seed=3, verbose=False,
                 plot=False)
    # Killed in the middle of iteration 5's rollout; the last checkpoint is iteration 4.
    with pytest.raises(Killed):
        train(KillAfter(_env(), 4 * 8 + 3), tmp_path / "split", iterations=6, config=CFG, network=NET, seed=3,
              checkpoint_every=2, verbose=False, plot=False)
    _, spec, _ = gee.load_checkpoint(tmp_path / "split" / "checkpoint.npz")
    assert spec["iteration"] == 4
    resumed = train(_env(), tmp_path / "split", iterations=6, seed=3, resume=True, verbose=False, plot=False)
    a, b = _params(full["ac"]), _params(resumed["ac"])
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # The logs agree too (apart from wall-clock columns); the killed rows were replaced.
    ra = list(csv.DictReader(open(full["csv"])))
    rb = list(csv.DictReader(open(resumed["csv"])))
    assert [r["iteration"] for r in rb] == [str(i) for i in range(1, 7)]
    for x, y in zip(ra, rb):
        for k in ("agent_steps", "return_mean", "value_loss", "kl", "learning_rate", "success_rate"):
            assert x[k] == y[k], k


def test_stop_after_and_resume_matches_and_different_seed_differs(tmp_path):
    full = train(_env(), tmp_path / "a", iterations=4, config=CFG, network=NET, seed=5, verbose=False, plot=False)
    part = train(_env(), tmp_path / "b", iterations=4, config=CFG, network=NET, seed=5, stop_after=2,
                 verbose=False, plot=False)
    assert part["iteration"] == 2 and part["policy"] is None
    rest = train(_env(), tmp_path / "b", iterations=4, resume=tmp_path / "b" / "checkpoint.npz", seed=5,
                 verbose=False, plot=False)
    for k, v in full["ac"].params.items():
        np.testing.assert_array_equal(v, rest["ac"].params[k])
    other = train(_env(), tmp_path / "c", iterations=4, config=CFG, network=NET, seed=6, verbose=False, plot=False)
    assert any(not np.array_equal(v, other["ac"].params[k]) for k, v in full["ac"].params.items())


def test_outputs_csv_png_checkpoint_contents(tmp_path, capsys):
    s = train(_env(), tmp_path, iterations=2, config=CFG, network=NET, seed=0)
    out = capsys.readouterr().out
    assert "ETA" in out and "agent-steps/s" in out and str(tmp_path) in out
    rows = list(csv.DictReader(open(s["csv"])))
    assert list(rows[0]) == CSV_FIELDS and len(rows) == 2
    assert os.path.getsize(s["png"]) > 1000
    params, spec, extra = gee.load_checkpoint(s["checkpoint"])
    assert spec["iteration"] == 2 and spec["config"] == CFG.to_dict()
    assert spec["architecture"]["entity_dims"] == {"targets": 3, "neighbors": 4}
    assert spec["agent_steps"] > 0 and "rng_state" in spec and "env_state" in spec
    assert any(k.startswith("adam/") for k in extra) and "ppo/lr" in extra
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]  # no temp files left behind


def test_load_policy_acts_in_bounds_and_matches_the_beta_mean(tmp_path):
    s = train(_env(), tmp_path, iterations=1, config=CFG, network=NET, seed=0, verbose=False, plot=False)
    pol = load_policy(s["policy"])
    env = _env()
    obs = env.reset()
    u = pol.act(obs, deterministic=True)
    assert u.shape == (env.n_slots, 2)
    assert np.all(u >= env.action_low) and np.all(u <= env.action_high)
    out = s["ac"].forward(obs)
    want = beta.scale(beta.mean(out["alpha"], out["beta"]), env.action_low, env.action_high)
    want[~obs["agent_mask"]] = 0
    np.testing.assert_array_equal(u, want)
    us = pol.act(obs, deterministic=False, rng=np.random.default_rng(0))
    assert np.all(us >= env.action_low) and np.all(us <= env.action_high) and not np.array_equal(us, u)
    # a single environment's obs (no agent_mask) works too
    one = {k: v[:2] for k, v in obs.items() if k != "agent_mask"}
    assert pol.act(one).shape == (2, 2)
    with pytest.raises(ValueError, match="rng"):
        pol.act(obs, deterministic=False)


def test_load_policy_rejects_bad_files(tmp_path):
    s = train(_env(), tmp_path, iterations=1, config=CFG, network=NET, seed=0, verbose=False, plot=False)
    data = open(s["policy"], "rb").read()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated, corrupted"):
        load_policy(trunc)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="truncated, corrupted"):
        load_policy(junk)
    with pytest.raises(ValueError, match="no such checkpoint"):
        load_policy(tmp_path / "missing.npz")
    # a gee checkpoint that rl.train did not write
    other = tmp_path / "other.npz"
    gee.save_actor_critic(other, s["ac"])
    with pytest.raises(ValueError, match="kind"):
        load_policy(other)
    # parameters that do not fit the stored architecture
    params, spec, extra = gee.load_checkpoint(s["policy"])
    params["policy.0.weight"] = params["policy.0.weight"][:, :-1]
    bad = tmp_path / "badshape.npz"
    gee.save_checkpoint(bad, params, spec)
    with pytest.raises(ValueError, match="policy.0.weight"):
        load_policy(bad)
    # observations that do not fit the policy
    pol = load_policy(s["policy"])
    obs = _env().reset()
    with pytest.raises(ValueError, match="neighbors"):
        pol.act({k: v for k, v in obs.items() if not k.startswith("neighbors")})
    obs["local"] = obs["local"][:, :2]
    with pytest.raises(ValueError, match="local"):
        pol.act(obs)


class CountingEnv:
    def __init__(self, venv):
        self.venv, self.calls = venv, 0

    def __getattr__(self, name):
        return getattr(self.venv, name)

    def reset(self):
        self.calls += 1
        return self.venv.reset()

    def step(self, a):
        self.calls += 1
        return self.venv.step(a)


@pytest.mark.parametrize("kwargs,match", [
    (dict(network=dict(NET, local_dim=5)), "local_dim"),
    (dict(network=dict(NET, action_dim=3)), "action_dim"),
    (dict(network=dict(NET, entity_dims={"targets": 3})), "entity_dims"),
    (dict(iterations=0), "iterations"),
    (dict(checkpoint_every=0), "checkpoint_every"),
    (dict(max_seconds=0), "max_seconds"),
    (dict(config=PPOConfig(num_steps_per_env=2, num_mini_batches=100)), "num_mini_batches"),
])
def test_bad_arguments_fail_before_any_work(tmp_path, kwargs, match):
    env = CountingEnv(_env())
    args = dict(iterations=2, config=CFG, network=NET, verbose=False)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        train(env, tmp_path / "out", **args)
    assert env.calls == 0 and not (tmp_path / "out").exists()


def test_bad_config_values_raise_at_construction():
    with pytest.raises(ValueError, match="clip_param"):
        PPOConfig(clip_param=-0.1)
    with pytest.raises(ValueError, match="num_mini_batches"):
        PPOConfig(num_mini_batches=0)


class OtherDimsEnv(PointMassVecEnv):
    entity_dims = {"targets": 3, "neighbors": 4, "boxes": 2}


def test_resume_checks_dimensions_and_config(tmp_path):
    train(_env(), tmp_path, iterations=3, config=CFG, network=NET, seed=0, stop_after=1, verbose=False, plot=False)
    with pytest.raises(ValueError, match="config differs"):
        train(_env(), tmp_path, iterations=3, config=PPOConfig(), resume=True, verbose=False)
    env = CountingEnv(OtherDimsEnv(n_envs=4, seed=11, max_steps=12))
    with pytest.raises(ValueError, match="do not match the environment"):
        train(env, tmp_path, iterations=3, resume=True, verbose=False)
    assert env.calls == 0
    with pytest.raises(ValueError, match="already at iteration"):
        train(_env(), tmp_path, iterations=1, resume=True, verbose=False)


def test_wall_time_cap_ends_early_with_policy_and_checkpoint(tmp_path):
    # A cap far below one iteration's time: exactly one iteration runs, and the
    # run still leaves a loadable policy, a current checkpoint and the curves.
    s = train(_env(), tmp_path, iterations=50, config=CFG, network=NET, seed=0, verbose=False,
              max_seconds=1e-9)
    assert s["budget_hit"] and s["iteration"] == 1
    assert os.path.exists(s["policy"]) and os.path.exists(s["png"])
    assert gee.load_checkpoint(s["checkpoint"])[1]["iteration"] == 1
    load_policy(s["policy"])
    full = train(_env(), tmp_path / "b", iterations=2, config=CFG, network=NET, seed=0, verbose=False,
                 plot=False, max_seconds=3600)
    assert not full["budget_hit"] and full["iteration"] == 2


class RecordingEnv:
    """Wraps a venv and keeps, per step, the slot mask before the step and the info."""

    def __init__(self, venv):
        self.venv, self.masks, self.infos = venv, [], []
        self._mask = None

    def __getattr__(self, name):
        return getattr(self.venv, name)

    def reset(self):
        obs = self.venv.reset()
        self._mask = obs["agent_mask"].copy()
        return obs

    def step(self, actions):
        out = self.venv.step(actions)
        self.masks.append(self._mask)
        self.infos.append((out[2].copy(), out[3].copy(), out[4]))
        self._mask = out[0]["agent_mask"].copy()
        return out


def test_time_outs_bootstrap_from_final_obs_and_terminations_do_not(tmp_path, monkeypatch):
    import rl.trainer as trainer
    calls = []
    real = trainer.bootstrap_time_outs

    def spy(rewards, truncated, terminated, final_values, gamma):
        calls.append(np.array(final_values, copy=True))
        return real(rewards, truncated, terminated, final_values, gamma)
    monkeypatch.setattr(trainer, "bootstrap_time_outs", spy)
    env = RecordingEnv(PointMassVecEnv(n_envs=4, seed=11, max_steps=3))
    train(env, tmp_path, iterations=1, config=CFG, network=NET, seed=0, verbose=False, plot=False)
    # the network before its first update: same architecture, same seed
    ac0 = gee.ActorCritic(local_dim=env.local_dim, entity_dims=env.entity_dims, action_dim=env.action_dim,
                          seed=0, **NET)
    n_time_outs = 0
    for final_v, mask, (term, trunc, info) in zip(calls, env.masks, env.infos):
        time_out = trunc & ~term & mask
        assert np.all(final_v[~time_out] == 0), "only time-outs may be bootstrapped"
        if time_out.any():
            fo = {k: v[time_out] for k, v in info["final_obs"].items()}
            np.testing.assert_allclose(final_v[time_out], ac0.forward(fo)["value"], rtol=1e-12)
            n_time_outs += int(time_out.sum())
    assert n_time_outs > 0, "the test episode length must produce time-outs"


def test_smooth_is_a_trailing_mean_of_the_finite_values():
    from rl.plotting import smooth
    y = np.array([np.nan, 1.0, 3.0, np.nan, 5.0, 7.0])
    np.testing.assert_allclose(smooth(y, 2), [np.nan, 1.0, 2.0, 3.0, 5.0, 6.0])
    np.testing.assert_allclose(smooth(y, 1), [np.nan, 1.0, 3.0, np.nan, 5.0, 7.0])


def test_a_resumed_run_marks_its_first_row_and_the_curves_draw_it(tmp_path):
    from rl.plotting import plot_learning_curves
    train(_env(), tmp_path / "r", iterations=2, config=CFG, network=NET, seed=3, verbose=False, plot=False)
    s = train(_env(), tmp_path / "r", iterations=4, seed=3, resume=True, verbose=False, plot=False)
    rows = list(csv.DictReader(open(s["csv"])))
    assert [r["resumed"] for r in rows] == ["", "", "1", ""]
    (tmp_path / "r" / "validation.csv").write_text("iteration,agent_steps,time_s,success_rate\n2,64,1.0,0.5\n")
    png = plot_learning_curves(s["csv"], tmp_path / "r" / "curves.png")
    assert os.path.getsize(png) > 10_000


def test_linear_schedule_is_timed_by_the_run_and_survives_resume(tmp_path):
    """lr of iteration i (1-based) is lr0 * (1 - (i - 1) / iterations), also after a resume."""
    cfg = PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2, schedule="linear",
                    learning_rate=4e-3)
    train(_env(), tmp_path / "r", 4, cfg, NET, seed=0, stop_after=2, verbose=False, plot=False)
    train(_env(), tmp_path / "r", 4, cfg, NET, seed=0, resume=True, verbose=False, plot=False)
    with open(tmp_path / "r" / "progress.csv") as f:
        lrs = [float(r["learning_rate"]) for r in csv.DictReader(f)]
    assert lrs == pytest.approx([4e-3, 3e-3, 2e-3, 1e-3])


def test_init_policy_starts_a_new_run_from_a_policys_parameters(tmp_path):
    """init_policy copies every parameter (encoders, both heads) into the fresh network; a different
    architecture, a normalised policy or a missing file is a clear ValueError; a resume ignores it."""
    from rl.run import Run, init_parameters
    from rl.trainer import TrainConfig
    src = train(_env(), tmp_path / "src", 2, CFG, NET, seed=3, verbose=False, plot=False)["policy"]
    theirs = load_policy(src).ac.params
    run = Run.start(_env(), tmp_path / "ft", CFG, NET, TrainConfig(iterations=1, seed=0, init_policy=src), None)
    fresh = gee.ActorCritic(local_dim=run.ac.local_dim, entity_dims=run.ac.config["entity_dims"],
                            action_dim=run.ac.action_dim, seed=0, **NET)
    for k, v in run.ac.params.items():
        np.testing.assert_array_equal(v, theirs[k])
        assert not np.array_equal(fresh.params[k], theirs[k]) or "bias" in k   # not what a fresh init gives
    # the whole run: its first update starts from the policy (same seed, same data: the same run)
    a = train(_env(), tmp_path / "a", 1, CFG, NET, seed=5, verbose=False, plot=False, init_policy=src)["ac"]
    b = train(_env(), tmp_path / "b", 1, CFG, dict(NET, seed=99), seed=5, verbose=False, plot=False,
              init_policy=src)["ac"]
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])              # the init seed no longer matters
    other = gee.ActorCritic(local_dim=run.ac.local_dim, entity_dims=run.ac.config["entity_dims"],
                            action_dim=run.ac.action_dim, **dict(NET, policy_hidden=(8,)))
    with pytest.raises(ValueError, match=r"architecture differs .*policy_hidden"):
        init_parameters(other, src)
    with pytest.raises(ValueError, match="is not a file"):
        init_parameters(run.ac, tmp_path / "missing.npz")
    normed = train(_env(), tmp_path / "n", 1, PPOConfig(num_steps_per_env=8, num_learning_epochs=1, num_mini_batches=2,
                                                         normalize_observations=True), NET, seed=0,
                   verbose=False, plot=False)["policy"]
    with pytest.raises(ValueError, match="observation normalisation"):
        init_parameters(run.ac, normed)
    # resuming ignores it: the checkpoint's parameters continue
    train(_env(), tmp_path / "r", 2, CFG, NET, seed=0, stop_after=1, verbose=False, plot=False)
    resumed = train(_env(), tmp_path / "r", 2, None, None, seed=0, resume=True, verbose=False, plot=False,
                    init_policy=src)["ac"]
    straight = train(_env(), tmp_path / "s", 2, CFG, NET, seed=0, verbose=False, plot=False)["ac"]
    for k in straight.params:
        np.testing.assert_array_equal(resumed.params[k], straight.params[k])


def test_init_policy_with_padded_entity_inputs_computes_the_checkpoints_function(tmp_path):
    """pad_entity_inputs: a soccer policy trained without ball_features starts a run with them; its
    encoders' first layers get zero weights for the two new inputs, every other parameter is copied,
    so alpha, beta and the value on the wider rows equal the checkpoint's on the paper's rows
    (float64, exactly). Without the flag, with rows shorter than the checkpoint's, or for the
    concatenation encoder, a clear ValueError."""
    import sim
    from rl.run import Run, init_parameters
    from rl.trainer import TrainConfig
    kw = dict(n_robots=3, n_opponents=2, opponent="bot", record=False)
    net = dict(NET, dtype=np.float64)
    src = train(sim.make_vec("soccer", n_envs=2, seed=0, **kw), tmp_path / "src", 1, CFG, net, seed=2,
                verbose=False, plot=False)["policy"]
    wide = sim.make_vec("soccer", n_envs=2, seed=0, ball_features=True, **kw)
    run = Run.start(wide, tmp_path / "ft", CFG, net,
                    TrainConfig(iterations=1, seed=0, init_policy=src, init_pad_entity_inputs=True), None)
    old = load_policy(src).ac
    for k, v in run.ac.params.items():
        if k.endswith("mlp.0.weight") and k.startswith("encoders."):
            D = old.params[k].shape[1]
            assert v.shape[1] == D + 2 and not v[:, D:].any()
            np.testing.assert_array_equal(v[:, :D], old.params[k])
        else:
            np.testing.assert_array_equal(v, old.params[k])
    plain, rich = (sim.make("soccer", seed=3, **kw), sim.make("soccer", seed=3, ball_features=True, **kw))
    o_plain, o_rich = plain.reset(seed=3), rich.reset(seed=3)
    for _ in range(4):
        a = np.tile([0.8, 0.1, 0.3], (3, 1))
        o_plain, o_rich = plain.step(a)[0], rich.step(a)[0]
    assert o_rich["teammates"][..., -2:].any()                              # the new inputs are not zero
    want, got = old.forward(o_plain), run.ac.forward(o_rich)
    for key in ("alpha", "beta", "value"):
        np.testing.assert_array_equal(got[key], want[key])
    with pytest.raises(ValueError, match="entity_dims"):
        init_parameters(run.ac, src)                                         # no padding asked for
    narrow = gee.ActorCritic(local_dim=15, entity_dims={"teammates": 14, "opponents": 15}, action_dim=3, **net)
    with pytest.raises(ValueError, match="at least as long"):
        init_parameters(narrow, src, pad_entity_inputs=True)
    concat = gee.ActorCritic(local_dim=15, entity_dims={"teammates": 17, "opponents": 17}, action_dim=3,
                             encoder="concat", max_entities=4, **net)
    with pytest.raises(ValueError, match="GEE encoder"):
        init_parameters(concat, src, pad_entity_inputs=True)
