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
# # 07 — Box packing and saliency: what does a robot attend to?
#
# The paper's second task: a team of robots pushes every box into a packing
# site, and a *saliency map* shows which boxes and neighbours each robot's
# encoders are sensitive to. In this notebook you
# 1. meet the packing task (`sim/packing.py`): spawn, observation, reward,
# 2. see the **distance curriculum** as a picture,
# 3. derive the saliency of a max-pool encoder — the gradient of a max-pool
#    output with respect to each entity — and find which entities can have
#    non-zero saliency at all,
# 4. implement saliency with the layers' backward (exercise) and check it
#    against `ActorCritic.saliency`,
# 5. draw a trained policy's saliency over one episode, as the paper's
#    figure does, and check the paper's observations on it.
#
# The full evaluation (the 1–10 robots × 1–10 boxes grid, GIFs, the
# observations pooled over many episodes) is `multientity reproduce
# packing`; one episode's figure is `multientity saliency CHECKPOINT --seed S`.

# %%
import csv
import os
import pathlib
import tempfile

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

import multientity
import sim
from gee import ActorCritic
from multientity import packing_saliency
from multientity.packing_eval import load_packing_policy, packing_env_kwargs
from sim.packing import DEFAULT_SCALES, PackingEnv, spawn

CI = os.environ.get("MULTIENTITY_CI") == "1"
OUT = tempfile.mkdtemp(prefix="multientity_nb07_") if CI else os.path.join("runs", "nb07")
os.makedirs(OUT, exist_ok=True)
print("figures go to", OUT)
# Shipped files live in the source checkout, next to the package (pip install -e .).
ROOT = pathlib.Path(multientity.__file__).resolve().parents[1]
FIRST_RUN = ROOT / "reports" / "packing" / "first_run"
POLICY = next((p for p in (ROOT / "checkpoints" / "packing_gee.npz", FIRST_RUN / "policy_it600.npz")
               if p.is_file()), None)
if POLICY is None or not (FIRST_RUN / "progress.csv").is_file():
    raise FileNotFoundError(f"no packing policy or first-run log under {ROOT}: this notebook needs the "
                            "checkpoints/ and reports/ of a source checkout, installed with pip install -e .")
print("packing policy:", POLICY.relative_to(ROOT))


def check(name, got, want, atol=1e-10, rtol=1e-8):
    """Raise AssertionError naming `name` unless `got` has the shape of `want` and matches it."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    if got.shape != want.shape:
        raise AssertionError(f"{name}: shape {got.shape}, expected {want.shape}")
    np.testing.assert_allclose(got, want, rtol=rtol, atol=atol, err_msg=name)

# %% [markdown]
# ## 1. The task
#
# 1–4 robots (0.8 m × 0.5 m, 50 kg, body-velocity commands) must push 1–4
# boxes (0.5 m squares, 5 kg, ground friction 0.5) into a site, a disk of
# radius 1.5 m at the origin. A box is in the site while its centre is; the
# episode succeeds when every box is in, and ends after 45 s otherwise.
# Robots spawn 2–10 m and boxes 1.5–10 m from the site's centre, in random
# directions, never overlapping. Each robot observes, in its body frame:
#
# - `local`: own velocity, yaw rate, last command, the site's position, time left;
# - `neighbors (A, A-1, 14)`: every other robot (position, heading, velocity,
#   short position history, where its command leads);
# - `boxes (A, B, 11)`: each box's position, its positions 0.5, 1 and 1.5 s
#   ago, the box-to-site vector and an in-site flag.
#
# The team reward is the paper's table (per decision times 0.1 s, except
# termination):

# %%
for term, scale in DEFAULT_SCALES.items():
    print(f"  {term:17s} {scale:+.2f}" + ("   (added shaping, not the paper's)" if term.startswith("shaping") else ""))

env = sim.make("packing", n_robots=3, n_boxes=4, seed=7)
obs = env.reset()
print({k: v.shape for k, v in obs.items()})
fig = env.render()
fig.savefig(os.path.join(OUT, "07_scene.png"), dpi=80)
plt.close(fig)

# A box straight ahead of a robot appears at +x in its body frame:
obs1 = env.reset_to(robot_pos=[[3.0, 3.0]], robot_yaw=[np.pi / 2], box_pos=[[3.0, 5.0]])
print("box seen at (x, y) =", obs1["boxes"][0, 0, :2], "m (body frame: 2 m ahead)")

# %% [markdown]
# ## 2. The distance curriculum
#
# Far boxes are hard: a policy that has never packed a box cannot learn from
# episodes in which every box is 10 m away. So training starts close and
# moves out: per environment, the upper bound of both spawn ranges is
# $2 + \ell$ m at level $\ell \in \{0, \dots, 8\}$; a success raises
# $\ell$ by one (1 m), anything else lowers it by one. Left: where robots
# and boxes spawn at three levels. Right: the first training run's mean
# level and success rate (`reports/packing/first_run/progress.csv`); the
# success rate is measured *at the current level*, so it stays high while
# the task gets harder.

# %%
cur = PackingEnv(curriculum=True)
fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
rng = np.random.default_rng(0)
for level, colour in ((0, "tab:blue"), (3, "tab:orange"), (8, "tab:purple")):
    rd, bd = cur.spawn_ranges(level)
    pts = [spawn(rng, 4, 4, rd, bd) for _ in range(40 if CI else 150)]
    boxes = np.concatenate([p[2] for p in pts])
    robots = np.concatenate([p[0] for p in pts])
    ax[0].scatter(*robots.T, s=4, color=colour, alpha=0.5, marker="s")
    ax[0].scatter(*boxes.T, s=4, color=colour, alpha=0.5, label=f"level {level}: up to {rd[1]:g} m")
ax[0].add_patch(plt.Circle((0, 0), 1.5, color="tab:green", alpha=0.3))
ax[0].set(aspect="equal", title="spawns (squares robots, dots boxes)", xlabel="x (m)", ylabel="y (m)")
ax[0].legend(fontsize=8, loc="upper right")
with open(FIRST_RUN / "progress.csv", newline="") as f:
    rows = [r for r in csv.DictReader(f) if r["level_mean"] not in ("", None)]
steps = np.array([float(r["agent_steps"]) for r in rows]) / 1e6
ax[1].plot(steps, [float(r["level_mean"]) for r in rows], label="mean level (0-8)")
ax2 = ax[1].twinx()
ax2.plot(steps, [float(r["success_rate"]) for r in rows], color="tab:green", alpha=0.6, label="success rate")
ax[1].set(xlabel="agent-steps (millions)", ylabel="curriculum level", title="the first training run")
ax2.set_ylabel("training success rate")
ax[1].legend(loc="lower right", fontsize=8)
ax2.legend(loc="center right", fontsize=8)
fig.tight_layout()
fig.savefig(os.path.join(OUT, "07_curriculum.png"), dpi=80)
plt.close(fig)
# the rule itself, on one environment at level 7: a success (a box placed in the site) raises the level,
# but not above 8; a time-out (a box 8 m out, a 0.3 s limit) lowers it
lv = PackingEnv(n_robots=1, n_boxes=1, curriculum=True, curriculum_level=7, time_limit_s=0.3, record=False)
for box in ((0.5, 0.0), (0.5, 0.0), (8.0, 0.0)):
    lv.reset_to(robot_pos=[[4.0, 4.0]], robot_yaw=[0.0], box_pos=[box])
    while not lv.done:
        lv.step(np.zeros((1, 3)))
    print("success " if lv.in_site.all() else "time-out", "-> level", lv.level)
check("curriculum: the level after success, success, time-out from level 7", lv.level, 7)

# %% [markdown]
# ## 3. Saliency of a max-pool: the derivation
#
# For one robot and one category, the encoder is
# $g_c = \max_{k \in \mathcal{R}} \phi_c(x_k)$ for each channel
# $c = 1, \dots, H$ ($H = 16$), with $\phi$ the shared per-entity MLP and
# $\mathcal{R}$ the real (unmasked) entities. The paper's saliency of entity
# $k$ is the size of $\partial g / \partial x_k$; `ActorCritic.saliency`
# takes its Frobenius norm
#
# $$ S_k = \Big\lVert \frac{\partial g}{\partial x_k} \Big\rVert_F
#        = \Big( \sum_{c=1}^{H} \big\lVert \nabla_{x_k} g_c \big\rVert^2 \Big)^{1/2}. $$
#
# Where channel $c$'s maximum is attained by one entity $k^*_c$, the max is
# locally just that entity's value, $g_c = \phi_c(x_{k^*_c})$, so
#
# $$ \nabla_{x_k} g_c = \mathbb{1}[k = k^*_c] \, \nabla \phi_c(x_k), \qquad
#    S_k^2 = \sum_{c:\, k^*_c = k} \big\lVert \nabla \phi_c(x_k) \big\rVert^2 . $$
#
# (At a tie of $n$ entities this project splits the gradient evenly, as
# `torch.amax` does: each tied entity gets $\frac1n \nabla \phi_c$.)
#
# Consequences:
# - **Only arg-max entities can have non-zero saliency.** An entity that wins
#   no channel has $S_k = 0$ *exactly*: moving it a little changes no
#   channel's maximum, so the encoder's output ignores it. Padding never wins.
# - **At most $H$ entities per category are salient**: with 30 boxes and 16
#   channels, at least 14 boxes have saliency 0 at any moment.
# - **Some entity always is**: every channel has a winner, so a category with
#   at least one real entity has an entity with $S_k > 0$ (unless $\nabla
#   \phi_c$ vanishes, which ELU layers essentially never do). Saliency of the
#   GEE output cannot say "the robot looks at no box"; only relative values
#   within a category mean something, which is why the figures normalise per
#   robot and category.
# - Saliency is of the encoder's output, not of the action: a salient box is
#   one the 16-number summary depends on, whatever the policy head then does
#   with it.
#
# Computing $S$: one backward pass per channel $c$, starting from
# $\bar g = e_c$; the max-pool routes $e_c$ to $k^*_c$ and the MLP's backward
# carries it to $x_{k^*_c}$; summing the squares over channels gives $S^2$.
# (One backward with $\bar g = \mathbf{1}$ gives $\sum_c \nabla_{x_k} g_c$,
# whose norm is not $S_k$ when an entity wins several channels.)
#
# First, the claim on a crowded scene — 30 boxes, an untrained network:

# %%
crowd = PackingEnv(n_robots=2, n_boxes=(1, 10))
r30 = np.random.default_rng(3)
ang = r30.uniform(-np.pi, np.pi, 30)
obs30 = crowd.reset_to([[0.0, -8.0], [0.0, 8.0]], [0.0, 0.0],
                       np.c_[np.cos(ang), np.sin(ang)] * r30.uniform(3, 9, (30, 1)))
ac0 = ActorCritic(crowd.local_dim, crowd.entity_dims, crowd.action_dim, seed=2)
S30 = ac0.saliency(obs30, "boxes")                                             # (2, 30)
enc = ac0.encoders["boxes"]
h30 = enc.mlp.forward(obs30["boxes"].reshape(60, -1)).reshape(2, 30, -1)       # (2, 30, 16)
winners = [set(h30[r].argmax(axis=0)) for r in range(2)]
for r in range(2):
    print(f"robot {r}: {np.count_nonzero(S30[r])} of 30 boxes salient, {len(winners[r])} win a channel")
    if set(np.flatnonzero(S30[r])) != winners[r]:
        raise AssertionError("the salient boxes must be exactly the boxes that win a channel")

# %% [markdown]
# ## 4. Exercise: saliency with the layers' backward
#
# Implement `my_saliency(enc, x, mask)` for one `GlobalEntityEncoder`
# without calling `enc.forward` or `enc.backward`: run the per-entity MLP
# (`enc.mlp.forward` on the `(B*K, d)` rows), do the masked max-pool
# routing yourself (the winners of each channel among the real entities,
# ties split evenly), and for each channel carry the routed gradient back
# through `enc.mlp.backward(dh, param_grads=False)`. Return
# $S$ of shape `(B, K)`, 0 for padding and for rows without real entities.

# %%
def my_saliency(enc, x, mask):
    """enc: a GlobalEntityEncoder; x (B, K, d) entity states, mask (B, K) bool -> S (B, K) = ||dg/dx_k||_F."""
    B, K, d = x.shape
    # BEGIN SOLUTION
    h = enc.mlp.forward(x.reshape(B * K, d)).reshape(B, K, -1)                 # (B, K, H)
    hm = np.where(mask[:, :, None], h, -np.inf)
    g = hm.max(axis=1) if K else np.zeros((B, h.shape[2]))
    won = (hm == g[:, None, :]) & mask[:, :, None]                             # (B, K, H) winners
    share = won / np.maximum(won.sum(axis=1, keepdims=True), 1)               # even split at ties
    sq = np.zeros((B, K))
    for c in range(h.shape[2]):
        dh = np.zeros_like(h)
        dh[:, :, c] = share[:, :, c]
        dx = enc.mlp.backward(dh.reshape(B * K, -1), param_grads=False).reshape(B, K, d)
        sq += (dx ** 2).sum(axis=2)
    # END SOLUTION
    return np.sqrt(sq)


# %% [markdown]
# The check builds a batch of packing observations from three environments
# with different numbers of robots and boxes (so rows and entities are
# padded), puts values above every real one into the padded entities (a
# routing that forgets the mask lets them win), makes two boxes and two
# neighbours of robot 0 identical (a tie on every channel: each must get
# half), and compares with `ActorCritic.saliency` for both categories,
# first on the rows without ties, then on all.

# %%
def saliency_check_obs():
    envs = [PackingEnv(n_robots=n, n_boxes=b, seed=s) for n, b, s in ((4, 4, 0), (2, 3, 1), (3, 1, 2))]
    for e in envs:
        e.reset()
    obs = PackingEnv.observe_batch(envs, 4, {"neighbors": 3, "boxes": 4})
    for c in ("boxes", "neighbors"):
        x = obs[c]
        x[~obs[c + "_mask"]] = 50.0                                  # padding above every real value
        x[0, 1] = x[0, 0]                                            # a tie in every channel
    return obs


def check_saliency(fn):
    obs = saliency_check_obs()
    ac = ActorCritic(PackingEnv().local_dim, PackingEnv().entity_dims, 3, seed=4)
    for c in ("boxes", "neighbors"):
        mask = obs[c + "_mask"]
        ref = ac.saliency(obs, c)
        got = fn(ac.encoders[c], obs[c], mask)
        what = f"exercise (my_saliency): {c} "
        check(what + "S of the padded entities (must be 0; their values are above the real ones)",
              np.where(mask, 0.0, got), np.zeros_like(ref), atol=0)
        check(what + "S vs ActorCritic.saliency (rows without ties)", got[1:], ref[1:])
        check(what + "S at two identical entities (ties: each gets half of every channel)", got[0, :2], ref[0, :2])
        check(what + "S vs ActorCritic.saliency", got, ref)
    print("my_saliency: correct")


check_saliency(my_saliency)

# %% [markdown]
# ## 5. A trained policy's saliency over one episode
#
# `multientity.packing_saliency.record` runs seeded episodes with the
# saliency of every robot for every box and neighbour at every decision
# (on the observation the network sees, normalised if the policy was
# trained so), and the contacts. `draw_figure` draws three moments like the
# paper's figure: a line from each robot to each entity, width and opacity
# proportional to the saliency normalised per robot and category.
# `check_observations` turns the paper's observations into numbers.
# (Uses the shipped `checkpoints/packing_gee.npz`, else the first run's
# policy at iteration 600.)

# %%
policy = load_packing_policy(POLICY)
limit = 3.0 if CI else 45.0
trace = packing_saliency.record(policy, packing_env_kwargs(policy, 4, 4, limit), 1, seed=1000)[0]
moments, labels = packing_saliency.choose_moments(trace)
path = packing_saliency.draw_figure(trace, moments, labels, os.path.join(OUT, "07_saliency.png"))
print("figure:", path, "| episode:", trace["result"])
print("\n".join(packing_saliency.observation_lines(packing_saliency.check_observations(trace))))

# %% [markdown]
# The derivation on the trained policy: at every decision, each robot's
# salient boxes are exactly the boxes that win a channel of its box
# encoder. With 4 boxes and 16 channels, how often is a box ignored
# completely (saliency 0)?

# %%
ignored = (trace["boxes"] == 0).sum(axis=2)                                   # (T, R) boxes with S = 0
print(f"{trace['boxes'].shape[0]} decisions x 4 robots: a robot's box encoder ignores "
      + ", ".join(f"{n} boxes in {100 * np.mean(ignored == n):.0f} %" for n in range(4))
      + " of them (never all 4: every channel has a winner)")
if (ignored == 4).any():
    raise AssertionError("a robot with 4 real boxes must find at least one of them salient")
