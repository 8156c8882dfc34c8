"""rl.pointmass follows the batched environment protocol (CONTRIBUTING.md)."""

import numpy as np
import pytest

from rl.pointmass import PointMassVecEnv


def _greedy(env, obs):
    """Oracle: full speed towards the nearest unreached target (ego frame)."""
    rel, flag = obs["targets"][..., :2], obs["targets"][..., 2]
    d = np.linalg.norm(rel, axis=2)
    d = np.where(obs["targets_mask"] & (flag < 0.5), d, np.inf)
    k = np.argmin(d, axis=1)
    to = rel[np.arange(len(k)), k]
    u = to / np.maximum(np.abs(to).max(axis=1, keepdims=True), 1e-9)  # saturate the larger axis
    u[~np.isfinite(d.min(axis=1)) | ~obs["agent_mask"]] = 0
    return u * env.action_high


def test_shapes_masks_and_padding():
    env = PointMassVecEnv(n_envs=8, seed=0)
    obs = env.reset()
    N = env.n_slots
    assert N == 8 * 3 and env.max_agents == 3
    assert obs["local"].shape == (N, env.local_dim)
    live = obs["agent_mask"]
    n_agents = live.reshape(8, 3).sum(axis=1)
    assert np.all(n_agents >= 1) and n_agents.max() >= 2
    # live slots come first in every env
    assert np.all(np.diff(live.reshape(8, 3).astype(int), axis=1) <= 0)
    for c, d in env.entity_dims.items():
        assert obs[c].ndim == 3 and obs[c].shape[0] == N and obs[c].shape[2] == d
        assert obs[c + "_mask"].shape == obs[c].shape[:2]
        assert not obs[c + "_mask"][~live].any()
        assert np.all(obs[c][~live] == 0)
    # entity axes padded to the batch maximum
    assert obs["neighbors"].shape[1] == n_agents.max() - 1
    assert obs["neighbors_mask"].reshape(8, 3, -1).sum(axis=2)[live.reshape(8, 3)].tolist() == \
        np.repeat(n_agents - 1, n_agents).tolist()
    assert np.all(obs["local"][~live] == 0)


def test_ego_frame_and_neighbors():
    env = PointMassVecEnv(n_envs=1, agents=(2, 2), targets=(1, 1), seed=3)
    obs = env.reset()
    p, g = env.pos[0], env.goal[0]
    np.testing.assert_allclose(obs["targets"][0, 0, :2], g[0] - p[0])
    np.testing.assert_allclose(obs["targets"][1, 0, :2], g[0] - p[1])
    np.testing.assert_allclose(obs["neighbors"][0, 0, :2], p[1] - p[0])
    np.testing.assert_allclose(obs["neighbors"][1, 0, :2], p[0] - p[1])


def test_single_agent_has_an_empty_neighbor_category():
    env = PointMassVecEnv(n_envs=3, agents=(1, 1), seed=0)
    obs = env.reset()
    assert obs["neighbors"].shape == (3, 0, 4) and obs["neighbors_mask"].shape == (3, 0)


def test_step_rewards_autoreset_final_obs_and_episodes():
    env = PointMassVecEnv(n_envs=6, seed=1, max_steps=15)
    obs = env.reset()
    saw_timeout = saw_success = False
    for _ in range(40):
        prev_live = obs["agent_mask"].copy()
        obs, r, term, trunc, info = env.step(_greedy(env, obs))
        assert r.shape == term.shape == trunc.shape == (env.n_slots,)
        assert np.all(r[~prev_live] == 0) and not term[~prev_live].any() and not trunc[~prev_live].any()
        # the team reward is shared by the live robots of an env
        rr = r.reshape(6, 3)
        lv = prev_live.reshape(6, 3)
        for e in range(6):
            assert np.all(rr[e, lv[e]] == rr[e, lv[e]][0])
        ended = (term | trunc).reshape(6, 3).any(axis=1)
        assert sorted(ep["env"] for ep in info["episodes"]) == np.flatnonzero(ended).tolist()
        if ended.any():
            fo = info["final_obs"]
            assert set(fo) == set(obs) and fo["local"].shape == obs["local"].shape
            for ep in info["episodes"]:
                e = ep["env"]
                assert ep["length"] <= 15 and ep["success"] == bool(term.reshape(6, 3)[e].any())
                if ep["success"]:
                    saw_success = True
                    # at success every target of the final observation is flagged reached
                    fm = fo["targets_mask"].reshape(6, 3, -1)[e, 0]
                    assert np.all(fo["targets"].reshape(6, 3, -1, 3)[e, 0][fm, 2] == 1)
                else:
                    saw_timeout = True
                    assert ep["length"] == 15
                # the returned obs is the first of the next episode: time left is full
                assert np.all(obs["local"].reshape(6, 3, 3)[e][obs["agent_mask"].reshape(6, 3)[e], 2] == 1)
    assert saw_success and saw_timeout


def test_greedy_oracle_solves_the_default_task():
    # The default time limit leaves room: a greedy controller succeeds almost always.
    env = PointMassVecEnv(n_envs=200, seed=7)
    obs, first = env.reset(), {}
    while len(first) < 200:
        obs, _, _, _, info = env.step(_greedy(env, obs))
        for ep in info["episodes"]:
            first.setdefault(ep["env"], ep)
    assert np.mean([ep["success"] for ep in first.values()]) >= 0.99


def test_seeding_and_state_roundtrip():
    def run(env, obs, n):
        rng = np.random.default_rng(5)
        out = []
        for _ in range(n):
            obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, size=(env.n_slots, 2)))
            out.append((obs["local"].copy(), r.copy(), term.copy()))
        return out

    a, b = PointMassVecEnv(n_envs=4, seed=2, max_steps=10), PointMassVecEnv(n_envs=4, seed=2, max_steps=10)
    oa, ob = a.reset(), b.reset()
    np.testing.assert_array_equal(oa["targets"], ob["targets"])
    c = PointMassVecEnv(n_envs=4, seed=3)
    c.reset()
    assert not np.array_equal(c.goal, a.goal)
    run(a, oa, 13)
    arrays, meta = a.get_state()
    d = PointMassVecEnv(n_envs=4, seed=99, max_steps=10)
    d.set_state(arrays, meta)
    ra, rd = run(a, a.observe(), 25), run(d, d.observe(), 25)
    for x, y in zip(ra, rd):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    with pytest.raises(ValueError, match="n_envs"):
        PointMassVecEnv(n_envs=5).set_state(arrays, meta)


def test_bad_inputs():
    env = PointMassVecEnv(n_envs=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((5, 2)))
    bad = np.zeros((env.n_slots, 2))
    bad[0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    with pytest.raises(ValueError, match="agents"):
        PointMassVecEnv(agents=(0, 2))
    with pytest.raises(ValueError, match="n_envs"):
        PointMassVecEnv(n_envs=0)


def test_evaluate_returns_the_first_episode_of_every_env_by_index():
    """rl.evaluate scores the first episode of each env; "first_episodes" are exactly those
    episodes' metric dicts, one per env in env order, and the summary figures are their means."""
    from rl import evaluate

    class Greedy:
        def __init__(self, env):
            self.env = env

        def act(self, obs, deterministic=True, rng=None):
            return _greedy(self.env, obs)
    env = PointMassVecEnv(n_envs=30, seed=3)
    r = evaluate(Greedy(env), env)
    eps = r["first_episodes"]
    assert [e["env"] for e in eps] == list(range(30)) and r["episodes"] == 30
    assert r["success_rate"] == pytest.approx(np.mean([e["success"] for e in eps]))
    assert r["length_mean"] == pytest.approx(np.mean([e["length"] for e in eps]))
