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
# # 05 — The centroid MPC: condensing, Jacobians, SLSQP
#
# The paper's optimal-control baseline (§IV-D) moves the **centroid** of $R$
# robots to a goal while keeping every pair $2\rho = 1.6$ m apart and every
# robot inside its body-frame velocity limits. Per robot $i$ and step $k$:
#
# $$ x_{i,k} = [p^x, p^y, \psi, \dot p^x, \dot p^y, \dot\psi] \;\text{(world frame)}, \qquad
#    u_{i,k} = [\ddot p^x, \ddot p^y, \ddot\psi] $$
#
# $$ \min_{U} \sum_{k} \Big\| \tfrac1R\textstyle\sum_i p_{i,k} - c^\ast \Big\|_{1,W_c}
#    + \Big\| \tfrac1R\textstyle\sum_i \dot p_{i,k} \Big\|^2_{W_{\dot c}}
#    + \textstyle\sum_i \|x_{i,k} - x^\ast_i\|^2_{W_x} + \|u_{i,k}\|^2_{W_u} $$
#
# subject to $\|p_{i,k} - p_{j,k}\| \ge 2\rho$, $|{}_b\dot p^x| \le 2$,
# $|{}_b\dot p^y| \le 1$, $|\dot\psi| \le 1.5$, with the semi-implicit Euler
# model $\dot q_{k+1} = \dot q_k + \Delta t\, u_k$, $q_{k+1} = q_k + \Delta t\, \dot q_{k+1}$
# ($N = 30$, $\Delta t = 1/30$ s, the weights of the paper's appendix table).
#
# In this notebook you
# 1. **condense** the dynamics: every position is an affine function of the
#    stacked inputs, so the inputs are the only decision variables;
# 2. derive the gradient of the (smoothed) 1-norm centroid cost and the
#    Jacobian of the squared-distance collision rows, and check them;
# 3. solve a small problem (3 robots) in closed loop and plot it.

# %%
import os
import tempfile

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

from gee import rel_error
from mpc import CentroidMPC, block_matrix, prediction_matrices, step
from mpc.blas_threads import blas_threads
from mpc.closed_loop import run_closed_loop, spawn
from mpc.condensed import Problem

CI = os.environ.get("MULTIENTITY_CI") == "1"
OUT = tempfile.mkdtemp(prefix="multientity_nb05_") if CI else os.path.join("runs", "nb05")
os.makedirs(OUT, exist_ok=True)
rng = np.random.default_rng(0)


def check(name, got, want, atol=1e-12):
    """Raise AssertionError naming `name` unless `got` has the shape of `want`
    and matches it within atol."""
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float),
                               rtol=0, atol=atol, err_msg=name)

# %% [markdown]
# ## 1. Condensing: positions are linear in the inputs
#
# Work with one coordinate $q$ of one robot and the **velocity increments**
# $\delta_j = \Delta t\, u_j$ (m/s — better scaled for the optimiser than
# accelerations of tens of m/s²). Unrolling the two Euler updates:
#
# $$ v_k = v_0 + \sum_{j<k} \delta_j, \qquad
#    q_k = q_0 + \Delta t \sum_{m=1}^{k} v_m
#        = q_0 + k\,\Delta t\, v_0 + \Delta t \sum_{j<k} (k - j)\, \delta_j . $$
#
# Stacking $k = 1..N$: $v = v_0 \mathbf 1 + M_v \delta$ and
# $q = q_0\mathbf 1 + \Delta t\,[1..N]\, v_0 + M_p \delta$ with
#
# $$ (M_v)_{k,j} = [j < k], \qquad (M_p)_{k,j} = \Delta t\,(k - j)\,[j < k] \qquad (k = 1..N,\ j = 0..N-1). $$
#
# **Input blocking** holds $\delta$ constant over blocks of steps:
# $\delta = T z$ with a 0/1 matrix $T$ of shape $(N, B)$; then the maps are
# $M_v T$ and $M_p T$. Fewer variables ($3RB$ instead of $3RN$) — and the
# paper's problem is recovered with $B = N$, $T = I$.
#
# **Exercise 1.** Build $M_v$ and $M_p$.

# %%
def my_prediction_matrices(N, dt):
    """(Mv, Mp), each (N, N): v_{1..N} = v0 + Mv d, q_{1..N} = q0 + dt*k*v0 + Mp d."""
    # BEGIN SOLUTION
    k = np.arange(1, N + 1)[:, None]
    j = np.arange(N)[None, :]
    Mv = (j < k).astype(float)
    Mp = dt * (k - j) * (j < k)
    # END SOLUTION
    return Mv, Mp


N, dt = 30, 1 / 30
Mv, Mp = my_prediction_matrices(N, dt)
# check 1: against a step-by-step Euler rollout of random increments
x0 = rng.normal(size=(1, 6))
deltas = rng.normal(size=(N, 3))
xs = [x0]
for k in range(N):
    xs.append(step(xs[-1], deltas[k][None] / dt, dt))
xs = np.concatenate(xs[1:])                                   # (N, 6)
check("exercise 1: Mv, shape (N, N)", np.shape(Mv), (N, N), atol=0)
check("exercise 1: Mp, shape (N, N)", np.shape(Mp), (N, N), atol=0)
q_pred = x0[0, :3] + dt * np.arange(1, N + 1)[:, None] * x0[0, 3:] + Mp @ deltas
v_pred = x0[0, 3:] + Mv @ deltas
check("exercise 1: Mv (velocities v0 + Mv d vs the Euler rollout)", v_pred, xs[:, 3:])
check("exercise 1: Mp (positions q0 + dt k v0 + Mp d vs the Euler rollout)", q_pred, xs[:, :3])
# check 2: the package's matrices
Mv_ref, Mp_ref = prediction_matrices(N, dt)
check("exercise 1: Mv vs mpc.prediction_matrices", Mv, Mv_ref)
check("exercise 1: Mp vs mpc.prediction_matrices", Mp, Mp_ref)
print("condensed prediction matches the Euler rollout: max error",
      float(np.abs(q_pred - xs[:, :3]).max()))
T = block_matrix(N, (1, 2, 3, 4, 5, 7, 8))
print("default blocking:", T.sum(0).astype(int), "-> B =", T.shape[1], "blocks")

# %% [markdown]
# ## 2. Gradients and Jacobians
#
# **Centroid cost.** With $e_{a,k} = \frac1R \sum_i q_{i,a,k} - c^\ast_a$
# ($a = x, y$) and the smoothed absolute value
# $h(e) = \sqrt{e^2 + \varepsilon^2} - \varepsilon$ ($\varepsilon = 1$ cm, so
# SLSQP sees a smooth function; the paper uses the 1-norm because it keeps
# the gradient bounded for far goals):
#
# $$ \frac{\partial}{\partial z_{i,a,b}} \sum_k W_{c,a}\, h(e_{a,k})
#    = \sum_k W_{c,a} \frac{e_{a,k}}{\sqrt{e_{a,k}^2 + \varepsilon^2}} \cdot \frac1R\, (M_p T)_{k,b} . $$
#
# Every other cost term is quadratic in $z$; the whole gradient is
# "upstream gradient w.r.t. $q$, $v$, $u$" times $M_pT$, $M_vT$, $T/\Delta t$.
#
# **Collision rows** in squared form (smooth everywhere, no square root):
# $g_{k} = \|p_{i,k} - p_{j,k}\|^2 - (2\rho)^2 \ge 0$. With
# $\Delta_k = p_{i,k} - p_{j,k}$:
#
# $$ \frac{\partial g_k}{\partial z_{i,a,b}} = 2\,\Delta_{a,k}\,(M_pT)_{k,b}, \qquad
#    \frac{\partial g_k}{\partial z_{j,a,b}} = -2\,\Delta_{a,k}\,(M_pT)_{k,b}, $$
#
# zero for every other robot: a row touches $2 \cdot 2 \cdot B$ of the variables.
#
# **Body-frame velocity rows.** ${}_b v^x = \cos\psi\, v^x + \sin\psi\, v^y$,
# ${}_b v^y = -\sin\psi\, v^x + \cos\psi\, v^y$. The yaw enters
# nonlinearly. `yaw_mode="exact"` keeps the rows exact with the product rule,
# $d\,{}_b v^x = \cos\psi\, dv^x + \sin\psi\, dv^y + {}_b v^y\, d\psi$ (and
# $d\,{}_b v^y = -\sin\psi\, dv^x + \cos\psi\, dv^y - {}_b v^x\, d\psi$).
# `yaw_mode="fixed"` (the fast default) first solves the yaw terms alone
# (a small least-squares problem), freezes that yaw plan, and the rows become
# *linear* in the $x, y$ variables — a restriction of the paper's feasible set,
# so its plans are feasible for the paper's problem (robots just do not turn
# to drive faster).
#
# **Exercise 2.** Write the Jacobian of the collision rows of one pair.

# %%
def my_collision_jacobian(Q, i, j, MpT):
    """Q (R, 2, N) planned positions, pair (i, j), MpT (N, B).
    Returns J (N, R, 2, B): J[k, r, a, b] = d g_k / d z[r, a, b]."""
    R, _, N_ = Q.shape
    J = np.zeros((N_, R, 2, MpT.shape[1]))
    # BEGIN SOLUTION
    delta = Q[i] - Q[j]                                        # (2, N)
    val = 2 * delta.T[:, :, None] * MpT[:, None, :]            # (N, 2, B)
    J[:, i] += val
    J[:, j] -= val
    # END SOLUTION
    return J


R = 3
ctrl = CentroidMPC(R)                                          # yaw_mode="fixed": variables (R, 2, B)
states = np.zeros((R, 6))
states[:, :2] = rng.uniform(-3, 3, (R, 2))
states[:, 3:5] = rng.uniform(-1, 1, (R, 2))
z = 0.3 * rng.normal(size=R * 2 * ctrl.B)


def positions(z):
    """Planned x, y of every robot (R, 2, N) for the variables z (R*2*B,)."""
    Q, _ = ctrl._predict(z, states[:, :2], states[:, 3:5])
    return Q


def rows(z, i=0, j=2):
    d = positions(z)[i] - positions(z)[j]
    return np.sum(d ** 2, 0) - (2 * ctrl.rho) ** 2              # (N,)


J = my_collision_jacobian(positions(z), 0, 2, ctrl.Mp).reshape(N, -1)
h = 1e-6
J_fd = np.stack([(rows(z + h * e) - rows(z - h * e)) / (2 * h) for e in np.eye(z.size)], 1)
err = rel_error(J, J_fd)
print(f"collision-row Jacobian vs centred differences: rel. error {err:.2e}")
if not err < 1e-6:
    raise AssertionError(f"exercise 2: J, the collision-row Jacobian of pair (0, 2) vs centred differences: "
                         f"relative error {err:.2e} >= 1e-6")
# the package's stacked Jacobian holds the same rows (pair (0, 2) is the second of (0,1), (0,2), (1,2));
# `Problem` (mpc/condensed.py) lists the data of one solve, with shapes and units
p = Problem(goal=np.zeros(2), q0=states[:, :2], v0=states[:, 3:5], q_ref=states[:, :3], pairs=ctrl.pairs_all,
            dmin2=np.full((3, N), 4 * ctrl.rho ** 2), f_const=0.0, yaw=np.zeros((R, N)))
sel = ctrl._select_rows(z, p, np.inf)
g_all, J_all = ctrl._constraints(z, p, sel, jac=True)
mine = (sel["cp"] == 1)
check("exercise 2: J vs the rows of CentroidMPC's stacked constraint Jacobian", J_all[len(sel["vr"]):][mine], J)
print("matches rows of CentroidMPC's stacked constraint Jacobian", J_all.shape)

# %% [markdown]
# ## 3. What makes SLSQP fast enough
#
# scipy's SLSQP builds a dense quasi-Newton (BFGS) matrix that starts at the
# identity **on every solve**. Warm-starting the variables is not enough: the
# solver then spends ~20 iterations relearning the curvature. The objective
# Hessian $H$ is known in closed form (the cost is quadratic except the
# smoothed 1-norm), so `CentroidMPC` solves in $w = L^\top z$ with
# $H = LL^\top$: the Hessian in $w$ is exactly the identity SLSQP starts
# from. Together with input blocking, lazily added constraint rows (those
# near-active at the warm start, plus any the solution violates, re-solved
# until none is) and the warm start from the shifted previous plan, this
# brings a warm solve down to a few iterations; `benchmarks/bench_mpc.py`
# measures it. Every returned plan is re-checked against **all** rows;
# `info["max_violation"]` and `info["status"]` report it.

# %%
states, goal = spawn(R, seed=1)
duration = 8.0 if CI else 12.0
with blas_threads(1):
    log = run_closed_loop(CentroidMPC(R), states, goal, duration_s=duration)
print(f"settling time to 0.1 m: {log['settling_time_s']:.2f} s, final error {log['centroid_error'][-1]:.4f} m")
print(f"min pairwise distance {log['min_distance'].min():.4f} m (bound 1.6 m); "
      f"max |body velocity| {np.abs(log['body_velocity']).max(axis=(0, 1)).round(4)} (bounds [2, 1, 1.5])")
print(f"median SLSQP iterations per step {np.median(log['iterations']):.0f}; statuses "
      f"{ {s: log['status'].count(s) for s in set(log['status'])} }")
if not log["min_distance"].min() >= 1.59:
    raise AssertionError(f"closed loop: min pairwise distance {log['min_distance'].min():.4f} m < 1.59 m")
if not np.all(np.abs(log["body_velocity"]) <= np.array([2, 1, 1.5]) + 1e-6):
    raise AssertionError("closed loop: a body-frame velocity exceeds its bound [2, 1, 1.5]")

# %%
xs = log["states"]
t = np.arange(len(xs)) * ctrl.dt
fig, ax = plt.subplots(1, 3, figsize=(14, 4))
for i in range(R):
    ax[0].plot(xs[:, i, 0], xs[:, i, 1], label=f"robot {i}")
    ax[0].plot(*xs[0, i, :2], "o", color=f"C{i}")
c = xs[:, :, :2].mean(1)
ax[0].plot(c[:, 0], c[:, 1], "k--", label="centroid")
ax[0].plot(*goal, "r*", ms=12, label="goal")
ax[0].set_aspect("equal")
ax[0].set_xlabel("x (m)")
ax[0].set_ylabel("y (m)")
ax[0].legend(fontsize=7)
ax[1].plot(t, log["centroid_error"], label="centroid error")
ax[1].plot(t, log["min_distance"], label="min pair distance")
ax[1].axhline(1.6, color="r", lw=0.8, ls=":")
ax[1].set_xlabel("t (s)")
ax[1].set_ylabel("m")
ax[1].legend()
bv = log["body_velocity"]
for i in range(R):
    ax[2].plot(t, bv[:, i, 0], color=f"C{i}")
    ax[2].plot(t, bv[:, i, 1], color=f"C{i}", ls="--")
ax[2].axhline(2, color="k", lw=0.8, ls=":")
ax[2].axhline(1, color="k", lw=0.8, ls=":")
ax[2].set_xlabel("t (s)")
ax[2].set_ylabel("body velocity (m/s): x solid, y dashed")
fig.tight_layout()
fig.savefig(os.path.join(OUT, "05_mpc_closed_loop.png"), dpi=80)
plt.close(fig)
print("figure written to", os.path.join(OUT, "05_mpc_closed_loop.png"))

# %% [markdown]
# ## 4. Things to try
#
# * `CentroidMPC(R, yaw_mode="exact")`: robots may now turn to use the faster
#   body x axis; compare settling times and solve times.
# * `CentroidMPC(R, paper_formulation=True)`: the paper's problem as written
#   (no blocking, every row) — count `info["n_vars"]`, `info["n_cons"]`.
# * `CentroidMPC(R, precondition=False)`: watch `info["iterations"]` grow.
# * Every option is a field of `mpc.MPCConfig` (units in its comments);
#   `CentroidMPC(R, maxiter=1)` hits SLSQP's iteration cap: read `info["status_message"]`.
