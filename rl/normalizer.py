"""Running statistics for PPO's inputs and rewards: observation normalisation and reward scaling.

Two small pieces that implementation studies of PPO find matter (Engstrom et
al. 2020, "Implementation Matters in Deep Policy Gradients"; Andrychowicz et
al. 2021, "What Matters in On-Policy Reinforcement Learning?"):

- :class:`ObsNormalizer`: each observation feature is standardised with a
  running mean and variance, ``x' = clip((x - mu) / sqrt(var + eps), -c, c)``.
  Here the inputs range from booleans to goal positions 30 m away; a network
  with inputs of such different scales learns slowly on the large ones and
  saturates on nothing. Statistics of an entity category are taken over the
  *real* entities only (``c_mask`` True) -- padding would drag the mean
  towards 0 -- and padded rows are written as exactly 0 after normalising,
  so padding never reaches an output (the GEE masks them anyway; the
  concatenation encoder zeroes them too).
- :class:`RewardScaler`: rewards are divided by the running standard
  deviation of the discounted return ``G_t = r_t + gamma * G_{t-1}`` (reset
  at episode ends), as in OpenAI baselines' ``VecNormalize``. Returns of
  50-100 become O(1) value targets, so the value loss stops dominating the
  gradient of the encoders the two heads share. Only the scale changes (no
  mean is subtracted), so the sign of every reward and the ordering of
  returns are kept.

Both update from a whole rollout at once and are frozen while it is
collected, so every sample of one rollout is normalised alike. Their state
is a handful of arrays (``state_dict``) saved in checkpoints and loaded by
``rl.load_policy``, which applies the observation statistics at deployment.

Shapes: ``N`` agent slots, ``T`` steps, ``L`` local features, ``K_c``
entities and ``d_c`` features of category ``c``.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np


class RunningMeanVar:
    """Mean and (population) variance of a stream of ``(n, d)`` batches, merged exactly.

    The parallel-variance update of Chan et al. (1979): for the running
    ``(mean, var, count)`` and a batch ``(m, v, n)``,
    ``delta = m - mean``, ``mean' = mean + delta * n / (count + n)``,
    ``M2' = var * count + v * n + delta^2 * count * n / (count + n)``,
    ``var' = M2' / (count + n)``.
    """

    def __init__(self, dim: int):
        self.mean = np.zeros(int(dim))
        self.var = np.ones(int(dim))
        self.count = 0.0

    def update(self, x: np.ndarray) -> None:
        """x (n, d): a batch of samples (n may be 0)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.mean.shape[0]:
            raise ValueError(f"RunningMeanVar.update: x must be (n, {self.mean.shape[0]}), got {x.shape}")
        n = x.shape[0]
        if n == 0:
            return
        m, v = x.mean(0), x.var(0)
        total = self.count + n
        delta = m - self.mean
        self.mean = self.mean + delta * (n / total)
        self.var = (self.var * self.count + v * n + delta * delta * (self.count * n / total)) / total
        self.count = total


class ObsNormalizer:
    """Standardise ``local`` and every entity category of an observation dict.

    keys: ``{"local": L, c: d_c, ...}`` feature sizes. ``clip``: bound of the
    standardised values; ``eps``: added to the variance (constant features,
    e.g. a map cell that is never a wall, stay at 0 instead of dividing by 0).
    """

    def __init__(self, dims: Mapping[str, int], clip: float = 5.0, eps: float = 1e-4):
        if "local" not in dims:
            raise ValueError(f"ObsNormalizer: dims must include 'local', got {sorted(dims)}")
        if not clip > 0 or not eps > 0:
            raise ValueError(f"ObsNormalizer: clip and eps must be > 0, got {clip}, {eps}")
        self.dims = {k: int(d) for k, d in dims.items()}
        self.clip, self.eps = float(clip), float(eps)
        self.stats = {k: RunningMeanVar(d) for k, d in self.dims.items()}

    def _rows(self, obs: Mapping[str, np.ndarray], key: str, live: np.ndarray | None) -> np.ndarray:
        """The samples of ``key`` that count: live agents' local rows, real entities' rows."""
        x = np.asarray(obs[key])
        if key == "local":
            return x if live is None else x[live]
        m = np.asarray(obs[key + "_mask"], bool)
        if live is not None:
            m = m & live[:, None]
        return x[m]

    def update(self, obs: Mapping[str, np.ndarray]) -> None:
        """Fold a batch into the statistics. obs: arrays with any leading axes flattened to
        one (``local (n, L)``, ``c (n, K_c, d_c)``, ``c_mask (n, K_c)``); rows of
        ``agent_mask`` False (if given) are left out."""
        live = None if "agent_mask" not in obs else np.asarray(obs["agent_mask"], bool)
        for k, st in self.stats.items():
            st.update(self._rows(obs, k, live))

    def normalize(self, obs: Mapping[str, np.ndarray]) -> dict:
        """A new dict: ``local`` and each category standardised and clipped, padded
        entities (mask False) set to 0; every other key passed through unchanged."""
        out = dict(obs)
        for k, st in self.stats.items():
            x = np.asarray(obs[k])
            scale = 1.0 / np.sqrt(st.var + self.eps)
            y = np.clip((x - st.mean) * scale, -self.clip, self.clip).astype(x.dtype, copy=False)
            if k != "local":
                y = np.where(np.asarray(obs[k + "_mask"], bool)[..., None], y, 0.0).astype(x.dtype, copy=False)
            out[k] = y
        return out

    def state_dict(self) -> dict:
        """Arrays ``obs_norm/<key>/mean``, ``/var``, ``/count`` (plus clip and eps)."""
        st = {"obs_norm/clip": np.array(self.clip), "obs_norm/eps": np.array(self.eps)}
        for k, s in self.stats.items():
            st[f"obs_norm/{k}/mean"], st[f"obs_norm/{k}/var"] = s.mean.copy(), s.var.copy()
            st[f"obs_norm/{k}/count"] = np.array(s.count)
        return st

    @classmethod
    def from_state_dict(cls, st: Mapping[str, np.ndarray]) -> "ObsNormalizer":
        """Inverse of :meth:`state_dict`; ValueError when arrays are missing or mis-shaped."""
        keys = sorted({k.split("/")[1] for k in st if k.startswith("obs_norm/") and k.count("/") == 2})
        try:
            dims = {k: int(np.asarray(st[f"obs_norm/{k}/mean"]).shape[0]) for k in keys}
            norm = cls(dims, float(st["obs_norm/clip"]), float(st["obs_norm/eps"]))
            for k in keys:
                s = norm.stats[k]
                s.mean = np.asarray(st[f"obs_norm/{k}/mean"], dtype=np.float64).copy()
                s.var = np.asarray(st[f"obs_norm/{k}/var"], dtype=np.float64).copy()
                s.count = float(st[f"obs_norm/{k}/count"])
                if s.var.shape != s.mean.shape or np.any(s.var < 0):
                    raise ValueError(f"obs_norm/{k}: var must be >= 0 with the shape of mean")
        except KeyError as err:
            raise ValueError(f"observation-normaliser state lacks {err.args[0]!r}") from None
        return norm


class RewardScaler:
    """Divide rewards by the running std of the discounted return (per slot, reset at episode ends).

    n_slots: agent slots N; gamma: the discount of the return whose scale is
    tracked (PPO's gamma). ``scale(rewards, dones, live)`` returns the scaled
    rewards of one step and keeps the per-slot returns; ``commit()`` folds the
    returns seen since the last commit into the statistics (the trainer calls
    it once per rollout, so the scale is constant within one).
    """

    def __init__(self, n_slots: int, gamma: float, eps: float = 1e-8):
        if int(n_slots) < 1 or not 0 <= gamma <= 1:
            raise ValueError(f"RewardScaler: need n_slots >= 1 and gamma in [0, 1], got {n_slots}, {gamma}")
        self.gamma, self.eps = float(gamma), float(eps)
        self.returns = np.zeros(int(n_slots))
        self.stats = RunningMeanVar(1)
        self._pending = []

    @property
    def std(self) -> float:
        """The current divisor: sqrt(var + eps) of the discounted returns (1 before any data)."""
        return float(np.sqrt(self.stats.var[0] + self.eps)) if self.stats.count else 1.0

    def scale(self, rewards: np.ndarray, dones: np.ndarray, live: np.ndarray) -> np.ndarray:
        """rewards (N,), dones (N,) bool (episode ended at this step), live (N,) bool -> (N,) scaled."""
        r = np.asarray(rewards, dtype=np.float64)
        live = np.asarray(live, bool)
        self.returns = np.where(live, self.returns * self.gamma + r, 0.0)
        self._pending.append(self.returns[live].copy())
        out = np.where(live, r / self.std, 0.0)
        self.returns = np.where(np.asarray(dones, bool), 0.0, self.returns)
        return out

    def commit(self) -> None:
        """Fold the returns seen since the last commit into the running statistics."""
        if self._pending:
            self.stats.update(np.concatenate(self._pending)[:, None])
            self._pending = []

    def state_dict(self) -> dict:
        return {"reward_scale/returns": self.returns.copy(), "reward_scale/mean": self.stats.mean.copy(),
                "reward_scale/var": self.stats.var.copy(), "reward_scale/count": np.array(self.stats.count)}

    def load_state_dict(self, st: Mapping[str, np.ndarray]) -> None:
        if st["reward_scale/returns"].shape != self.returns.shape:
            raise ValueError(f"reward-scaler state is for {st['reward_scale/returns'].shape[0]} slots, "
                             f"this batch has {self.returns.shape[0]}")
        self.returns = np.asarray(st["reward_scale/returns"], dtype=np.float64).copy()
        self.stats.mean = np.asarray(st["reward_scale/mean"], dtype=np.float64).copy()
        self.stats.var = np.asarray(st["reward_scale/var"], dtype=np.float64).copy()
        self.stats.count = float(st["reward_scale/count"])
