"""A batch of environments with flattened agent slots (CONTRIBUTING.md, "The environment protocol").

``N = n_envs * max_agents`` agent slots; env ``e`` owns slots
``e*max_agents ... (e+1)*max_agents - 1``. ``obs["agent_mask"] (N,)`` marks
slots holding a live robot. Entity axes are padded to the maximum over the
batch at this step (or, with ``fixed_entity_pad``, to the task's
``max_entities`` per category if it has one, else neighbours to
``max_agents - 1`` and every other category to the task's ``max_goals``).
Ended episodes reset automatically; ``info["final_obs"]`` holds their last
observation, ``info["episodes"]`` one metrics dict per ended episode.
Env ``e`` of ``seed=s`` draws its episodes from ``np.random.SeedSequence([s, e])``.
"""

from __future__ import annotations

import numpy as np

from .padding import pad_entities, padded


class VecEnv:
    """Batch of single-task envs built by ``make_env(seed=SeedSequence, **options)``."""

    def __init__(self, make_env, n_envs, seed=None, fixed_entity_pad=False, **options):
        if int(n_envs) < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
        self.n_envs = int(n_envs)
        base = np.random.SeedSequence().entropy if seed is None else int(seed)
        self.envs = [make_env(seed=np.random.SeedSequence([base, e]), **options) for e in range(self.n_envs)]
        e0 = self.envs[0]
        self.task = e0.task
        self.max_agents = e0.max_agents
        self.n_slots = self.n_envs * self.max_agents
        self.action_low, self.action_high = e0.action_low, e0.action_high
        self.action_dim, self.local_dim = e0.action_dim, e0.local_dim
        self.entity_dims = dict(e0.entity_dims)
        self.fixed_entity_pad = bool(fixed_entity_pad)
        self._max_entities = getattr(e0, "max_entities", None) or {    # a task's own, or these:
            c: (self.max_agents - 1 if c == "neighbors" else getattr(e0, "max_goals", 0)) for c in self.entity_dims}
        self._obs = None                  # the batch observation last returned (None before reset)
        # Tasks that can step and observe all their envs at once (NavigationEnv.step_batch,
        # .observe_batch) are stepped in one pass, without per-env observations.
        self._observe_batch = getattr(type(e0), "observe_batch", None)
        if not hasattr(type(e0), "step_batch"):
            self._observe_batch = None

    def progress_state(self) -> dict:
        """JSON-able state of each env's episode stream and curriculum level.

        pymunk spaces cannot be saved, so a resumed run restarts its episodes;
        with this state they continue the same episode stream (RNG) and the
        same curriculum levels instead of starting both over.
        """
        return {"rng": [env._rng.bit_generator.state for env in self.envs],
                "level": [getattr(env, "level", None) for env in self.envs]}

    def restore_progress(self, state: dict) -> None:
        """Inverse of :meth:`progress_state`; call :meth:`reset` afterwards."""
        if len(state.get("rng", ())) != self.n_envs or len(state.get("level", ())) != self.n_envs:
            raise ValueError(f"progress state is for {len(state.get('rng', ()))} envs, this batch has {self.n_envs}")
        for env, rng_state, level in zip(self.envs, state["rng"], state["level"]):
            env._rng.bit_generator.state = rng_state
            if level is not None:
                env.level = int(level)

    def reset(self):
        """Reset every env -> batched obs dict (N slots)."""
        obs_list = [env.reset() for env in self.envs]
        self._obs = self._batch(obs_list, self._pad_counts([self._counts(o) for o in obs_list]))
        return self._obs

    def _counts(self, o):
        """Entities per category of one env's own obs ``o``."""
        return {c: o[c].shape[1] for c in self.entity_dims}

    def _pad_counts(self, counts):
        """Padded entity count per category: the max of ``counts`` (dicts), at least the fixed pad."""
        K = {c: max(k[c] for k in counts) for c in self.entity_dims}
        if self.fixed_entity_pad:
            K = {c: max(K[c], self._max_entities[c]) for c in K}
        return K

    def _batch(self, obs_list, K):
        """The envs' own obs (one dict per env) in the slot layout, entity axes padded to ``K[c]``."""
        N, M = self.n_slots, self.max_agents
        live = np.arange(M) < np.array([len(o["local"]) for o in obs_list])[:, None]             # (E, M)
        out = {"local": padded(live, [o["local"] for o in obs_list]).reshape(N, self.local_dim),
               "agent_mask": live.reshape(N)}
        for c, d in self.entity_dims.items():
            n = np.array([o[c].shape[1] for o in obs_list])
            fill = live[:, :, None] & (np.arange(K[c]) < n[:, None, None])                       # (E, M, K)
            out[c] = padded(fill, [o[c].reshape(-1, d) for o in obs_list]).reshape(N, K[c], d)
            out[c + "_mask"] = padded(fill, [o[c + "_mask"].ravel() for o in obs_list]).reshape(N, K[c])
        return out

    def step(self, actions):
        """actions (N, m) -> obs, reward (N,), terminated (N,), truncated (N,), info.

        Rows of inactive slots are ignored (may hold anything, even NaN).
        Live rows are validated for all envs before any env steps, so a bad
        action raises ValueError and leaves the batch unchanged and usable.
        """
        if self._obs is None:
            raise ValueError("call reset() before step()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.n_slots, self.action_dim):
            raise ValueError(f"actions must have shape ({self.n_slots}, {self.action_dim}) "
                             f"(n_slots, action_dim), got {a.shape}")
        M = self.max_agents
        per_env = [a[e * M:e * M + env.n_agents] for e, env in enumerate(self.envs)]
        for e, ae in enumerate(per_env):
            if not np.isfinite(ae).all():
                raise ValueError(f"actions of env {e} (slots {e * M}..{e * M + len(ae) - 1}) must be finite")
        if self._observe_batch is not None:
            return self._step_batched(per_env)
        N = self.n_slots
        rew, term, trunc = np.zeros(N), np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
        episodes, final, now = [], [], []
        for e, (env, ae) in enumerate(zip(self.envs, per_env)):
            o, r, te, tr, info = env.step(ae)
            sl = slice(e * M, e * M + env.n_agents)
            rew[sl], term[sl], trunc[sl] = r, te, tr
            final.append(o)
            if te[0] or tr[0]:
                episodes.append(dict(env=e, **env.episode_metrics()))
                o = env.reset()
            now.append(o)
        K = self._pad_counts([self._counts(o) for o in now + final])
        self._obs = obs = self._batch(now, K)
        # final_obs differs from obs only in the rows of envs that ended; when
        # none did, obs itself is the last observation of every episode.
        info = {"episodes": episodes, "final_obs": self._batch(final, K) if episodes else obs}
        return obs, rew, term, trunc, info

    def _step_batched(self, per_env):
        """:meth:`step` for tasks with ``step_batch`` and ``observe_batch``: the same outputs, bit for bit.

        An env's rows of ``observe_batch`` do not depend on the other envs or
        on the padding, so the observation after auto-resets is one more
        ``observe_batch`` of all envs.
        """
        M, N = self.max_agents, self.n_slots
        rew, term, trunc = np.zeros(N), np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
        ended = []
        r, success, truncated, _ = type(self.envs[0]).step_batch(self.envs, per_env)
        for e, env in enumerate(self.envs):
            sl = slice(e * M, e * M + env.n_agents)
            rew[sl] = r[e] if r.ndim == 1 else r[e, :env.n_agents]        # a team reward or one per robot
            term[sl], trunc[sl] = success[e], truncated[e]
            if success[e] or truncated[e]:
                ended.append(e)
        K = self._pad_counts([env.entity_counts() for env in self.envs])
        final = self._observe_batch(self.envs, M, K)          # every env's last observation
        if not ended:
            self._obs = final
            return final, rew, term, trunc, {"episodes": [], "final_obs": final}
        episodes = []
        for e in ended:
            episodes.append(dict(env=e, **self.envs[e].episode_metrics()))
            self.envs[e].reset()
        K = self._pad_counts([K] + [env.entity_counts() for env in self.envs])
        final = dict(final)                                     # padded to the entity counts of obs
        for c, k in K.items():
            final[c], final[c + "_mask"] = pad_entities(final[c], k), pad_entities(final[c + "_mask"], k)
        self._obs = obs = self._observe_batch(self.envs, M, K)
        return obs, rew, term, trunc, {"episodes": episodes, "final_obs": final}
