"""Self-play (rl/selfplay.py): the pool's FIFO, the draw, the snapshot rule, deterministic snapshot
opponents that are copies, scoring only matches with opponents, the checkpoint state through the
trainer, and every bad-input path."""

import numpy as np
import pytest

import gee
import sim
from rl import PPOConfig, train
from rl.policy import load_checkpoint
from rl.selfplay import SelfPlayConfig, SelfPlayVecEnv

NET = dict(encoder_hidden=(8,), encoder_out=4, policy_hidden=(16,), value_hidden=(16,))
CFG = PPOConfig(num_steps_per_env=16, num_learning_epochs=1, num_mini_batches=2)


def _venv(n_envs=2, seed=0, **kw):
    kw.setdefault("time_limit_s", 1.0)
    kw.setdefault("n_opponents", (1, 2))
    return sim.make_vec("soccer", n_envs=n_envs, seed=seed, record=False, n_robots=(1, 2), **kw)


def _attached(cfg=None, venv=None, seed=0):
    sp = SelfPlayVecEnv(venv or _venv(), cfg or SelfPlayConfig())
    ac = gee.ActorCritic(local_dim=sp.local_dim, entity_dims=sp.entity_dims, action_dim=sp.action_dim,
                         seed=seed, **NET)
    sp.attach_learner(ac, None, sp.action_low, sp.action_high)
    return sp, ac


def _perturb(ac, scale=0.5, seed=1):
    rng = np.random.default_rng(seed)
    for v in ac.params.values():
        v += scale * rng.standard_normal(v.shape).astype(v.dtype)


# ---- pool, draw, snapshot rule ----------------------------------------------------------------
def test_pool_starts_with_the_initial_policy_and_is_fifo():
    sp, ac = _attached(SelfPlayConfig(pool_size=2))
    sp.reset()
    assert [e["id"] for e in sp.pool] == [0] and sp.pool[0]["iteration"] == 0
    sp.snapshot(10)
    sp.snapshot(20)
    assert [(e["id"], e["iteration"]) for e in sp.pool] == [(1, 10), (2, 20)]      # the oldest left


def test_draw_is_the_newest_with_p_latest_else_uniform():
    sp, _ = _attached(SelfPlayConfig(p_latest=1.0))
    sp.reset()
    for it in (1, 2, 3):
        sp.snapshot(it)
    assert {sp.draw()["id"] for _ in range(50)} == {3}
    sp.cfg.p_latest = 0.0
    counts = np.bincount([sp.draw()["id"] for _ in range(4000)], minlength=4)
    assert np.all(np.abs(counts / 4000 - 0.25) < 0.03)                            # uniform over 4
    sp.cfg.p_latest = 0.5
    counts = np.bincount([sp.draw()["id"] for _ in range(4000)], minlength=4)
    assert abs(counts[3] / 4000 - (0.5 + 0.5 / 4)) < 0.03 and abs(counts[0] / 4000 - 0.125) < 0.03


def test_a_snapshot_joins_only_with_a_full_window_at_the_threshold_after_min_iterations():
    sp, _ = _attached(SelfPlayConfig(window=4, win_threshold=0.75, min_iterations=10))
    sp.reset()
    sp.window.extend(["win", "win", "win"])                 # window not full
    assert sp.after_update(20)["snapshot_joined"] == 0
    sp.window.append("loss")                                # full, 3/4 = threshold ...
    out = sp.after_update(5)                                # ... but only 5 iterations since the last (0)
    assert out["snapshot_joined"] == 0 and out["pool_win_rate"] == 0.75 and out["pool_loss_rate"] == 0.25
    out = sp.after_update(10)
    assert out["snapshot_joined"] == 1 and out["pool_size"] == 2 and out["pool_newest_iteration"] == 10
    assert len(sp.window) == 0                              # the window starts afresh
    sp.window.extend(["win", "draw", "win", "loss"])        # 2/4 < threshold
    assert sp.after_update(40)["snapshot_joined"] == 0
    assert np.isnan(SelfPlayVecEnv(_venv(), SelfPlayConfig()).rates()["pool_win_rate"])


def test_snapshot_opponents_are_frozen_copies_acting_with_the_beta_mean():
    sp, ac = _attached()
    sp.reset()
    env = sp.envs[0]
    obs = env.opponent_observation()
    from rl.policy import Policy
    before = Policy(ac, sp.action_low, sp.action_high).act(obs, deterministic=True)
    assert env.opponent_kind == "policy"
    np.testing.assert_array_equal(env.opponent.act(obs, deterministic=True), before)
    _perturb(ac)                                            # the learner moves on; the snapshot does not
    np.testing.assert_array_equal(env.opponent.act(obs, deterministic=True), before)
    assert not np.array_equal(Policy(ac, sp.action_low, sp.action_high).act(obs, deterministic=True), before)
    # and the env commands its opponents with exactly that action
    from sim.soccer_opponent import opponent_commands
    np.testing.assert_array_equal(opponent_commands([env])[0], before)


def test_matches_are_scored_against_their_opponent_and_redrawn_and_zero_opponents_do_not_count():
    sp, _ = _attached(SelfPlayConfig(p_latest=0.0), venv=_venv(n_envs=3, n_opponents=(0, 1)))
    sp.reset()
    sp.snapshot(1)
    ended, counted = 0, 0
    actions = np.zeros((sp.n_slots, 3))
    for _ in range(40):
        _, _, _, _, info = sp.step(actions)
        for ep in info["episodes"]:
            ended += 1
            counted += ep["n_opponents"] > 0
            assert ep["opponent_id"] in (0, 1)
    assert ended >= 6 and 0 < counted < ended               # both kinds of match happened
    assert len(sp.window) == counted == sum(sp.totals.values())
    assert sp.n_slots == sp.venv.n_slots                    # opponents never take learner slots


def test_scripted_opponents_in_the_mix_are_played_and_kept_out_of_the_pool_window():
    """p_bot / p_still send matches to the bot (strength uniform in [bot_strength_min, 1]) or to still
    robots; their outcomes land in their own window, never in the pool's, and only they get columns."""
    sp, _ = _attached(SelfPlayConfig(p_bot=0.5, p_still=0.5, bot_strength_min=0.25, window=50),
                      venv=_venv(n_envs=3, n_opponents=(1, 1)))
    sp.reset()
    seen = {"bot": 0, "still": 0}
    actions = np.zeros((sp.n_slots, 3))
    for _ in range(60):
        kinds = [e.opponent_kind for e in sp.envs]
        for e, choice in zip(sp.envs, sp.assigned):            # the env plays what was assigned
            if choice == "still":
                assert e.opponent_kind == "still"
            else:
                assert choice[0] == "bot" and 0.25 <= choice[1] <= 1.0
                assert e.opponent_kind == "bot" and e.opponent.strength == choice[1]
        _, _, _, _, info = sp.step(actions)
        for ep in info["episodes"]:
            seen[kinds[ep["env"]]] += 1
    assert seen["bot"] > 0 and seen["still"] > 0
    assert len(sp.window) == 0 and sum(sp.totals.values()) == 0     # no pool match happened
    assert len(sp.mixed["bot"]) == seen["bot"] and len(sp.mixed["still"]) == seen["still"]
    rates = sp.rates()
    assert np.isnan(rates["pool_win_rate"])
    for kind in ("bot", "still"):
        assert sum(rates[f"mix_{kind}_{o}_rate"] for o in ("win", "draw", "loss")) == pytest.approx(1.0)
    assert not any(k.startswith("mix_") for k in _attached()[0].rates())   # no mix, no columns
    strengths = {c[1] for c in sp.assigned if isinstance(c, list)}
    sp.cfg.p_bot, sp.cfg.p_still, sp.cfg.bot_strength_min = 1.0, 0.0, 1.0
    assert all(sp.draw_match() == ["bot", 1.0] for _ in range(10))
    sp.cfg.bot_strength_min = 0.25
    drawn = [sp.draw_match()[1] for _ in range(400)]
    assert min(drawn) >= 0.25 and max(drawn) <= 1.0 and abs(np.mean(drawn) - 0.625) < 0.05
    sp.cfg.bot_strength_max = sp.bot_strength_now = 0.5          # the full-strength bot kept out
    drawn = [sp.draw_match()[1] for _ in range(400)]
    assert min(drawn) >= 0.25 and max(drawn) <= 0.5
    assert strengths                                             # the loop saw bots of drawn strength


def test_without_a_mix_the_draws_are_those_of_the_pool_alone():
    """p_bot = p_still = 0 draws nothing extra: the pool's RNG stream, and so every old run, is unchanged."""
    sp, _ = _attached(SelfPlayConfig(p_latest=0.5))
    twin, _ = _attached(SelfPlayConfig(p_latest=0.5))
    for s in (sp, twin):
        s.reset()
        for it in (1, 2, 3):
            s.snapshot(it)
    assert [sp.draw_match() for _ in range(50)] == [twin.draw()["id"] for _ in range(50)]


def test_the_bot_curriculum_raises_the_strength_on_a_full_window_at_the_threshold():
    """bot_strength_step > 0: the top of the mixed bot's range starts at bot_strength_max and rises by
    the step (capped at 1) only when the last `window` bot matches reach bot_win_threshold; that
    window then starts afresh, and the draws use the new top from the next match on."""
    cfg = SelfPlayConfig(p_bot=1.0, bot_strength_min=0.0, bot_strength_max=0.5, bot_strength_step=0.3,
                         bot_win_threshold=0.6, window=10)
    sp, _ = _attached(cfg)
    sp.reset()
    assert sp.rates()["mix_bot_strength_max"] == 0.5
    sp.mixed["bot"].extend(["win"] * 6 + ["loss"] * 3)             # 9 of 10: the window is not full
    sp.after_update(1)
    assert sp.bot_strength_now == 0.5
    sp.mixed["bot"].append("draw")                                # full, 6/10 = the threshold
    row = sp.after_update(2)
    assert sp.bot_strength_now == pytest.approx(0.8) and len(sp.mixed["bot"]) == 0
    assert row["mix_bot_strength_max"] == pytest.approx(0.5)     # the row reports what this iteration played
    assert max(sp.draw_match()[1] for _ in range(200)) > 0.5     # draws reach the new top ...
    assert all(0.0 <= sp.draw_match()[1] <= 0.8 for _ in range(200))
    sp.mixed["bot"].extend(["win"] * 5 + ["loss"] * 5)           # ... below the threshold: stays
    sp.after_update(3)
    assert sp.bot_strength_now == pytest.approx(0.8)
    sp.mixed["bot"].clear()
    sp.mixed["bot"].extend(["win"] * 10)
    sp.after_update(4)
    assert sp.bot_strength_now == 1.0                             # capped at the yardstick's strength
    sp.mixed["bot"].extend(["win"] * 10)
    sp.after_update(5)
    assert sp.bot_strength_now == 1.0 and len(sp.mixed["bot"]) == 10
    fixed, _ = _attached(SelfPlayConfig(p_bot=1.0, bot_strength_min=0.0, bot_strength_max=0.5, window=10))
    fixed.reset()
    fixed.mixed["bot"].extend(["win"] * 10)
    fixed.after_update(1)
    assert fixed.bot_strength_now == 0.5                          # step 0: the range is fixed
    arrays, state = sp.trainer_state()                            # the top survives a checkpoint
    twin, _ = _attached(cfg)
    twin.load_trainer_state(arrays, state)
    assert twin.bot_strength_now == 1.0
    old = dict(state)
    old.pop("bot_strength_now")                                   # written before the curriculum existed
    twin2, _ = _attached(cfg)
    twin2.load_trainer_state(arrays, old)
    assert twin2.bot_strength_now == 0.5
    with pytest.raises(ValueError, match="bot_strength_step needs p_bot"):
        SelfPlayConfig(bot_strength_step=0.1)


# ---- checkpoint --------------------------------------------------------------------------------
def test_trainer_state_round_trip_restores_pool_rng_and_assignments_bit_for_bit():
    sp, ac = _attached(SelfPlayConfig(pool_size=3))
    sp.reset()
    for it in (5, 9):
        _perturb(ac, seed=it)
        sp.snapshot(it)
    sp.window.extend(["win", "loss"])
    arrays, state = sp.trainer_state()
    twin, _ = _attached(SelfPlayConfig(pool_size=3))
    twin.load_trainer_state(arrays, state)
    assert [e["id"] for e in twin.pool] == [e["id"] for e in sp.pool]
    for a, b in zip(sp.pool, twin.pool):
        for k in a["params"]:
            np.testing.assert_array_equal(a["params"][k], b["params"][k])
    assert twin.assigned == sp.assigned and list(twin.window) == list(sp.window)
    assert [twin.draw()["id"] for _ in range(20)] == [sp.draw()["id"] for _ in range(20)]
    twin.reset()                                            # a restored env keeps its opponent
    assert twin.assigned == state["assigned"]
    with pytest.raises(ValueError, match="self-play config"):
        _attached(SelfPlayConfig(pool_size=4))[0].load_trainer_state(arrays, state)
    old = dict(state, config={k: v for k, v in state["config"].items()   # written before the mix existed
                              if k not in ("p_bot", "p_still", "bot_strength_min",
                                                         "bot_strength_max", "bot_strength_step",
                                                         "bot_win_threshold")})
    old.pop("mixed")
    _attached(SelfPlayConfig(pool_size=3))[0].load_trainer_state(arrays, old)
    with pytest.raises(ValueError, match="self-play config"):
        _attached(SelfPlayConfig(pool_size=3, p_bot=0.2))[0].load_trainer_state(arrays, old)
    with pytest.raises(ValueError, match="envs"):
        _attached(SelfPlayConfig(pool_size=3), venv=_venv(n_envs=3))[0].load_trainer_state(arrays, state)


def test_the_trainer_checkpoints_the_pool_and_resumes_it(tmp_path):
    cfg = SelfPlayConfig(window=2, win_threshold=0.0, min_iterations=1)
    sp = SelfPlayVecEnv(_venv(), cfg)
    train(sp, tmp_path / "r", 3, CFG, NET, seed=0, stop_after=2, verbose=False, plot=False)
    saved_pool = [(e["id"], e["iteration"]) for e in sp.pool]
    saved_rng = sp.rng.bit_generator.state
    params, spec, arrays = load_checkpoint(tmp_path / "r" / "checkpoint.npz")
    assert [list(x) for x in saved_pool] == spec["venv_trainer_state"]["pool"]
    assert spec["venv_trainer_state"]["rng"] == saved_rng
    fresh = SelfPlayVecEnv(_venv(), cfg)
    with pytest.warns(UserWarning, match="fresh episodes"):
        train(fresh, tmp_path / "r", 3, None, None, seed=0, resume=True, verbose=False, plot=False)
    ids = [e["id"] for e in fresh.pool]
    assert ids[:len(saved_pool)] == [i for i, _ in saved_pool]
    for (pid, _), entry in zip(saved_pool, fresh.pool):
        for k in entry["params"]:
            np.testing.assert_array_equal(entry["params"][k], arrays[f"venv_trainer/pool/{pid}/params/{k}"])
    import csv
    with open(tmp_path / "r" / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and all(r["pool_size"] != "" for r in rows)
    # a checkpoint trained without self-play cannot be resumed with it
    plain = tmp_path / "plain"
    train(_venv(), plain, 1, CFG, NET, seed=0, verbose=False, plot=False)
    with pytest.raises(ValueError, match="holds no state"):
        train(SelfPlayVecEnv(_venv(), cfg), plain, 2, None, None, seed=0, resume=True, verbose=False, plot=False)


# ---- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [("pool_size", 0), ("window", 0), ("min_iterations", 1.5),
                                         ("p_latest", 1.5), ("win_threshold", -0.1), ("seed", "x"),
                                         ("p_bot", -0.1), ("p_still", 1.2), ("bot_strength_min", 2.0),
                                         ("bot_strength_step", 1.5), ("bot_win_threshold", -0.5),
                                         ("pool_size", True)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"SelfPlayConfig.{field}"):
        SelfPlayConfig(**{field: value})


def test_mix_probabilities_must_sum_to_at_most_one():
    with pytest.raises(ValueError, match="p_bot \\+ p_still"):
        SelfPlayConfig(p_bot=0.6, p_still=0.5)
    with pytest.raises(ValueError, match="bot_strength_min must be <= bot_strength_max"):
        SelfPlayConfig(bot_strength_min=0.8, bot_strength_max=0.5)


def test_mixed_assignments_survive_the_trainer_state_round_trip():
    cfg = SelfPlayConfig(p_bot=0.4, p_still=0.3, bot_strength_min=0.5)
    sp, _ = _attached(cfg, venv=_venv(n_envs=4))
    sp.reset()
    for _ in range(30):
        sp.step(np.zeros((sp.n_slots, 3)))
    arrays, state = sp.trainer_state()
    import json
    state = json.loads(json.dumps(state))                      # as the checkpoint stores it
    twin, _ = _attached(cfg, venv=_venv(n_envs=4))
    twin.load_trainer_state(arrays, state)
    twin.reset()
    assert twin.assigned == sp.assigned
    assert {k: list(v) for k, v in twin.mixed.items()} == {k: list(v) for k, v in sp.mixed.items()}
    for a, b in zip(sp.envs, twin.envs):
        assert a.opponent_kind == b.opponent_kind
        if a.opponent_kind == "bot":
            assert a.opponent.strength == b.opponent.strength
    assert [twin.draw_match() for _ in range(20)] == [sp.draw_match() for _ in range(20)]


def test_refuses_other_tasks_and_a_snapshot_before_attach():
    with pytest.raises(ValueError, match="soccer"):
        SelfPlayVecEnv(sim.make_vec("navigation", n_envs=1, seed=0))
    sp = SelfPlayVecEnv(_venv())
    with pytest.raises(RuntimeError, match="attach_learner"):
        sp.reset()


def test_return_unshaped_mean_leaves_the_ball_shaping_out_and_old_checkpoints_resume(tmp_path):
    """progress.csv's return_unshaped_mean is the window's mean of return - shaping_return (soccer's
    ball_approach, which undiscounted pays distance kept from the ball); a checkpoint written before
    the window held shaping_return resumes, with that field NaN for its episodes."""
    import csv
    from rl.policy import save_checkpoint
    venv = _venv(ball_shaping=1.0, opponent="still")
    train(venv, tmp_path / "r", 2, CFG, NET, seed=0, verbose=False, plot=False)
    _, spec, arrays = load_checkpoint(tmp_path / "r" / "checkpoint.npz")
    ret, shaping = arrays["window/return"], arrays["window/shaping_return"]
    assert len(ret) > 0 and np.all(np.isfinite(shaping)) and np.any(shaping != 0)
    with open(tmp_path / "r" / "progress.csv") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["return_unshaped_mean"]) == pytest.approx(float(np.mean(ret - shaping)), rel=1e-12)
    assert float(last["return_mean"]) == pytest.approx(float(np.mean(ret)), rel=1e-12)
    # the same checkpoint as an older trainer wrote it: no window/shaping_return
    params, spec, arrays = load_checkpoint(tmp_path / "r" / "checkpoint.npz")
    del arrays["window/shaping_return"]
    save_checkpoint(tmp_path / "r" / "checkpoint.npz", params, spec, arrays)
    with pytest.warns(UserWarning, match="fresh episodes"):
        train(_venv(ball_shaping=1.0, opponent="still"), tmp_path / "r", 3, None, None, seed=0, resume=True,
              verbose=False, plot=False)
    _, _, arrays = load_checkpoint(tmp_path / "r" / "checkpoint.npz")
    old = len(ret)
    assert np.all(np.isnan(arrays["window/shaping_return"][:old]))
    assert np.all(np.isfinite(arrays["window/shaping_return"][old:]))
