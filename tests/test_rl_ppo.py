"""rl.ppo: GAE, time-outs, clipping, the loss gradient, adaptive lr, normalisation, config checks."""

import dataclasses

import numpy as np
import pytest

import gee
from rl import PPO, PPOConfig, beta
from rl.ppo import (RolloutStorage, adaptive_lr, linear_lr, bootstrap_time_outs, explained_variance, gae, normalize,
                    ppo_loss)


# ---------------------------------------------------------------- GAE and time-outs

def test_gae_hand_computed():
    r = np.array([[1.0], [2.0], [3.0]])
    v = np.array([[0.5], [1.0], [1.5]])
    dones = np.zeros((3, 1), bool)
    g, lam = 0.9, 0.8
    adv, ret = gae(r, v, dones, last_values=np.array([2.0]), gamma=g, lam=lam)
    d2 = 3 + 0.9 * 2.0 - 1.5             # 3.3
    d1 = 2 + 0.9 * 1.5 - 1.0             # 2.35
    d0 = 1 + 0.9 * 1.0 - 0.5             # 1.4
    a2 = d2
    a1 = d1 + 0.72 * a2                  # 4.726
    a0 = d0 + 0.72 * a1                  # 4.80272
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-14)
    np.testing.assert_allclose(ret[:, 0], [a0 + 0.5, a1 + 1.0, a2 + 1.5], rtol=1e-14)


def test_gae_cuts_at_episode_end_and_is_vectorised_over_slots():
    r = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    v = np.array([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]])
    dones = np.array([[False, False], [True, False], [False, False]])
    adv, _ = gae(r, v, dones, np.array([2.0, 2.0]), gamma=0.9, lam=0.8)
    # slot 0: the episode ends at t=1 -> no bootstrap from V[2], no advantage flows back.
    a2 = 3 + 0.9 * 2.0 - 1.5
    a1 = 2 - 1.0
    a0 = (1 + 0.9 * 1.0 - 0.5) + 0.72 * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-14)
    # slot 1 is the uninterrupted case of the previous test
    np.testing.assert_allclose(adv[:, 1], [4.80272, 4.726, 3.3], rtol=1e-14)


def test_termination_vs_time_out():
    gamma = 0.99
    final_v = np.array([5.0, 5.0, 5.0, 5.0])
    reward = np.array([1.0, 1.0, 1.0, 1.0])
    terminated = np.array([True, False, True, False])
    truncated = np.array([False, True, True, False])
    r = bootstrap_time_outs(reward, truncated, terminated, final_v, gamma)
    # termination: no bootstrap; time-out: + gamma V(final); both: termination wins; neither: unchanged.
    np.testing.assert_array_equal(r, [1.0, 1.0 + gamma * 5.0, 1.0, 1.0])
    # The returns that GAE builds from them (one step, episode ended for the first three).
    dones = (terminated | truncated)[None]
    _, ret = gae(r[None], np.zeros((1, 4)), dones, last_values=np.full(4, 7.0), gamma=gamma, lam=0.95)
    np.testing.assert_allclose(ret[0], [1.0, 1.0 + gamma * 5.0, 1.0, 1.0 + gamma * 7.0])


def test_advantage_normalisation_uses_live_entries_only():
    rng = np.random.default_rng(0)
    adv = rng.normal(3.0, 2.0, size=(6, 5))
    mask = rng.random((6, 5)) < 0.6
    out = normalize(adv, mask)
    assert abs(out[mask].mean()) < 1e-12 and abs(out[mask].std() - 1) < 1e-6
    assert np.all(out[~mask] == 0)
    adv2 = adv.copy()
    adv2[~mask] = 1e6  # whatever sits in dead slots changes nothing
    np.testing.assert_array_equal(normalize(adv2, mask), out)


def test_explained_variance():
    ret = np.array([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(ret, ret) == 1.0
    assert abs(explained_variance(np.full(4, ret.mean()), ret)) < 1e-15


# ---------------------------------------------------------------- clipping

CFG = PPOConfig(entropy_coef=0.0, value_loss_coef=1.0)


def _batch(x, old_logp, adv, old_v, ret):
    return {"x": x, "log_prob": old_logp, "advantages": adv, "value": old_v, "returns": ret}


def _ratio_batch(ratios, adv):
    """Batch whose ratios under alpha = beta = 2 are exactly ``ratios``."""
    B = len(ratios)
    a = np.full((B, 1), 2.0)
    x = np.full((B, 1), 0.3)
    logp = beta.log_prob(x, a, a).sum(axis=1)
    v = np.zeros(B)
    return a, v, _batch(x, logp - np.log(ratios), np.asarray(adv, float), v, v)


def test_surrogate_clipping_branches():
    ratios = np.array([1.5, 1.5, 0.5, 0.5, 1.1])
    adv = np.array([1.0, -1.0, 1.0, -1.0, 2.0])
    a, v, batch = _ratio_batch(ratios, adv)
    loss, grads, stats = ppo_loss(a, a, v, batch, CFG)
    # Per sample: max(-A r, -A clip(r, 0.8, 1.2)).
    expect = [-1.0 * 1.2, 1.0 * 1.5, -1.0 * 0.5, 1.0 * 0.8, -2.0 * 1.1]
    assert loss == pytest.approx(np.mean(expect), rel=1e-12)
    assert stats["clip_fraction"] == pytest.approx(4 / 5)
    # Clipped (A>0, r>1+eps) and (A<0, r<1-eps): zero gradient; the others pass -A r dlogp.
    ga, _ = beta.log_prob_grad(batch["x"], a, a)
    want = (np.array([0.0, 1.0 * 1.5, -1.0 * 0.5, 0.0, -2.0 * 1.1]) / 5)[:, None] * ga
    np.testing.assert_allclose(grads["alpha"], want, rtol=1e-12)
    assert grads["alpha"][0, 0] == 0 and grads["alpha"][3, 0] == 0


def test_value_clipping_branches():
    B = 5
    a = np.full((B, 1), 2.0)
    x = np.full((B, 1), 0.5)
    # The last sample is inside the clip range, but V_old + (V - V_old) != V by
    # one ulp: the tie must still count as unclipped (a bug the full gradient check caught).
    old_v = np.array([0.0, 0.0, 0.0, 0.0, -0.2018995857398896])
    v = np.array([0.5, 0.5, 0.1, -0.5, -0.002215208879962564])
    ret = np.array([1.0, -1.0, 1.0, 0.3, 1.0])
    assert old_v[4] + np.clip(v[4] - old_v[4], -0.2, 0.2) != v[4]
    logp = beta.log_prob(x, a, a).sum(axis=1)
    batch = _batch(x, logp, np.zeros(B), old_v, ret)
    loss, grads, stats = ppo_loss(a, a, v, batch, CFG)
    vc = old_v + np.clip(v - old_v, -0.2, 0.2)
    l1, l2 = (v - ret) ** 2, (vc - ret) ** 2
    assert stats["value_loss"] == pytest.approx(np.maximum(l1, l2).mean(), rel=1e-12)
    # 0: V moved towards R past the clip -> clipped loss is larger -> no gradient.
    # 1: V moved away from R -> unclipped loss is larger -> 2 (V - R) / B.
    # 2, 4: inside the clip range -> unclipped.  3: away from R, outside -> unclipped.
    np.testing.assert_allclose(grads["value"], [0.0, 2 * 1.5 / B, 2 * -0.9 / B, 2 * -0.8 / B,
                                                2 * (v[4] - 1.0) / B], rtol=1e-12)
    no_clip = dataclasses.replace(CFG, use_clipped_value_loss=False)
    _, g2, _ = ppo_loss(a, a, v, batch, no_clip)
    np.testing.assert_allclose(g2["value"], 2 * (v - ret) / B, rtol=1e-12)


def test_ppo_loss_gradient_wrt_outputs_matches_finite_differences():
    rng = np.random.default_rng(1)
    B, m = 12, 3
    a = 1 + 3 * rng.random((B, m))
    b = 1 + 3 * rng.random((B, m))
    x = beta.sample(a, b, rng)
    old_logp = beta.log_prob(x, a * 1.1, b * 0.9).sum(axis=1)
    batch = _batch(x, old_logp, rng.normal(size=B), rng.normal(size=B), rng.normal(size=B))
    v = batch["value"] + rng.normal(scale=0.3, size=B)
    cfg = PPOConfig(entropy_coef=0.01, value_loss_coef=0.7)
    _, grads, stats = ppo_loss(a, b, v, batch, cfg)
    assert 0 < stats["clip_fraction"] < 1  # both branches present
    num = {}
    num["alpha"] = gee.gradcheck(lambda z: np.array(ppo_loss(z, b, v, batch, cfg)[0]), a, np.array(1.0))
    num["beta"] = gee.gradcheck(lambda z: np.array(ppo_loss(a, z, v, batch, cfg)[0]), b, np.array(1.0))
    num["value"] = gee.gradcheck(lambda z: np.array(ppo_loss(a, b, z, batch, cfg)[0]), v, np.array(1.0))
    for k in num:
        assert gee.rel_error_norm(grads[k], num[k]) <= 1e-7, k


# ---------------------------------------------------------------- the whole loss through the network

def _small_ac(seed=0):
    return gee.ActorCritic(local_dim=3, entity_dims={"targets": 3, "neighbors": 4}, action_dim=2,
                           encoder_hidden=(6,), encoder_out=4, policy_hidden=(8,), value_hidden=(8,),
                           seed=seed, dtype=np.float64)


def _random_obs(rng, B, kt=3, kn=2):
    return {"local": rng.normal(size=(B, 3)),
            "targets": rng.normal(size=(B, kt, 3)), "targets_mask": rng.random((B, kt)) < 0.7,
            "neighbors": rng.normal(size=(B, kn, 4)), "neighbors_mask": rng.random((B, kn)) < 0.5}


def test_full_ppo_loss_gradient_wrt_every_parameter():
    rng = np.random.default_rng(2)
    ac = _small_ac(0)
    B = 16
    obs = _random_obs(rng, B)
    # Rollout data from a slightly different policy so ratios differ from 1 (some clipped).
    old = _small_ac(1)
    for k in ac.params:
        old.params[k][...] = ac.params[k] + 0.3 * rng.normal(size=ac.params[k].shape)
    out_old = old.forward(obs)
    x = beta.sample(out_old["alpha"], out_old["beta"], rng)
    batch = {"obs": obs, "x": x, "log_prob": beta.log_prob(x, out_old["alpha"], out_old["beta"]).sum(axis=1),
             "value": out_old["value"], "returns": out_old["value"] + rng.normal(size=B),
             "advantages": rng.normal(size=B)}
    ppo = PPO(ac, PPOConfig(entropy_coef=0.01))
    _, stats, _ = ppo.loss_and_grad(batch)
    assert 0 < stats["clip_fraction"] < 1
    analytic = {k: g.copy() for k, g in ac.grads.items()}

    def loss_only(_):
        out = ac.forward(obs)
        return np.array(ppo_loss(out["alpha"], out["beta"], out["value"], batch, ppo.cfg)[0])

    worst = 0.0
    for k, p in ac.params.items():
        num = gee.gradcheck(loss_only, p, np.array(1.0))
        worst = max(worst, gee.rel_error_norm(analytic[k], num))
    assert worst <= 1e-6, worst


# ---------------------------------------------------------------- storage, masks, update

def _fill_storage(rng, T, N, mask, cats=("targets", "neighbors")):
    st = RolloutStorage(T, cats)
    ac = _small_ac(0)
    for t in range(T):
        obs = _random_obs(rng, N, kt=1 + t % 3)  # entity counts vary between steps
        out = ac.forward(obs)
        x = beta.sample(out["alpha"], out["beta"], rng)
        st.add(obs, x, out["alpha"], out["beta"], out["value"],
               beta.log_prob(x, out["alpha"], out["beta"]).sum(axis=1),
               rng.normal(size=N), rng.random(N) < 0.1, mask[t])
    return st, ac


def test_minibatches_cover_live_entries_once_per_epoch():
    rng = np.random.default_rng(3)
    T, N = 5, 6
    mask = rng.random((T, N)) < 0.7
    st, _ = _fill_storage(rng, T, N, mask)
    st.finish(np.zeros(N), PPOConfig())
    mbs = list(st.minibatches(4, 2, np.random.default_rng(0)))
    assert len(mbs) == 8
    sizes = [len(mb["x"]) for mb in mbs[:4]]
    assert sum(sizes) == mask.sum() and max(sizes) - min(sizes) <= 1
    seen = np.concatenate([mb["returns"] for mb in mbs[:4]])
    np.testing.assert_array_equal(np.sort(seen), np.sort(st.data["returns"][mask]))
    assert mbs[0]["obs"]["targets"].shape[1:] == (3, 3)  # padded to the rollout's max K


def test_masked_slots_change_nothing():
    T, N = 4, 6
    mask = np.ones((T, N), bool)
    mask[:, 4:] = False  # two dead slots for the whole rollout
    results = []
    for garbage in (0.0, 1e3):
        rng = np.random.default_rng(4)
        st, _ = _fill_storage(rng, T, N, mask)
        for k in ("reward", "value", "log_prob"):
            for arr in st._data[k]:
                arr[4:] += garbage
        for o in st._obs:
            o["local"][4:] += garbage
        st.finish(np.zeros(N) + np.r_[0, 0, 0, 0, garbage, garbage], PPOConfig())
        ac = _small_ac(0)
        ppo = PPO(ac, PPOConfig())
        stats = ppo.update(st, np.random.default_rng(0))
        results.append(({k: v.copy() for k, v in ac.params.items()}, stats))
    for k in results[0][0]:
        np.testing.assert_array_equal(results[0][0][k], results[1][0][k])
    assert results[0][1] == results[1][1]


def test_update_changes_parameters_and_reports_stats():
    rng = np.random.default_rng(5)
    st, _ = _fill_storage(rng, 4, 8, np.ones((4, 8), bool))
    st.finish(np.zeros(8), PPOConfig())
    ac = _small_ac(0)
    before = {k: v.copy() for k, v in ac.params.items()}
    stats = PPO(ac, PPOConfig()).update(st, np.random.default_rng(0))
    assert any(not np.array_equal(before[k], ac.params[k]) for k in before)
    for k in ("surrogate_loss", "value_loss", "entropy", "kl", "clip_fraction", "learning_rate",
              "explained_variance", "grad_norm"):
        assert np.isfinite(stats[k]), k


# ---------------------------------------------------------------- adaptive learning rate

def test_adaptive_lr_each_branch():
    cfg = PPOConfig(desired_kl=0.01, lr_min=1e-5, lr_max=1e-2)
    assert adaptive_lr(1e-3, 0.03, cfg) == pytest.approx(1e-3 / 1.5)     # above 2x -> / 1.5
    assert adaptive_lr(1.2e-5, 0.03, cfg) == 1e-5                        # ... floored at lr_min
    assert adaptive_lr(1e-3, 0.001, cfg) == pytest.approx(1.5e-3)        # below 1/2 -> x 1.5
    assert adaptive_lr(9e-3, 0.001, cfg) == 1e-2                         # ... capped at lr_max
    assert adaptive_lr(1e-3, 0.01, cfg) == 1e-3                          # in the band -> unchanged
    assert adaptive_lr(1e-3, 0.02, cfg) == 1e-3                          # exactly 2x -> unchanged
    assert adaptive_lr(1e-3, 0.005, cfg) == 1e-3                         # exactly 1/2 -> unchanged
    assert adaptive_lr(1e-3, 0.0, cfg) == 1e-3                           # zero KL (as rsl_rl) -> unchanged


def test_fixed_schedule_keeps_the_learning_rate():
    rng = np.random.default_rng(6)
    st, _ = _fill_storage(rng, 4, 8, np.ones((4, 8), bool))
    st.finish(np.zeros(8), PPOConfig())
    ppo = PPO(_small_ac(0), PPOConfig(schedule="fixed", learning_rate=3e-3))
    assert ppo.update(st, np.random.default_rng(0))["learning_rate"] == 3e-3
    ppo = PPO(_small_ac(0), PPOConfig(schedule="adaptive", learning_rate=3e-3))
    assert ppo.update(st, np.random.default_rng(0))["learning_rate"] != 3e-3


def test_linear_schedule_anneals_to_zero_at_the_last_iteration():
    cfg = PPOConfig(schedule="linear", learning_rate=3e-4)
    assert linear_lr(0.0, cfg) == 3e-4
    assert linear_lr(0.25, cfg) == pytest.approx(2.25e-4)
    assert linear_lr(999 / 1000, cfg) == pytest.approx(3e-7)        # last of 1000 updates: lr0 / 1000
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="progress"):
            linear_lr(bad, cfg)
    rng = np.random.default_rng(6)
    st, _ = _fill_storage(rng, 4, 8, np.ones((4, 8), bool))
    st.finish(np.zeros(8), PPOConfig())
    ppo = PPO(_small_ac(0), cfg)
    # the KL of each minibatch does not move it: the lr of the whole update is lr0 * (1 - progress)
    assert ppo.update(st, np.random.default_rng(0), progress=0.5)["learning_rate"] == pytest.approx(1.5e-4)
    assert ppo.optimizer.lr == pytest.approx(1.5e-4)


# ---------------------------------------------------------------- config

def test_defaults_are_rsl_rl():
    c = PPOConfig()
    assert (c.num_learning_epochs, c.num_mini_batches, c.clip_param, c.gamma, c.lam) == (5, 4, 0.2, 0.99, 0.95)
    assert (c.value_loss_coef, c.use_clipped_value_loss, c.learning_rate, c.schedule, c.desired_kl,
            c.max_grad_norm) == (1.0, True, 1e-3, "adaptive", 0.01, 1.0)
    assert 0.003 <= c.entropy_coef <= 0.01


@pytest.mark.parametrize("field,value", [
    ("clip_param", -0.2), ("clip_param", 0.0), ("num_mini_batches", 0), ("num_learning_epochs", 0),
    ("num_mini_batches", 2.5), ("gamma", 1.5), ("lam", -0.1), ("learning_rate", 0.0),
    ("entropy_coef", -1.0), ("max_grad_norm", float("nan")), ("schedule", "cosine"),
    ("num_steps_per_env", 0), ("desired_kl", -0.01)])
def test_bad_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"PPOConfig.{field}"):
        PPOConfig(**{field: value})
