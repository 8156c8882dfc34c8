"""rl.normalizer (running observation statistics, reward scaling) and the trainer options that
use them: normalised policies load and act the same, terminal time-outs, resume."""

import numpy as np
import pytest

import gee
from rl import PPO, PPOConfig, load_policy, train
from rl.normalizer import ObsNormalizer, RewardScaler, RunningMeanVar
from rl.pointmass import PointMassVecEnv
from rl.ppo import RolloutStorage
from rl.trainer import collect_rollout

NET = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(16,), value_hidden=(16,))


def test_running_mean_var_merges_batches_exactly():
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (1, 7, 0, 30, 2)]
    st = RunningMeanVar(4)
    for p in parts:
        st.update(p)
    allx = np.concatenate(parts)
    np.testing.assert_allclose(st.mean, allx.mean(0), rtol=1e-12)
    np.testing.assert_allclose(st.var, allx.var(0), rtol=1e-12)
    assert st.count == len(allx)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        st.update(np.zeros((3, 5)))


def _obs(rng, n=6, k=3):
    mask = rng.random((n, k)) < 0.6
    mask[0] = False                                    # an agent that sees no entity
    return {"local": rng.normal(10.0, 5.0, (n, 2)), "goals": rng.normal(-20.0, 0.5, (n, k, 3)),
            "goals_mask": mask, "agent_mask": np.array([True] * (n - 1) + [False])}


def test_obs_normalizer_counts_only_real_entities_and_live_agents_and_zeroes_padding():
    rng = np.random.default_rng(1)
    obs = _obs(rng)
    norm = ObsNormalizer({"local": 2, "goals": 3})
    norm.update(obs)
    live = obs["agent_mask"]
    real = obs["goals_mask"] & live[:, None]
    np.testing.assert_allclose(norm.stats["local"].mean, obs["local"][live].mean(0), rtol=1e-12)
    np.testing.assert_allclose(norm.stats["goals"].mean, obs["goals"][real].mean(0), rtol=1e-12)
    np.testing.assert_allclose(norm.stats["goals"].var, obs["goals"][real].var(0), rtol=1e-12)
    out = norm.normalize(obs)
    assert np.all(out["goals"][~obs["goals_mask"]] == 0.0)           # padding stays exactly zero
    z = (obs["goals"][real] - obs["goals"][real].mean(0)) / np.sqrt(obs["goals"][real].var(0) + norm.eps)
    np.testing.assert_allclose(out["goals"][real], np.clip(z, -5, 5), rtol=1e-9)
    assert out["goals_mask"] is obs["goals_mask"] and out["agent_mask"] is obs["agent_mask"]
    far = dict(obs, local=np.full((6, 2), 1e6))
    assert np.all(norm.normalize(far)["local"] == 5.0)                # clipped at 5 std
    again = ObsNormalizer.from_state_dict(norm.state_dict())
    for k in ("local", "goals"):
        np.testing.assert_array_equal(again.normalize(obs)[k], out[k])
    with pytest.raises(ValueError, match="lacks"):
        ObsNormalizer.from_state_dict({k: v for k, v in norm.state_dict().items() if not k.endswith("clip")})
    with pytest.raises(ValueError, match="local"):
        ObsNormalizer({"goals": 3})


def test_reward_scaler_divides_by_the_std_of_discounted_returns_reset_at_episode_ends():
    sc = RewardScaler(n_slots=2, gamma=0.5)
    live = np.array([True, False])
    r1 = sc.scale(np.array([2.0, 9.0]), np.array([False, False]), live)
    np.testing.assert_array_equal(r1, [2.0, 0.0])                      # no statistics yet: unscaled
    sc.scale(np.array([4.0, 9.0]), np.array([True, False]), live)       # G = 0.5 * 2 + 4 = 5, episode ends
    sc.scale(np.array([1.0, 9.0]), np.array([False, False]), live)      # G restarts: 1
    sc.commit()
    G = np.array([2.0, 5.0, 1.0])
    assert sc.std == pytest.approx(np.sqrt(G.var() + 1e-8))
    r = sc.scale(np.array([3.0, 3.0]), np.array([False, False]), np.array([True, True]))
    np.testing.assert_allclose(r, np.array([3.0, 3.0]) / np.sqrt(G.var() + 1e-8))
    st = sc.state_dict()
    other = RewardScaler(2, 0.5)
    other.load_state_dict(st)
    assert other.std == sc.std and np.array_equal(other.returns, sc.returns)
    with pytest.raises(ValueError, match="slots"):
        RewardScaler(3, 0.5).load_state_dict(st)


def test_terminal_time_outs_are_not_bootstrapped_and_their_target_is_the_reward():
    env = PointMassVecEnv(n_envs=4, seed=2, max_steps=3)
    ac = gee.ActorCritic(env.local_dim, env.entity_dims, env.action_dim, seed=0, **NET)
    for bootstrap in (False, True):
        cfg = PPOConfig(num_steps_per_env=7, num_mini_batches=2, bootstrap_time_outs=bootstrap)
        ppo = PPO(ac, cfg)
        storage = RolloutStorage(7, list(env.entity_dims))
        collect_rollout(env, env.reset(), ppo, storage, np.random.default_rng(0))
        d = storage.data
        ended = d["done"] & d["mask"]
        assert ended.any()
        # a step that ends an episode: GAE's target R = A + V = r (nothing after it) ...
        diff = d["returns"][ended] - d["reward"][ended]
        if not bootstrap:
            np.testing.assert_allclose(diff, 0.0, atol=1e-12)
        else:                        # ... and with bootstrapping r already holds gamma V(final_obs)
            assert np.abs(diff).max() < 1e-12 and np.any(d["reward"][ended] != 0)


def test_normalised_scaled_run_resumes_bit_identically_and_its_policy_applies_the_statistics(tmp_path):
    cfg = PPOConfig(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2, normalize_observations=True,
                    scale_rewards=True, bootstrap_time_outs=False)

    def env():
        return PointMassVecEnv(n_envs=4, seed=11, max_steps=12)
    full = train(env(), tmp_path / "full", iterations=4, config=cfg, network=NET, seed=3, verbose=False, plot=False)
    train(env(), tmp_path / "split", iterations=4, config=cfg, network=NET, seed=3, stop_after=2, verbose=False,
          plot=False)
    resumed = train(env(), tmp_path / "split", iterations=4, seed=3, resume=True, verbose=False, plot=False)
    for k, v in full["ac"].params.items():
        np.testing.assert_array_equal(v, resumed["ac"].params[k], err_msg=k)
    policy = load_policy(full["policy"])
    _, _, arrays = gee.load_checkpoint(full["checkpoint"])
    norm = ObsNormalizer.from_state_dict(arrays)
    assert norm.stats["local"].count > 0 and policy.obs_norm is not None
    obs = env().reset()
    np.testing.assert_array_equal(policy.network_input(obs)["local"], norm.normalize(obs)["local"])
    raw = policy.ac.forward(obs)
    normed = policy.ac.forward(norm.normalize(obs))
    m = policy.act(obs, deterministic=True)[obs["agent_mask"]]
    expect = policy.action_low + (policy.action_high - policy.action_low) * (
        normed["alpha"] / (normed["alpha"] + normed["beta"]))
    np.testing.assert_allclose(m, expect[obs["agent_mask"]], rtol=1e-6)
    assert not np.allclose(raw["alpha"], normed["alpha"])              # the statistics matter
