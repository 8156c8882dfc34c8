# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 02 — Beta policies and PPO, gradients by hand
#
# A legged robot's velocity command is bounded (the paper: ±2 m/s forward,
# ±1 m/s sideways, ±1.5 rad/s yaw). A Gaussian policy puts mass outside the
# bounds, and clipping its samples biases the gradient. The paper follows
# Chou et al. and uses a **Beta distribution** per action dimension: its
# support is (0, 1), which scales linearly onto any box of bounds.
#
# In this notebook you
# 1. derive the gradient of the Beta log-density w.r.t. its shape parameters
#    (it needs the digamma function) and implement it,
# 2. do the same for the entropy (trigamma),
# 3. derive the gradient of PPO's clipped surrogate w.r.t. the log-probability,
# 4. implement generalised advantage estimation (GAE) with the difference
#    between a *termination* and a *time-out*,
# 5. train a shared Beta-PPO policy with Global Entity Encoders on a small
#    multi-robot task and look at its learning curves.
#
# Every exercise is checked against the reference (`rl/beta.py`,
# `rl/ppo.py`) and against finite differences.

# %%
import os
import tempfile

import numpy as np
import scipy.stats as st
from scipy.special import betaln, digamma, polygamma

from rl import beta, PPOConfig, evaluate, load_policy, train
from rl.ppo import gae, bootstrap_time_outs, ppo_loss
from rl.pointmass import PointMassVecEnv

CI = bool(os.environ.get("MULTIENTITY_CI"))
OUT_DIR = tempfile.mkdtemp(prefix="nb02_") if CI else "runs/nb02"
rng = np.random.default_rng(0)


def check(name, got, want, tol):
    """Raise AssertionError naming `name` unless `got` has the shape of `want`
    and their error (relative, with an absolute floor of 1) is at most tol."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    if got.shape != want.shape:
        raise AssertionError(f"{name}: shape {got.shape}, expected {want.shape}")
    err = float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)), initial=0.0))
    print(f"{name:62s} error {err:.2e}  (tolerance {tol:.0e})")
    if not err <= tol:                    # also catches NaN
        raise AssertionError(f"{name}: error {err:.2e} > {tol:.0e}")


# %% [markdown]
# ## 1. The Beta log-density and its gradient
#
# $$ p(x; \alpha, \beta) = \frac{x^{\alpha-1}(1-x)^{\beta-1}}{B(\alpha, \beta)},\qquad
#    B(\alpha, \beta) = \frac{\Gamma(\alpha)\Gamma(\beta)}{\Gamma(\alpha+\beta)} $$
#
# so
#
# $$ \log p = (\alpha-1)\log x + (\beta-1)\log(1-x) - \log\Gamma(\alpha) - \log\Gamma(\beta) + \log\Gamma(\alpha+\beta). $$
#
# With the digamma function $\psi = (\log\Gamma)'$:
#
# $$ \frac{\partial \log p}{\partial \alpha} = \log x - \psi(\alpha) + \psi(\alpha+\beta), \qquad
#    \frac{\partial \log p}{\partial \beta} = \log(1-x) - \psi(\beta) + \psi(\alpha+\beta). $$
#
# The policy network outputs $\alpha = \mathrm{softplus}(z_\alpha) + 1 > 1$
# and $\beta = \mathrm{softplus}(z_\beta) + 1 > 1$ (a unimodal density);
# `gee.ActorCritic.backward` carries $\partial L/\partial\alpha$ through the
# softplus. At the support edges $\log x \to -\infty$, so the reference
# clamps $x$ to $[10^{-6}, 1 - 10^{-6}]$ — and returns clamped *samples*, so
# the robot executes exactly the action whose probability PPO uses.
#
# **Exercise 1.** Implement the log-density and its gradient (use
# `scipy.special.betaln` and `digamma`).

# %%
def my_log_prob(x, a, b):
    x = np.clip(x, beta.EPS, 1 - beta.EPS)
    # BEGIN SOLUTION
    return (a - 1) * np.log(x) + (b - 1) * np.log1p(-x) - betaln(a, b)
    # END SOLUTION


def my_log_prob_grad(x, a, b):
    x = np.clip(x, beta.EPS, 1 - beta.EPS)
    # BEGIN SOLUTION
    psi_ab = digamma(a + b)
    return np.log(x) - digamma(a) + psi_ab, np.log1p(-x) - digamma(b) + psi_ab
    # END SOLUTION


a = 1 + 5 * rng.random(50)
b = 1 + 5 * rng.random(50)
x = rng.random(50)
check("exercise 1: log p vs scipy.stats.beta.logpdf", my_log_prob(x, a, b), st.beta.logpdf(x, a, b), 1e-10)
ga, gb = my_log_prob_grad(x, a, b)
ra, rb = beta.log_prob_grad(x, a, b)
check("exercise 1: d log p / d alpha vs rl.beta", ga, ra, 1e-12)
check("exercise 1: d log p / d beta vs rl.beta", gb, rb, 1e-12)
h = 1e-6
check("exercise 1: d log p / d alpha vs finite differences", ga,
      (my_log_prob(x, a + h, b) - my_log_prob(x, a - h, b)) / (2 * h), 1e-7)

# %% [markdown]
# **Scaling to the bounds.** The action is $u = l + (h - l)x$. A change of
# variables gives $\log p_u(u) = \log p_x(x) - \log(h - l)$ per dimension: a
# constant, so it cancels in PPO's ratio $p_\text{new}/p_\text{old}$, but it
# is needed to compare likelihoods or entropies in physical units:

# %%
low, high = np.array([-2.0, -1.0, -1.5]), np.array([2.0, 1.0, 1.5])
a3, b3, x3 = np.array([2.0, 3.0, 1.5]), np.array([2.0, 1.5, 4.0]), np.array([0.3, 0.6, 0.1])
u3 = beta.scale(x3, low, high)
print("body-frame command u =", u3, "(m/s, m/s, rad/s)")
check("rl.beta: scaled log-density vs scipy loc/scale", beta.log_prob_scaled(u3, a3, b3, low, high),
      st.beta.logpdf(u3, a3, b3, loc=low, scale=high - low), 1e-10)

# %% [markdown]
# ## 2. Entropy and its gradient
#
# $$ H(\alpha, \beta) = \log B(\alpha,\beta) - (\alpha-1)\psi(\alpha) - (\beta-1)\psi(\beta)
#    + (\alpha+\beta-2)\psi(\alpha+\beta). $$
#
# Differentiating (product rule; $\psi_1 = \psi'$ is the trigamma function,
# `polygamma(1, .)`), the $\psi$ terms cancel:
#
# $$ \frac{\partial H}{\partial \alpha} = \underbrace{\psi(\alpha) - \psi(\alpha+\beta)}_{\partial \log B}
#    - \psi(\alpha) - (\alpha-1)\psi_1(\alpha) + \psi(\alpha+\beta) + (\alpha+\beta-2)\psi_1(\alpha+\beta)
#    = -(\alpha-1)\psi_1(\alpha) + (\alpha+\beta-2)\psi_1(\alpha+\beta). $$
#
# **Exercise 2.** Implement `my_entropy_grad`.

# %%
def my_entropy_grad(a, b):
    # BEGIN SOLUTION
    t = (a + b - 2) * polygamma(1, a + b)
    return -(a - 1) * polygamma(1, a) + t, -(b - 1) * polygamma(1, b) + t
    # END SOLUTION


check("rl.beta: H vs scipy.stats.beta.entropy", beta.entropy(a, b), st.beta.entropy(a, b), 1e-10)
ha, hb = my_entropy_grad(a, b)
check("exercise 2: dH/d alpha vs rl.beta", ha, beta.entropy_grad(a, b)[0], 1e-12)
check("exercise 2: dH/d beta vs finite differences", hb,
      (beta.entropy(a, b + h) - beta.entropy(a, b - h)) / (2 * h), 1e-7)

# %% [markdown]
# The adaptive learning rate needs the KL divergence between the rollout
# policy and the current one; for Betas it is closed-form (`beta.kl`). Here
# it is against numerical integration:

# %%
import scipy.integrate  # noqa: E402

p_, q_ = st.beta(2.0, 3.0), st.beta(2.5, 2.5)
kl_num, _ = scipy.integrate.quad(lambda t: p_.pdf(t) * (p_.logpdf(t) - q_.logpdf(t)), 0, 1, epsabs=1e-13)
check("rl.beta: KL closed form vs quadrature", beta.kl(2.0, 3.0, 2.5, 2.5), kl_num, 1e-9)

# %% [markdown]
# ## 3. The clipped surrogate and its gradient
#
# With the probability ratio $r = \exp(\log\pi(x) - \log\pi_\text{old}(x))$
# (a robot's $\log\pi$ sums over its action dimensions) and advantage $A$,
# PPO minimises, per sample,
#
# $$ \ell = \max\big(-A r,\; -A\,\mathrm{clip}(r, 1-\epsilon, 1+\epsilon)\big). $$
#
# The clipped term is flat in $r$ outside $[1-\epsilon, 1+\epsilon]$ and equals
# the unclipped one inside. So $\partial\ell/\partial r = -A$ when the
# unclipped term is the max (ties included) and $0$ otherwise: a sample whose
# ratio has already moved "far enough" in the advantageous direction stops
# pushing. With $\partial r/\partial \log\pi = r$:
#
# $$ \frac{\partial \ell}{\partial \log\pi} = \begin{cases} -A\,r & \text{unclipped term is the max} \\ 0 & \text{otherwise,}\end{cases}
#    \qquad \frac{\partial \ell}{\partial \alpha_j} = \frac{\partial \ell}{\partial \log\pi}\,
#    \frac{\partial \log p(x_j;\alpha_j,\beta_j)}{\partial\alpha_j}. $$
#
# The value loss $\max((V-R)^2, (V_\text{old} + \mathrm{clip}(V - V_\text{old}, \pm\epsilon) - R)^2)$
# is treated the same way, and the entropy bonus adds $-c_H\,\partial H/\partial\alpha$.
# The loss is a *mean* over the live samples of a minibatch: divide by $B$.
#
# **Exercise 3.** Gradient of the mean surrogate w.r.t. $\log\pi$ (shape (B,)).

# %%
def my_surrogate_grad(ratio, adv, eps):
    # BEGIN SOLUTION
    unclipped = -adv * ratio >= -adv * np.clip(ratio, 1 - eps, 1 + eps)
    return np.where(unclipped, -adv * ratio, 0.0) / len(ratio)
    # END SOLUTION


B, m = 64, 3
aa, bb = 1 + 3 * rng.random((B, m)), 1 + 3 * rng.random((B, m))
xx = beta.sample(aa, bb, rng)
old_logp = beta.log_prob(xx, aa * 1.05, bb * 0.95).sum(axis=1)
batch = {"x": xx, "log_prob": old_logp, "advantages": rng.normal(size=B),
         "value": np.zeros(B), "returns": np.zeros(B)}
cfg = PPOConfig(entropy_coef=0.0)
_, ref_grads, stats = ppo_loss(aa, bb, np.zeros(B), batch, cfg)
ratio = np.exp(beta.log_prob(xx, aa, bb).sum(axis=1) - old_logp)
print(f"clip fraction of this batch: {stats['clip_fraction']:.2f}")
dlogp = my_surrogate_grad(ratio, batch["advantages"], cfg.clip_param)
check("exercise 3: d surrogate / d alpha (yours * d log p / d alpha) vs rl.ppo",
      dlogp[:, None] * beta.log_prob_grad(xx, aa, bb)[0], ref_grads["alpha"], 1e-12)

# %% [markdown]
# The whole chain — loss → $(\alpha, \beta, V)$ → softplus → policy and
# value MLPs → Global Entity Encoders — is checked against finite
# differences for every network parameter in `tests/test_rl_ppo.py`
# (`test_full_ppo_loss_gradient_wrt_every_parameter`, ≤ 1e-6 in float64).
#
# ## 4. Generalised advantage estimation
#
# $$ \delta_t = r_t + \gamma (1 - d_t) V(s_{t+1}) - V(s_t),\qquad
#    \hat A_t = \delta_t + \gamma\lambda (1 - d_t)\hat A_{t+1},\qquad R_t = \hat A_t + V(s_t), $$
#
# computed backwards from the last step, where $d_t$ says "the episode ended
# at step $t$" (the next row of the rollout is a new episode). Two kinds of
# end are different:
#
# * **termination** (the task is over: success or failure): the future
#   return really is 0;
# * **time-out** (the 45 s limit): the robots could have gone on, so the
#   return continues — we *bootstrap* it by folding $\gamma V(s_\text{final})$
#   into the reward, with $s_\text{final}$ the last observation of the ended
#   episode (`info["final_obs"]`; the environment has already auto-reset).
#
# **Exercise 4.** Implement GAE, vectorised over agent slots (arrays (T, N)).

# %%
def my_gae(rewards, values, dones, last_values, gamma, lam):
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    # BEGIN SOLUTION
    running = np.zeros(rewards.shape[1])
    next_v = last_values
    for t in range(T - 1, -1, -1):
        nd = 1.0 - dones[t]
        delta = rewards[t] + gamma * nd * next_v - values[t]
        running = delta + gamma * lam * nd * running
        adv[t] = running
        next_v = values[t]
    # END SOLUTION
    return adv, adv + values


T, N = 7, 5
rew, val = rng.normal(size=(T, N)), rng.normal(size=(T, N))
terminated, truncated = rng.random((T, N)) < 0.1, rng.random((T, N)) < 0.1
final_v = rng.normal(size=(T, N))
rew_b = np.stack([bootstrap_time_outs(rew[t], truncated[t], terminated[t], final_v[t], 0.99) for t in range(T)])
mine = my_gae(rew_b, val, (terminated | truncated).astype(float), val[-1] * 0.5, 0.99, 0.95)
ref = gae(rew_b, val, terminated | truncated, val[-1] * 0.5, 0.99, 0.95)
check("exercise 4: GAE advantages vs rl.ppo.gae", mine[0], ref[0], 1e-12)
check("exercise 4: GAE returns vs rl.ppo.gae", mine[1], ref[1], 1e-12)

# %% [markdown]
# ## 5. Training a shared policy on a multi-robot task
#
# `rl.pointmass.PointMassVecEnv` is a small pure-NumPy task: 1–3 point
# robots and 1–3 targets; a target counts once any robot touches it; the
# episode succeeds when all are touched. Each robot sees its own velocity,
# the targets and the other robots *in its own frame*, through two GEE
# categories (`"targets"`, `"neighbors"`), so one network handles every
# count. All robots share the policy and the team reward. The trainer
# flattens the robots of all environments into agent slots and masks the
# empty ones, so no loss, mean or gradient sees them.

# %%
iterations = 60 if CI else 80    # CI: 30 was enough on one CPU, gave 45 % on an AVX-512 one
env = PointMassVecEnv(n_envs=32 if CI else 64, seed=0)
summary = train(env, OUT_DIR, iterations=iterations, config=PPOConfig(), seed=0, checkpoint_every=10)
policy = load_policy(summary["policy"])
result = evaluate(policy, PointMassVecEnv(n_envs=100, seed=999), deterministic=True)
print(f"deterministic policy on 100 unseen episodes: success {result['success_rate']:.0%}, "
      f"mean length {result['length_mean']:.1f} decisions")
print("learning curves:", summary["png"])
if not result["success_rate"] >= 0.5:
    raise AssertionError(f"training: success {result['success_rate']:.0%} < 50 %, the policy should have learned the task by now")

# %% [markdown]
# Things to try: set `entropy_coef=0` or `schedule="fixed"` in `PPOConfig`
# and compare the curves; train with `agents=(1, 1)` and evaluate with
# `agents=(3, 3)` — the GEE takes any number of neighbours.
