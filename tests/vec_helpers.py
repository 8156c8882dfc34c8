"""One check for every task's batched VecEnv path: it must equal each env stepped alone, bit for bit."""

import numpy as np


def assert_batched_equals_single(venv, singles, categories, steps, rng, rewards=None):
    """Reset ``venv`` and ``singles`` (the same envs, built alone), then step both ``steps`` times
    with the same random actions (NaN in dead slots, which the batch must ignore), through
    auto-resets: rewards, terminated/truncated flags, episode metrics, final and next observations
    must match slot by slot, with zeros in every padded row and entity. ``categories`` are the
    entity categories of the task's observation. ``rewards``: a list to which each step's batch
    rewards ``(n_slots,)`` are appended (None: not kept). Returns ``(episodes ended, last batch obs)``."""
    M = venv.max_agents
    obs, own = venv.reset(), [env.reset() for env in singles]
    ended = 0

    def check(batch, per_env):
        for e, o in enumerate(per_env):
            A = len(o["local"])
            np.testing.assert_array_equal(batch["local"][e * M:e * M + A], o["local"])
            assert batch["agent_mask"][e * M:(e + 1) * M].tolist() == [True] * A + [False] * (M - A)
            for c in categories:
                k = o[c].shape[1]
                np.testing.assert_array_equal(batch[c][e * M:e * M + A, :k], o[c])
                np.testing.assert_array_equal(batch[c + "_mask"][e * M:e * M + A, :k], o[c + "_mask"])
                assert not batch[c + "_mask"][e * M:e * M + A, k:].any() and not batch[c][e * M + A:(e + 1) * M].any()
    check(obs, own)
    for _ in range(steps):
        a = rng.uniform(venv.action_low, venv.action_high, (venv.n_slots, len(venv.action_low)))
        a[~obs["agent_mask"]] = np.nan
        obs, r, te, tr, info = venv.step(a)
        if rewards is not None:
            rewards.append(r.copy())
        finals = []
        for e, env in enumerate(singles):
            o, re, tee, tre, inf = env.step(a[e * M:e * M + env.n_agents])
            sl = slice(e * M, e * M + env.n_agents)
            np.testing.assert_array_equal(r[sl], re)
            np.testing.assert_array_equal(te[sl], tee)
            np.testing.assert_array_equal(tr[sl], tre)
            finals.append(o)
            if tee[0] or tre[0]:
                ep = [x for x in info["episodes"] if x["env"] == e][0]
                want = dict(env=e, **env.episode_metrics())
                assert ep.keys() == want.keys()
                assert all(ep[k] == want[k] or (ep[k] != ep[k] and want[k] != want[k]) for k in ep)   # nan == nan
                ended += 1
                o = env.reset()
            own[e] = o
        check(info["final_obs"], finals)
        check(obs, own)
    return ended, obs
