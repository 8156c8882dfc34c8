"""Beta-PPO, top to bottom: config, rollout storage, GAE, loss + its gradient, update.

The algorithm is rsl_rl's PPO (the lab's implementation; names of config
fields follow it) with the Gaussian replaced by a Beta per action dimension
(``rl/beta.py``, docs/translation.md "Beta-PPO"), and with no autograd: the gradient of the
loss w.r.t. the network outputs ``(alpha, beta, value)`` is written out below
and handed to ``ActorCritic.backward``, which carries it to every parameter.

Multi-agent data. A rollout holds ``T`` steps of ``N`` agent *slots*
(``n_envs * max_agents``, all environments flattened). ``mask[t, n]`` is True
when slot ``n`` held a live robot at step ``t``; masked-out entries are never
sampled into a minibatch, so they contribute nothing to any loss, mean,
statistic or gradient. Robots of one environment share the team reward.

Shapes: ``T`` steps, ``N`` slots, ``m`` action dims, ``B`` minibatch rows.
Actions are stored as the unit-interval Beta samples ``x`` (T, N, m); the
trainer scales them to the task's bounds (the constant log-Jacobian cancels
in the probability ratio).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Iterator, Mapping

import numpy as np

from gee import Adam, clip_grad_norm

from . import beta

# ----------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------


SCHEDULES = ("adaptive", "fixed", "linear")


@dataclass
class PPOConfig:
    """PPO hyperparameters; defaults are rsl_rl's except ``entropy_coef`` (0.005 here, 0.01 in
    rsl_rl's configurations: the value the shipped policies were trained with) and the three
    options rsl_rl's PPO lacks (docs/translation.md, "Beta-PPO")."""

    num_learning_epochs: int = 5          # passes over each rollout per update
    num_mini_batches: int = 4             # minibatches per epoch (rollout split evenly)
    clip_param: float = 0.2               # epsilon of the clipped surrogate and of value clipping
    gamma: float = 0.99                   # discount per decision step
    lam: float = 0.95                     # GAE lambda
    value_loss_coef: float = 1.0          # weight of the value loss in the total loss
    use_clipped_value_loss: bool = True   # clip V around the rollout's value (PPO2 style)
    entropy_coef: float = 0.005           # weight of the entropy bonus (subtracted from the loss)
    learning_rate: float = 1e-3           # initial Adam learning rate
    schedule: str = "adaptive"            # "adaptive" (KL-driven lr), "fixed", or "linear" (to 0 at the last iteration)
    desired_kl: float = 0.01              # target KL(old || new) per minibatch for the adaptive lr
    lr_min: float = 1e-5                  # lower bound of the adaptive learning rate
    lr_max: float = 1e-2                  # upper bound of the adaptive learning rate
    max_grad_norm: float = 1.0            # global L2 gradient-norm clip
    normalize_advantage: bool = True      # advantages -> zero mean, unit std over the rollout's live entries
    num_steps_per_env: int = 24           # rollout length T (decisions per environment per iteration)
    bootstrap_time_outs: bool = True      # time-out reward += gamma V(final_obs); False: a time-out is terminal
    normalize_observations: bool = False  # standardise inputs with running mean/std (rl/normalizer.py)
    scale_rewards: bool = False           # divide rewards by the running std of the discounted return

    def __post_init__(self):
        self.validate()

    def validate(self) -> "PPOConfig":
        """Raise ValueError naming the first bad field; returns self."""
        def bad(name, cond_text):
            raise ValueError(f"PPOConfig.{name} must be {cond_text}, got {getattr(self, name)!r}")

        for name in ("num_learning_epochs", "num_mini_batches", "num_steps_per_env"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                bad(name, "an integer >= 1")
        for name in ("clip_param", "learning_rate", "max_grad_norm", "desired_kl", "lr_min", "lr_max"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                bad(name, "a finite number > 0")
        for name in ("value_loss_coef", "entropy_coef"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                bad(name, "a finite number >= 0")
        for name in ("gamma", "lam"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0 <= v <= 1:
                bad(name, "in [0, 1]")
        if self.schedule not in SCHEDULES:
            bad("schedule", "one of " + ", ".join(repr(x) for x in SCHEDULES))
        if self.lr_min > self.lr_max:
            bad("lr_min", f"<= lr_max ({self.lr_max})")
        for name in ("use_clipped_value_loss", "normalize_advantage", "bootstrap_time_outs",
                     "normalize_observations", "scale_rewards"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "a bool")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping) -> "PPOConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown PPOConfig fields {sorted(unknown)}")
        return cls(**dict(d))


# ----------------------------------------------------------------------------
# Rollout storage and GAE
# ----------------------------------------------------------------------------


def bootstrap_time_outs(rewards, truncated, terminated, final_values, gamma):
    """Fold the value of the last observation into the reward of time-outs.

    A time-out is not a terminal state of the task, so the return continues
    past it: ``r += gamma * V(final_obs)`` where ``truncated & ~terminated``
    (a step that is both is a true termination). GAE then treats every
    episode end as ``done`` (the next row belongs to a new episode).
    rewards, truncated, terminated, final_values: (N,). Returns a new (N,) array.
    """
    r = np.array(rewards, dtype=np.float64)
    time_out = np.asarray(truncated, bool) & ~np.asarray(terminated, bool)
    r[time_out] += gamma * np.asarray(final_values, dtype=np.float64)[time_out]
    return r


def gae(rewards, values, dones, last_values, gamma, lam):
    """Generalised advantage estimation, GAE(lambda), vectorised over slots.

    ``delta_t = r_t + gamma * (1 - done_t) * V_{t+1} - V_t``;
    ``A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1}``; ``R_t = A_t + V_t``.
    rewards, values (T, N) float; dones (T, N) bool (episode ended at step t:
    terminated or truncated; time-outs must already be bootstrapped into the
    reward, see ``bootstrap_time_outs``); last_values (N,) = V(obs after the
    last step). Returns (advantages, returns), both (T, N) float64.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    not_done = 1.0 - np.asarray(dones, dtype=np.float64)
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    running = np.zeros(rewards.shape[1:])
    next_values = np.asarray(last_values, dtype=np.float64)
    for t in range(T - 1, -1, -1):
        delta = rewards[t] + gamma * not_done[t] * next_values - values[t]
        running = delta + gamma * lam * not_done[t] * running
        adv[t] = running
        next_values = values[t]
    return adv, adv + values


def normalize(adv, mask):
    """Zero mean, unit std over the live entries (``mask`` True); others set to 0.

    adv, mask: (T, N) advantages and live-slot mask -> (T, N) float64.
    """
    adv = np.asarray(adv, dtype=np.float64)
    live = adv[mask]
    if live.size == 0:
        return np.zeros_like(adv)
    out = (adv - live.mean()) / (live.std() + 1e-8)
    return np.where(mask, out, 0.0)


def _pad_entities(arrays: list, masks: list, dtype=None):
    """Stack per-step entity arrays (N, K_t, d) padded to max K_t -> (T, N, K, d), (T, N, K).

    dtype: of the stacked features (None: the first array's)."""
    K = max(a.shape[1] for a in arrays)
    T, N, d = len(arrays), arrays[0].shape[0], arrays[0].shape[2]
    x = np.zeros((T, N, K, d), dtype=arrays[0].dtype if dtype is None else dtype)
    m = np.zeros((T, N, K), dtype=bool)
    for t, (a, mk) in enumerate(zip(arrays, masks)):
        x[t, :, :a.shape[1]] = a
        m[t, :, :a.shape[1]] = mk
    return x, m


class RolloutStorage:
    """``T`` steps of ``N`` slots; filled by ``add``, read by ``minibatches``.

    Per step: obs (dict: ``local`` (N, L), ``c`` (N, K_c, d_c), ``c_mask``
    (N, K_c) -- K_c may change between steps, the storage pads to the
    rollout's maximum), x (N, m) Beta samples in (0, 1), alpha, beta (N, m),
    value (N,), log_prob (N,) (summed over m), reward (N,) (time-outs already
    bootstrapped), done (N,) bool, mask (N,) bool (live slot).

    obs_dtype: the float type the stacked observations are kept in (None:
    as given). The trainer passes the network's, so that minibatches are
    gathered at that size and the network's own cast is a no-op; the values
    are those the network would have cast them to.
    """

    def __init__(self, num_steps: int, categories, obs_dtype=None):
        self.num_steps, self.categories = int(num_steps), list(categories)
        self.obs_dtype = None if obs_dtype is None else np.dtype(obs_dtype)
        self.clear()

    def clear(self):
        self.step = 0
        self._obs, self._data = [], {k: [] for k in
                                     ("x", "alpha", "beta", "value", "log_prob", "reward", "done", "mask")}

    def add(self, obs, x, alpha, beta_, value, log_prob, reward, done, mask):
        if self.step >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call clear()")
        keep = ["local"] + [k for c in self.categories for k in (c, c + "_mask")]
        self._obs.append({k: np.array(obs[k]) for k in keep})
        for k, v in (("x", x), ("alpha", alpha), ("beta", beta_), ("value", value), ("log_prob", log_prob),
                     ("reward", reward), ("done", done), ("mask", mask)):
            self._data[k].append(np.array(v))
        self.step += 1

    def finish(self, last_values, cfg: PPOConfig):
        """Stack the steps, compute advantages and returns. last_values (N,) = V(final next obs)."""
        if self.step != self.num_steps:
            raise RuntimeError(f"rollout has {self.step} of {self.num_steps} steps")
        d = {k: np.stack(v) for k, v in self._data.items()}
        d["done"], d["mask"] = d["done"].astype(bool), d["mask"].astype(bool)
        adv, ret = gae(d["reward"], d["value"], d["done"], last_values, cfg.gamma, cfg.lam)
        d["returns"] = ret
        d["advantages"] = normalize(adv, d["mask"]) if cfg.normalize_advantage else np.where(d["mask"], adv, 0)
        obs = {"local": np.stack([o["local"] for o in self._obs], dtype=self.obs_dtype)}
        for c in self.categories:
            obs[c], obs[c + "_mask"] = _pad_entities([o[c] for o in self._obs], [o[c + "_mask"] for o in self._obs],
                                                     self.obs_dtype)
        T, N = d["mask"].shape
        self.flat_obs = {k: v.reshape(T * N, *v.shape[2:]) for k, v in obs.items()}
        self.flat = {k: v.reshape(T * N, *v.shape[2:]) for k, v in d.items()}
        self.data = d
        return d

    def n_live(self) -> int:
        return int(self.flat["mask"].sum())

    def minibatches(self, num_mini_batches: int, num_epochs: int, rng: np.random.Generator) -> Iterator[dict]:
        """Yield ``num_epochs * num_mini_batches`` minibatches of live entries.

        As rsl_rl: one random permutation of the live rows, split into
        ``num_mini_batches`` nearly equal parts, reused for every epoch.
        Each minibatch: ``obs`` (dict of (B, ...)), and x, alpha, beta, value,
        log_prob, returns, advantages (B, ...). The parts are gathered once
        and every epoch yields the same dicts and arrays again: read them, do
        not modify them.
        """
        live = np.flatnonzero(self.flat["mask"])
        if live.size < num_mini_batches:
            raise ValueError(f"only {live.size} live samples for num_mini_batches={num_mini_batches}")
        order = live[rng.permutation(live.size)]
        parts = np.array_split(order, num_mini_batches)
        batches = []
        for idx in parts:
            mb = {k: self.flat[k][idx] for k in
                  ("x", "alpha", "beta", "value", "log_prob", "returns", "advantages")}
            mb["obs"] = {k: v[idx] for k, v in self.flat_obs.items()}
            batches.append(mb)
        for _ in range(num_epochs):
            yield from batches


# ----------------------------------------------------------------------------
# The loss and its gradient w.r.t. (alpha, beta, value)
# ----------------------------------------------------------------------------


def ppo_loss(alpha, beta_, value, batch: Mapping, cfg: PPOConfig):
    """PPO loss on one minibatch and its gradient w.r.t. the network outputs.

    alpha, beta_ (B, m) > 0 and value (B,): the current network's outputs for
    ``batch["obs"]``. batch: ``x`` (B, m) the stored samples, ``log_prob`` (B,)
    their log-prob under the rollout policy, ``value`` (B,) the rollout's
    value, ``returns`` (B,), ``advantages`` (B,).

    loss = mean_b max(-A r, -A clip(r, 1-eps, 1+eps))                  surrogate
         + c_v mean_b max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2)
         - c_H mean_b sum_j H(alpha_bj, beta_bj)                          entropy
    with r = exp(log p(x) - log p_old(x)), log p = sum_j log Beta(x_j; alpha_j, beta_j).

    Returns (loss: float, grads: {"alpha": (B, m), "beta": (B, m), "value": (B,)},
    stats: dict of floats).
    """
    B = value.shape[0]
    x, adv, ret = batch["x"], batch["advantages"], batch["returns"]
    old_logp, old_v = batch["log_prob"], batch["value"]
    eps = cfg.clip_param

    # Surrogate. d/dr max(-A r, -A clip(r)) = -A where the unclipped term is
    # the max (including ties), 0 where the clipped one is (its clip is flat
    # there). Chain: dr/dlogp = r, dlogp/d(alpha_j, beta_j) from rl/beta.py.
    logp_j, (ga, gb), ent_j, (ha, hb) = beta.loss_terms(x, alpha, beta_)   # rl/beta.py's four functions at once
    logp = logp_j.sum(axis=1)
    ratio = np.exp(logp - old_logp)
    surr = -adv * ratio
    surr_clipped = -adv * np.clip(ratio, 1.0 - eps, 1.0 + eps)
    unclipped = surr >= surr_clipped
    surrogate_loss = np.maximum(surr, surr_clipped).mean()
    dlogp = np.where(unclipped, -adv, 0.0) * ratio / B                    # (B,)
    d_alpha = dlogp[:, None] * ga
    d_beta = dlogp[:, None] * gb

    # Value loss. d/dV (V - R)^2 = 2 (V - R). The clipped branch
    # V_c = V_old + clip(V - V_old, -eps, eps) equals V inside the clip range
    # (a tie: both branches have gradient 2 (V - R); test `inside` explicitly,
    # since V_old + (V - V_old) can differ from V by an ulp) and is constant
    # outside it, so wherever the clipped branch is the max there, its gradient is 0.
    if cfg.use_clipped_value_loss:
        dv = value - old_v
        v_clipped = old_v + np.clip(dv, -eps, eps)
        l1, l2 = (value - ret) ** 2, (v_clipped - ret) ** 2
        value_loss = np.maximum(l1, l2).mean()
        d_value = np.where((np.abs(dv) <= eps) | (l1 >= l2), 2.0 * (value - ret), 0.0)
    else:
        value_loss = ((value - ret) ** 2).mean()
        d_value = 2.0 * (value - ret)
    d_value = cfg.value_loss_coef * d_value / B

    # Entropy bonus: -c_H mean_b sum_j H  =>  d/dalpha = -c_H / B * dH/dalpha.
    ent = ent_j.sum(axis=1)
    d_alpha -= cfg.entropy_coef / B * ha
    d_beta -= cfg.entropy_coef / B * hb

    loss = surrogate_loss + cfg.value_loss_coef * value_loss - cfg.entropy_coef * ent.mean()
    stats = {"surrogate_loss": float(surrogate_loss), "value_loss": float(value_loss),
             "entropy": float(ent.mean()), "clip_fraction": float(np.mean(np.abs(ratio - 1.0) > eps))}
    return float(loss), {"alpha": d_alpha, "beta": d_beta, "value": d_value}, stats


def adaptive_lr(lr: float, kl_mean: float, cfg: PPOConfig) -> float:
    """rsl_rl's KL-driven schedule: ÷1.5 above 2×desired_kl, ×1.5 below ½×, clamped to [lr_min, lr_max]."""
    if kl_mean > cfg.desired_kl * 2.0:
        return max(cfg.lr_min, lr / 1.5)
    if 0.0 < kl_mean < cfg.desired_kl / 2.0:
        return min(cfg.lr_max, lr * 1.5)
    return lr


def explained_variance(values, returns) -> float:
    """1 - Var[R - V] / Var[R] (nan when Var[R] = 0); 1 is perfect, 0 is no better than a constant."""
    var = np.var(returns)
    return float("nan") if var == 0 else float(1.0 - np.var(returns - values) / var)


# ----------------------------------------------------------------------------
# The update
# ----------------------------------------------------------------------------


def linear_lr(progress: float, cfg: PPOConfig) -> float:
    """CleanRL's annealing: ``learning_rate * (1 - progress)``, progress = iterations done / total.

    The last update of a run of N iterations steps with ``learning_rate / N``: late in training
    the normalised advantages are mostly noise, and a step size that does not shrink turns that
    noise into a random walk of the policy (the adaptive schedule keeps KL ~ desired_kl per
    minibatch whatever the signal)."""
    progress = float(progress)
    if not 0.0 <= progress < 1.0:
        raise ValueError(f"progress must be in [0, 1) (iterations done / total), got {progress!r}")
    return float(cfg.learning_rate) * (1.0 - progress)


class PPO:
    """Beta-PPO around a ``gee.ActorCritic``: ``act`` during rollouts, ``update`` after.

    ac: the actor-critic (updated in place); cfg: PPOConfig. The learning
    rate ``self.lr`` follows the schedule and is part of the checkpoint
    (``state_dict``), as is the Adam state.
    """

    def __init__(self, ac, cfg: PPOConfig | None = None):
        self.ac = ac
        self.cfg = (cfg or PPOConfig()).validate()
        self.lr = float(self.cfg.learning_rate)
        self.optimizer = Adam(ac.params, lr=self.lr)

    def act(self, obs, rng: np.random.Generator):
        """Sample actions for every slot. obs: dict with (N, ...) arrays.

        Returns dict: ``x`` (N, m) Beta samples in (0, 1), ``alpha``, ``beta`` (N, m),
        ``value`` (N,), ``log_prob`` (N,) (summed over m, unit-interval density).
        """
        out = self.ac.forward(obs)
        a = np.asarray(out["alpha"], dtype=np.float64)
        b = np.asarray(out["beta"], dtype=np.float64)
        x = beta.sample(a, b, rng)
        return {"x": x, "alpha": a, "beta": b, "value": np.asarray(out["value"], dtype=np.float64),
                "log_prob": beta.log_prob(x, a, b).sum(axis=1)}

    def value(self, obs) -> np.ndarray:
        """V(obs), (N,) float64."""
        return np.asarray(self.ac.forward(obs)["value"], dtype=np.float64)

    def loss_and_grad(self, batch):
        """Forward the minibatch, compute the loss, backpropagate into ``ac.grads`` (zeroed first)."""
        out = self.ac.forward(batch["obs"])
        a = np.asarray(out["alpha"], dtype=np.float64)
        b = np.asarray(out["beta"], dtype=np.float64)
        v = np.asarray(out["value"], dtype=np.float64)
        loss, grads, stats = ppo_loss(a, b, v, batch, self.cfg)
        self.ac.zero_grad()
        self.ac.backward(grads, input_grads=False)       # PPO needs no gradient w.r.t. observations
        return loss, stats, (a, b)

    def update(self, storage: RolloutStorage, rng: np.random.Generator, progress: float = 0.0) -> dict:
        """Epochs × minibatches of: forward, KL(old || new) -> lr, loss, backward, clip, Adam.

        progress: fraction of the run done before this update, in [0, 1)
        (iteration / iterations); only the "linear" schedule reads it.
        Returns the means over minibatches of surrogate_loss, value_loss,
        entropy, kl, clip_fraction, grad_norm, plus the final learning_rate
        and the rollout's explained_variance.
        """
        cfg = self.cfg
        if cfg.schedule == "linear":
            self.lr = linear_lr(progress, cfg)
        sums, n = {}, 0
        for mb in storage.minibatches(cfg.num_mini_batches, cfg.num_learning_epochs, rng):
            loss, stats, (a, b) = self.loss_and_grad(mb)
            # As rsl_rl: the KL between the rollout policy and the current one
            # (before this step), summed over action dims, drives the lr.
            kl_mean = float(beta.kl(mb["alpha"], mb["beta"], a, b).sum(axis=1).mean())
            if cfg.schedule == "adaptive":
                self.lr = adaptive_lr(self.lr, kl_mean, cfg)
            self.optimizer.lr = self.lr
            grad_norm = clip_grad_norm(self.ac.grads, cfg.max_grad_norm)
            self.optimizer.step(self.ac.grads)
            stats.update(loss=loss, kl=kl_mean, grad_norm=grad_norm)
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            n += 1
        out = {k: v / n for k, v in sums.items()}
        live = storage.flat["mask"]
        out["learning_rate"] = self.lr
        out["explained_variance"] = explained_variance(storage.flat["value"][live], storage.flat["returns"][live])
        return out

    def state_dict(self) -> dict:
        """Arrays for a checkpoint: Adam state (``adam/...``) and the current lr."""
        st = {f"adam/{k}": v for k, v in self.optimizer.state_dict().items()}
        st["ppo/lr"] = np.array(self.lr)
        return st

    def load_state_dict(self, st: Mapping) -> None:
        self.optimizer.load_state_dict({k[len("adam/"):]: v for k, v in st.items() if k.startswith("adam/")})
        self.lr = float(st["ppo/lr"])
        self.optimizer.lr = self.lr
