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
# # 04 — Training multi-robot navigation, GEE vs concatenation
#
# The paper's first claim: a policy whose neighbours and goals pass through
# Global Entity Encoders navigates a team of robots to many goals better than
# one that concatenates the same entities in a fixed-size vector, and it
# keeps working with more robots and goals than it was trained with.
#
# In this notebook you
# 1. run a short live training of a navigation policy (the same command that
#    trained the shipped checkpoints, with a tiny budget),
# 2. load the two shipped policies (`checkpoints/navigation_gee.npz`,
#    `checkpoints/navigation_concat.npz`) and their training logs,
# 3. show — exercise — that the GEE policy's action does not depend on the
#    order in which goals are listed while the concatenation policy's does,
# 4. compute a success rate with a Wilson 95 % interval — exercise — and
#    compare the encoders on a few seeded cross-corridor episodes.
#
# The full comparison (200 episodes, zero-shot scaling, GIFs) is
# `multientity reproduce navigation`, whose output is `reports/navigation.md`.

# %%
import math
import os
import pathlib
import tempfile

import numpy as np

import multientity
import sim
from multientity.evaluation import make_agent, run_episodes, summarize, wilson_interval
from rl import PPOConfig, load_policy, train

CI = bool(os.environ.get("MULTIENTITY_CI"))
# The shipped checkpoints and training logs live in the source checkout, next
# to the package (an editable install: pip install -e .), wherever the
# notebook runs from.
ROOT = pathlib.Path(multientity.__file__).resolve().parents[1]
GEE_CKPT = ROOT / "checkpoints" / "navigation_gee.npz"
CAT_CKPT = ROOT / "checkpoints" / "navigation_concat.npz"
for needed in (GEE_CKPT, CAT_CKPT, ROOT / "reports" / "navigation"):
    if not needed.exists():
        raise FileNotFoundError(
            f"{needed} not found: this notebook needs the shipped checkpoints/ and reports/ of a source "
            f"checkout, installed with pip install -e . (multientity is imported from {ROOT})")
OUT_DIR = pathlib.Path(tempfile.mkdtemp(prefix="nb04_") if CI else "runs/nb04")
print("outputs go to", OUT_DIR)


def check(name, ok, detail=""):
    """Raise AssertionError naming `name` (and `detail`) unless `ok`."""
    if not ok:
        raise AssertionError(f"{name}{': ' + detail if detail else ''}")

# %% [markdown]
# ## 1. A short live training run
#
# `sim.make_vec` gives a batch of navigation environments whose robots are
# flattened into agent slots; `rl.train` runs Beta-PPO on them and writes a
# CSV log, learning curves and checkpoints. The shipped policies came from
#
# ```
# multientity train navigation --encoder gee --terrain curriculum --shaping-metric geodesic \
#     --shaping-target matching --iterations 2000 --envs 64 --num-mini-batches 16 \
#     --schedule linear --learning-rate 3e-4 --curriculum-replay --validate-every 50 \
#     --stage2-iterations 75 --stage2-reward-form potential --stage2-gamma 0.995 \
#     --stage2-learning-rate 1e-4 --seed 0
# multientity train navigation --reward-form paper --encoder concat --terrain curriculum \
#     --shaping-metric geodesic --shaping-target matching --iterations 2000 --envs 64 \
#     --num-mini-batches 16 --schedule linear --learning-rate 3e-4 --curriculum-replay \
#     --validate-every 50 --seed 0
# ```
#
# The GEE policy is the final checkpoint of the first command's second stage;
# the concatenation policy is the second command's final checkpoint
# (`reports/navigation.md` says how each was trained). The GEE's first stage
# trains in the default reward form, `capped`: the paper's distance wage, at
# most 1 s of it per goal, the rest paid when the goal is touched. The
# paper's table as written (`--reward-form paper`, the concatenation run's)
# pays for hovering near a goal, and a long GEE run learns to
# (`reports/navigation/learner.md`, rounds 18-20).
#
# Here: open terrain, a budget of seconds (minutes outside CI).

# %%
venv = sim.make_vec("navigation", n_envs=2 if CI else 16, seed=0, terrain="open")
print("local features:", venv.local_dim, " entity categories:", venv.entity_dims, " slots:", venv.n_slots)
summary = train(venv, OUT_DIR / "live", iterations=3 if CI else 150,
                config=PPOConfig(num_steps_per_env=16 if CI else 64), network={"dtype": np.float32},
                seed=0, verbose=not CI, plot=True)
print("agent-steps:", summary["agent_steps"], " last row:",
      {k: round(float(v), 3) if v != "" else "no episode ended yet"
       for k, v in summary["last"].items() if k in ("success_rate", "return_mean")})

# %% [markdown]
# ### Why the shipped policies shape progress towards a matched goal
#
# The paper's distance reward, $\exp(-d^2)$, is zero 15–30 m from a goal, so
# this project adds a progress term (`sim/navigation.py`, module docstring).
# Its first form was the potential $\Phi = -\sum_g \min_r d(r, g)$: every
# open goal pulls on its nearest robot. A robot that is nearest to two goals
# on opposite sides then earns nothing for heading to either one — the sum
# of its two distances stays the same — so the policy learns to hover
# between goals. Rewarding each robot's progress towards the goal a greedy
# robot–goal matching gives it (`shaping_target="matching"`) has no such
# point, and measuring it along shortest paths around the walls
# (`shaping_metric="geodesic"`) points through doors instead of into walls.
# Neither is observed by the policy. The numbers for each choice are in
# `reports/navigation.md`.

# %%
from sim.navigation import reward_terms

goals = np.array([[10.0, 0.0], [-10.0, 0.0]])              # one robot, halfway between two goals
step = dict(robot_pos=np.array([[1.2, 0.0]]), robot_pos_before=np.array([[0.2, 0.0]]),  # 1 m east
            robot_vel=np.zeros((1, 2)), goals=goals, reached_before=np.zeros(2, bool),
            reached_now=np.zeros(2, bool), collided=np.zeros(1, bool), success=False)
for target in ("goals", "nearest", "matching"):
    print(f"shaping_target={target:8s}: progress reward for 1 m towards a goal =",
          round(reward_terms(shaping_target=target, **step)["shaping_progress"], 6))

# %% [markdown]
# ## 2. The shipped policies and how they were trained

# %%
import csv

import matplotlib.pyplot as plt

# The training logs shipped beside the reports. The GEE policy was trained in
# two stages in one command: 2,000 iterations of the capped reward form, then
# 75 of the potential form with a discount of 0.995 from that stage's final
# policy; this log holds both. It is stage 2's final checkpoint, so its spec
# below counts stage 2's iterations only. The concatenation policy is the
# final checkpoint of one stage of 2,000 iterations of the table's reward
# with the same batch shape (20 M agent-steps): with a quarter of that it
# never succeeded (reports/navigation/learner.md, round 18). The two runs
# shared their machines differently, so their minutes do not compare.
LOGS = {"gee": ROOT / "reports" / "navigation" / "seed_runs_capped" / "gee_s0" / "progress.csv",
        "concat": ROOT / "reports" / "navigation" / "seed_runs_stage2" / "concat_s0" / "progress.csv"}
fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
for name, log in LOGS.items():
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["time_s"]) for r in rows]) / 60
    # rows before the first finished episode have empty statistics
    ax[0].plot(t, [float(r["success_rate"] or "nan") for r in rows], label=name)
    ax[1].plot(t, [float(r["return_mean"] or "nan") for r in rows], label=name)
ax[0].set(xlabel="wall time (min)", ylabel="training success (last 100 episodes)")
ax[1].set(xlabel="wall time (min)", ylabel="team return")
ax[0].legend()
fig.tight_layout()
fig.savefig(OUT_DIR / "training_curves.png", dpi=80)

gee_policy, cat_policy = load_policy(GEE_CKPT), load_policy(CAT_CKPT)
for name, p in (("gee", gee_policy), ("concat", cat_policy)):
    print(f"{name:6s}: {p.ac.n_params():,} parameters, encoder {p.ac.config['encoder']}, "
          f"trained {p.spec['iteration']} iterations, {p.spec['agent_steps']:,} agent-steps")

# %% [markdown]
# ## 3. Order matters to one of them
#
# The GEE pools over entities with a max, so listing the goals in another
# order cannot change anything (in exact arithmetic; in float32 the last bits
# can move, see the check below). The concatenation encoder puts entity k in
# slot k, so its output — and the action — depend on the order.
#
# **Exercise 1.** Write `permute_category(obs, category, perm)` that returns
# a copy of the observation dict with the entities of one category (and
# their mask) reordered by `perm` for every robot.

# %%
def permute_category(obs, category, perm):
    """obs: dict of arrays with the agent axis first; obs[category] (A, K, d),
    obs[category + '_mask'] (A, K). Returns a new dict with entities reordered by perm (K,)."""
    # BEGIN SOLUTION
    out = dict(obs)
    out[category] = obs[category][:, perm]
    out[category + "_mask"] = obs[category + "_mask"][:, perm]
    # END SOLUTION
    return out


# %%
def check_permutation(fn):
    what = "exercise 1 (permute_category): "
    env = sim.make("navigation", n_robots=3, n_goals=4, terrain="open",
                   **{k: v for k, v in gee_policy.spec["extra"]["env_options"].items()
                      if k not in ("n_robots", "n_goals", "terrain")})
    obs = env.reset(seed=5)
    perm = np.array([2, 0, 3, 1])
    # the structure, on a copy whose last goal is padding (so the mask is not all True)
    padded = {k: v.copy() for k, v in obs.items()}
    padded["goals"][:, 3] = 0.0
    padded["goals_mask"][:, 3] = False
    before = {k: v.copy() for k, v in padded.items()}
    pobs = fn(padded, "goals", perm)
    check(what + "returns a new dict", pobs is not padded)
    check(what + "the keys of obs", sorted(pobs) == sorted(before), f"got {sorted(pobs)}")
    check(what + "obs['goals'] reordered by perm for every robot",
          np.array_equal(pobs["goals"], before["goals"][:, perm]))
    check(what + "obs['goals_mask'] reordered with its entities",
          np.array_equal(pobs["goals_mask"], before["goals_mask"][:, perm]),
          f"got {pobs['goals_mask'][0].tolist()}, expected {before['goals_mask'][0, perm].tolist()}")
    check(what + "the other categories untouched", all(np.array_equal(pobs[k], before[k])
                                                    for k in before if not k.startswith("goals")))
    check(what + "the input obs must not be modified",
          all(np.array_equal(padded[k], before[k]) for k in before))
    # what the policies make of it, on the real observation
    pobs = fn(obs, "goals", perm)
    a, b = gee_policy.act(obs), gee_policy.act(pobs)
    c, d = cat_policy.act(obs), cat_policy.act(pobs)
    print("GEE    action change under a goal permutation:", np.abs(a - b).max())
    print("concat action change under a goal permutation:", np.abs(c - d).max())
    # Mathematically the GEE's action cannot change. Numerically it can, in the
    # last bits: OpenBLAS computes a row of a small matmul with a different
    # kernel depending on where the row sits among the rows (gee/network.py,
    # "Permutation invariance and bit-exactness"), and these float32 policies
    # see 3 robots x 4 goals = 12 rows. A rounding-sized change is allowed;
    # the concatenation policy's change is orders of magnitude larger.
    check("the GEE policy must be order invariant up to float32 rounding", np.abs(a - b).max() <= 1e-5,
          f"max change {np.abs(a - b).max():.3g}")
    check("the concatenation policy should notice the order", np.abs(c - d).max() > 1e-6)
    print("permute_category: correct")


check_permutation(permute_category)

# %% [markdown]
# ## 4. Success rate with an honest interval
#
# With $n$ episodes and $s$ successes, $\hat p = s/n$ and the Wilson score
# interval at $z = 1.96$ is
#
# $$ \frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}} \pm
#    \frac{z}{1 + \frac{z^2}{n}} \sqrt{\frac{\hat p (1-\hat p)}{n} + \frac{z^2}{4n^2}} $$
#
# clipped to [0, 1]. Unlike $\hat p \pm z\sqrt{\hat p(1-\hat p)/n}$ it never
# collapses to zero width at 0 % or 100 %.
#
# **Exercise 2.** Implement it.

# %%
def wilson(successes, n, z=1.96):
    """(low, high) of the Wilson score interval."""
    # BEGIN SOLUTION
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    low, high = max(0.0, centre - half), min(1.0, centre + half)
    # END SOLUTION
    return low, high


def check_wilson(fn):
    for s, n in ((0, 10), (10, 10), (193, 200), (50, 100), (1, 3)):
        got, want = fn(s, n), wilson_interval(s, n)
        check(f"exercise 2 (wilson): (low, high) of wilson({s}, {n}) vs multientity.evaluation.wilson_interval",
              np.shape(got) == (2,) and np.allclose(got, want, rtol=0, atol=1e-12),
              f"got {got}, expected {want}")
    print("wilson: correct")


check_wilson(wilson)

# %% [markdown]
# Now both policies and the scripted greedy baseline on the same seeded
# cross-corridor episodes (4 robots in one corner, goals in the other three
# corners). A handful of episodes gives wide intervals — which is the point
# of computing them; the report uses 200.

# %%
episodes = 2 if CI else 20
for agent in (str(GEE_CKPT), str(CAT_CKPT), "greedy"):
    env, ag, label = make_agent(agent, dict(n_robots=4, n_goals=3, terrain="cross_corridor", record=False))
    s = summarize(run_episodes(env, ag, episodes, seed=1000))
    lo, hi = wilson(s["successes"], s["episodes"])
    print(f"{label:28s} success {s['successes']}/{s['episodes']}  95 % CI [{lo:.2f}, {hi:.2f}]  "
          f"goals reached {s['goals_reached_fraction']:.0%}")
