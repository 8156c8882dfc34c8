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
# # 01 — The Global Entity Encoder from scratch
#
# A robot sees a *set* of entities of one category — neighbours, goals,
# boxes — whose number changes from episode to episode and whose order means
# nothing. The Global Entity Encoder (GEE) of An et al. turns such a set into
# one fixed-size vector:
#
# $$ g = \max_{k \in \mathcal{R}} \; \phi(x_k), \qquad x_k \in \mathbb{R}^d,\; g \in \mathbb{R}^H $$
#
# where $\phi$ is one small MLP shared by all entities, the max is taken
# channel by channel, and $\mathcal{R}$ is the set of *real* entities (a
# batch pads every set to the same length $K$ and marks the padding with a
# mask).
#
# In this notebook you
# 1. see why $g$ does not depend on the order of the entities,
# 2. derive the backward pass of a Linear layer and of the masked max-pool,
# 3. implement both and check them with centred finite differences
#    (`gee.gradcheck`), the way every layer of this project is checked.

# %%
import os
import tempfile

import numpy as np

import gee
from gee import GlobalEntityEncoder, gradcheck, rel_error

rng = np.random.default_rng(0)
CI = bool(os.environ.get("MULTIENTITY_CI"))
OUT_DIR = tempfile.mkdtemp(prefix="nb01_") if CI else os.path.join("runs", "nb01")
os.makedirs(OUT_DIR, exist_ok=True)
print("figures go to", OUT_DIR)


def check(name, got, want, tol=1e-7):
    """Raise AssertionError naming `name` unless `got` has the shape of `want`
    and their relative error (gee.rel_error) is at most `tol`."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    if got.shape != want.shape:
        raise AssertionError(f"{name}: shape {got.shape}, expected {want.shape}")
    err = rel_error(got, want)
    print(f"  {name}: relative error {err:.1e}")
    if not err <= tol:                    # also catches NaN
        raise AssertionError(f"{name}: relative error {err:.1e} > {tol:.0e}")

# %% [markdown]
# ## 1. Why the encoder is permutation invariant
#
# Let $\pi$ permute the entities. Because the *same* $\phi$ is applied to
# every entity, $\phi(x_{\pi(k)})$ is just the list $\phi(x_k)$ reordered,
# and a maximum over a set does not care about order:
#
# $$ g(x_{\pi(1)}, \dots, x_{\pi(K)}) = \max_k \phi(x_{\pi(k)}) = \max_k \phi(x_k) = g(x_1, \dots, x_K). $$
#
# Padding is handled by excluding masked rows from the max, so adding padded
# rows changes nothing either. A category with **no** real entity (a robot
# alone has no neighbours) pools, by this project's definition, to the zero
# vector.
#
# Let us check it on the reference encoder:

# %%
enc = GlobalEntityEncoder(in_dim=4, hidden=(16, 8), out_dim=6, seed=0)
x = rng.standard_normal((3, 5, 4))              # 3 robots, 5 entities, 4 features
mask = np.ones((3, 5), dtype=bool)
g = enc.forward(x, mask)
g_perm = enc.forward(x[:, rng.permutation(5)], mask)
padded = np.concatenate([x, 50 * rng.standard_normal((3, 2, 4))], axis=1)
g_pad = enc.forward(padded, np.concatenate([mask, np.zeros((3, 2), bool)], axis=1))
print("max |g - g_perm| =", np.abs(g - g_perm).max())
print("max |g - g_pad|  =", np.abs(g - g_pad).max())
print("empty category   ->", enc.forward(np.zeros((1, 0, 4)), np.zeros((1, 0), bool)))

# %% [markdown]
# ## 2. Backward of a Linear layer
#
# For $y = x W^\top + b$ with $x \in \mathbb{R}^{N\times I}$,
# $W \in \mathbb{R}^{O \times I}$ (PyTorch's layout), and an upstream gradient
# $\bar y = \partial L / \partial y \in \mathbb{R}^{N \times O}$:
#
# $$ y_{no} = \sum_i x_{ni} W_{oi} + b_o \;\Rightarrow\;
#    \bar x_{ni} = \sum_o \bar y_{no} W_{oi},\quad
#    \bar W_{oi} = \sum_n \bar y_{no} x_{ni},\quad
#    \bar b_o = \sum_n \bar y_{no}. $$
#
# In matrix form: $\bar x = \bar y W$, $\bar W = \bar y^\top x$, $\bar b = \mathbf{1}^\top \bar y$.
#
# **Exercise 1.** Implement `linear_backward`.

# %%
def linear_forward(x, W, b):
    """x (N, I), W (O, I), b (O,) -> y (N, O)."""
    return x @ W.T + b


def linear_backward(dy, x, W):
    """dy (N, O), x (N, I), W (O, I) -> (dx (N, I), dW (O, I), db (O,))."""
    # BEGIN SOLUTION
    dx = dy @ W
    dW = dy.T @ x
    db = dy.sum(axis=0)
    # END SOLUTION
    return dx, dW, db


# %% [markdown]
# The check compares your gradients with centred differences,
# $\partial_i \approx \frac{f(x + h e_i) - f(x - h e_i)}{2h}$ contracted with
# the upstream gradient, and asks for a relative error below $10^{-7}$ in float64.

# %%
def check_linear_backward(fn):
    r = np.random.default_rng(1)
    x, W, b = r.standard_normal((5, 4)), r.standard_normal((3, 4)), r.standard_normal(3)
    dy = r.standard_normal((5, 3))
    dx, dW, db = fn(dy, x, W)
    what = "exercise 1 (linear_backward): {} vs finite differences"
    check(what.format("dx"), dx, gradcheck(lambda x_: linear_forward(x_, W, b), x, dy))
    check(what.format("dW"), dW, gradcheck(lambda W_: linear_forward(x, W_, b), W, dy))
    check(what.format("db"), db, gradcheck(lambda b_: linear_forward(x, W, b_), b, dy))
    print("linear_backward: correct")


check_linear_backward(linear_backward)

# %% [markdown]
# ## 3. Backward of the masked max-pool
#
# Forward, per robot $b$ and channel $c$:
# $g_{bc} = \max_{k:\, m_{bk}} h_{bkc}$. Near a point where the maximum is
# attained by a single entity $k^\*$, $g_{bc} = h_{bk^\*c}$ locally, so
#
# $$ \frac{\partial g_{bc}}{\partial h_{bkc}} = \mathbb{1}[k = k^\*_{bc}], \qquad
#    \bar h_{bkc} = \bar g_{bc}\, \mathbb{1}[k = k^\*_{bc}]. $$
#
# The gradient is *routed* to the winning entity of each channel; every
# other entity, and every masked one, gets zero.
#
# **Ties.** Where several real entities attain the max the function is not
# differentiable. Any convex combination of the tied entities' indicators is
# a valid subgradient; this project splits $\bar g_{bc}$ *evenly* among the
# $n_{bc}$ tied entities (as `torch.amax` does):
#
# $$ \bar h_{bkc} = \bar g_{bc}\, \frac{\mathbb{1}[h_{bkc} = g_{bc}]\, m_{bk}}{n_{bc}}. $$
#
# Even splitting keeps the input gradient permutation-*equivariant*
# (permuting the entities permutes their gradients); "first arg-max wins"
# would not. An empty row ($n_{bc} = 0$) gets no gradient.
#
# **Exercise 2.** Implement the masked max-pool forward (zeros for rows
# without a real entity) and backward (even split at ties).

# %%
def maxpool_forward(h, mask):
    """h (B, K, H), mask (B, K) bool -> g (B, H); rows without a real entity give 0."""
    # BEGIN SOLUTION
    hm = np.where(mask[:, :, None], h, -np.inf)
    g = hm.max(axis=1) if h.shape[1] else np.zeros((h.shape[0], h.shape[2]))
    g[~mask.any(axis=1)] = 0
    # END SOLUTION
    return g


def maxpool_backward(dg, h, mask, g):
    """dg (B, H), h (B, K, H), mask (B, K), g (B, H) from forward -> dh (B, K, H)."""
    # BEGIN SOLUTION
    winners = (h == g[:, None, :]) & mask[:, :, None]
    n_ties = winners.sum(axis=1)
    dh = winners * (dg / np.maximum(n_ties, 1))[:, None, :]
    # END SOLUTION
    return dh


# %% [markdown]
# The check runs your pool on data made to catch the usual mistakes: a
# padded entity whose values exceed every real one (a forward or backward
# that forgets the mask picks it), a padded entity that *ties* the real
# maximum (a backward that forgets the mask gives it a share), two real
# entities that tie (the share must be even), and an empty row. It compares
# with the reference `gee.MaskedMaxPool`, and on tie-free data with finite
# differences.

# %%
def maxpool_check_data():
    """h (4, 5, 3), mask (4, 5): row 0 empty; row 1 has a padded entity above
    every real one; in row 2 a padded entity ties the real max of channel 0
    and two real entities tie in channel 1; row 3 is all real."""
    r = np.random.default_rng(2)
    h = r.standard_normal((4, 5, 3))
    mask = np.array([[0, 0, 0, 0, 0],
                     [1, 1, 0, 1, 0],
                     [1, 1, 1, 0, 0],
                     [1, 1, 1, 1, 1]], dtype=bool)
    h[1, 2] = h[1, 4] = h[1].max() + 5.0               # padding that beats every real entity
    h[2, 3, 0] = h[2, :3, 0].max()                     # padding that ties the real max
    h[2, 0, 1] = h[2, 2, 1] = h[2, :3, 1].max() + 1.0  # two real entities tie
    return h, mask


def check_maxpool(fwd, bwd):
    what = "exercise 2 ({}): {}"
    h, mask = maxpool_check_data()
    dg = np.random.default_rng(3).standard_normal((4, 3))
    ref = gee.MaskedMaxPool()
    g = fwd(h, mask)
    check(what.format("maxpool_forward", "g vs gee.MaskedMaxPool (padding above the real values, an empty row)"),
          g, ref.forward(h, mask), tol=0)
    dh = bwd(dg, h, mask, g)
    dh_ref = ref.backward(dg)
    check(what.format("maxpool_backward", "dh of the padded entities (must be 0, one ties the real max)"),
          np.where(mask[:, :, None], 0.0, dh), np.zeros_like(h), tol=0)
    check(what.format("maxpool_backward", "dh at a tie of two real entities (split evenly)"),
          dh[2, :, 1], dh_ref[2, :, 1], tol=1e-12)
    check(what.format("maxpool_backward", "dh vs gee.MaskedMaxPool"), dh, dh_ref, tol=1e-12)
    # tie-free data: the max is differentiable there, so finite differences apply
    r = np.random.default_rng(4)
    h2, mask2, dg2 = r.standard_normal((3, 6, 2)), r.random((3, 6)) < 0.6, r.standard_normal((3, 2))
    mask2[:, 0] = True
    check(what.format("maxpool_backward", "dh vs finite differences"),
          bwd(dg2, h2, mask2, fwd(h2, mask2)), gradcheck(lambda h_: fwd(h_, mask2), h2, dg2))
    print("maxpool forward/backward: correct")


check_maxpool(maxpool_forward, maxpool_backward)

# %% [markdown]
# ## 4. The whole encoder, checked the same way
#
# The reference `GlobalEntityEncoder` chains Linear, ELU and the pool; its
# backward is the chain rule through them. Here is the same finite-difference
# check on every parameter array, as the test suite runs it:

# %%
enc = GlobalEntityEncoder(in_dim=3, hidden=(6,), out_dim=4, seed=1)
x = rng.standard_normal((2, 5, 3))
m = np.ones((2, 5), bool)
m[1, 3:] = False
dg = rng.standard_normal((2, 4))
enc.zero_grad()
enc.forward(x, m)
dx = enc.backward(dg)
print(f"dx: {rel_error(dx, gradcheck(lambda x_: enc.forward(x_, m), x, dg)):.1e}")
for name, p in enc.params.items():
    num = gradcheck(lambda _: enc.forward(x, m), p, dg)
    print(f"{name:14s}: {rel_error(num, enc.grads[name]):.1e}")

# %% [markdown]
# ## 5. Which entity does each channel listen to?
#
# Each output channel is decided by exactly one entity (its arg-max). The
# picture shows, for one robot and 6 entities, which entity wins each of the
# 16 channels of a default-sized encoder, and the per-entity saliency
# $\lVert \partial g / \partial x_k \rVert_F$ that `ActorCritic.saliency`
# reports (the paper's sensitivity analysis). Entities that win no channel
# have zero saliency: the encoder ignores them entirely at this input.

# %%
import matplotlib.pyplot as plt

enc16 = GlobalEntityEncoder(in_dim=4, seed=3)
x1 = rng.standard_normal((1, 6, 4))
m1 = np.ones((1, 6), bool)
h = enc16.mlp.forward(x1.reshape(6, 4)).reshape(1, 6, 16)
winner = h[0].argmax(axis=0)
enc16.forward(x1, m1)
sal = np.zeros(6)
for ch in range(16):
    d = np.zeros((1, 16))
    d[0, ch] = 1
    sal += (enc16.backward(d, param_grads=False)[0] ** 2).sum(axis=1)
sal = np.sqrt(sal)

fig, ax = plt.subplots(1, 2, figsize=(9, 3))
ax[0].scatter(range(16), winner, color="tab:blue", s=40)      # a marker per channel: entity 0 is visible too
ax[0].set(xlabel="output channel", ylabel="winning entity", title="arg-max entity per channel",
          yticks=range(6), ylim=(-0.5, 5.5))
ax[0].grid(axis="y", alpha=0.3)
ax[1].bar(range(6), sal, color="tab:orange")
ax[1].set(xlabel="entity", ylabel="||dg/dx_k||", title="saliency")
fig.tight_layout()
fig.savefig(os.path.join(OUT_DIR, "01_gee_winners.png"), dpi=80)
plt.close(fig)
print("channels won per entity:", np.bincount(winner, minlength=6))
print("saliency per entity:    ", np.round(sal, 3))
if not np.all((np.bincount(winner, minlength=6) == 0) == (sal == 0)):
    raise AssertionError("an entity that wins no channel must have zero saliency (and only such an entity)")
