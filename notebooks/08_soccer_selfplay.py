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
# # 08 — Soccer, self-play and the neighbour-unaware ablation
#
# The paper's third task: two teams of up to three robots push a ball into
# the other team's goal. The learning team trains against *earlier versions
# of itself*; the paper's study then pits a team that observes its
# teammates and opponents against one that does not. In this notebook you
# 1. meet the soccer task (`sim/soccer.py`): field, opponents inside the
#    environment, world-frame state for scripted players,
# 2. derive why its reward needs no loophole-closing form (finishing beats
#    lingering) and implement the reward terms (exercise 1),
# 3. derive which opponent a self-play match draws and implement the
#    probabilities (exercise 2), checked against `rl.selfplay`,
# 4. train a few self-play iterations and watch the pool,
# 5. play the shipped aware policy against the scripted bot and read the
#    awareness study (`multientity reproduce soccer`).

# %%
import os
import pathlib
import tempfile

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

import multientity
import sim
from rl import PPOConfig, load_policy, train
from rl.selfplay import SelfPlayConfig, SelfPlayVecEnv
from sim.soccer_reward import DEFAULT_SCALES, NEIGHBOR_DISTANCE, reward_terms

CI = os.environ.get("MULTIENTITY_CI") == "1"
OUT = tempfile.mkdtemp(prefix="multientity_nb08_") if CI else os.path.join("runs", "nb08")
os.makedirs(OUT, exist_ok=True)
print("figures go to", OUT)
ROOT = pathlib.Path(multientity.__file__).resolve().parents[1]


def check(name, got, want, atol=1e-12, rtol=1e-10):
    """Raise AssertionError naming `name` unless `got` has the shape of `want` and matches it."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    if got.shape != want.shape:
        raise AssertionError(f"{name}: shape {got.shape}, expected {want.shape}")
    np.testing.assert_allclose(got, want, rtol=rtol, atol=atol, err_msg=name)

# %% [markdown]
# ## 1. The task
#
# An 18 m × 12 m walled field, a 1 m-radius goal disk near each end, the
# ball at the centre with a random kick-off velocity, both teams lined up in
# front of their own goals; which side the learning team defends is drawn
# per match. The opponents live *inside* the environment: they never take
# one of the learner's agent slots, and what moves them is the env's
# `opponent` — `"still"`, the scripted `"bot"`, a loaded policy, or any
# callable that receives the opponents' own observation. `world_state()`
# gives world-frame arrays for scripted players written outside the package.

# %%
env = sim.make("soccer", n_robots=3, n_opponents=3, opponent="bot", seed=0)
obs = env.reset(seed=0)
state = env.world_state()
print({k: np.round(v, 2).tolist() if hasattr(v, "shape") else v for k, v in state.items()})
print("observation:", {k: v.shape for k, v in obs.items()})
fig = env.render()
fig.savefig(os.path.join(OUT, "08_kick_off.png"), dpi=80)
plt.close(fig)

# %% [markdown]
# ## 2. The reward, and why finishing beats lingering
#
# Per decision (period $\mathrm{d}t = 0.1$ s) a team earns (scales in
# brackets, the paper's table)
#
# - termination [5]: $+1$ on a win, $-1$ on a loss, else 0 (not times
#   $\mathrm{d}t$) — zero-sum: the opponents' termination is minus ours;
# - ball velocity [1]: $\mathrm{d}t\; v_\text{ball}\cdot u$, $u$ the unit
#   vector from the ball to the goal the team attacks;
# - ball position [0.25]: $\mathrm{d}t\; e^{-d^2}$, $d$ the ball's distance
#   to that goal's centre;
# - neighbour [−1]: $\mathrm{d}t$ × the fraction of the team's robots with a
#   *teammate* closer than 1 m.
#
# **Lingering.** A team that parks the ball just outside the goal disk
# ($d = 1$ m) earns at most $0.25 \cdot 0.1 \cdot e^{-1} = 0.0092$ per
# decision (the velocity term is zero at rest). Forever, discounted at
# $\gamma = 0.99$, that is $0.0092 / (1-\gamma) = 0.92 < 5$, the win: scoring
# now beats lingering for any time left, so soccer needs none of the
# loophole-closing reward forms of navigation and packing.

# %%
wage = DEFAULT_SCALES["ball_position"] * 0.1 * np.exp(-1.0)
print(f"lingering wage {wage:.4f} per decision; discounted forever {wage / (1 - 0.99):.2f} "
      f"< termination {DEFAULT_SCALES['termination']}")
assert wage / (1 - 0.99) < DEFAULT_SCALES["termination"]

# %% [markdown]
# **Exercise 1.** Implement the four terms for one team: `robot_pos` (R, 2)
# m, `ball_pos`, `ball_vel`, `attack_goal` (2,), `outcome` +1 / −1 / 0, all
# world frame. Return a dict term → float, each already times its scale
# (`DEFAULT_SCALES`) and, for the dense terms, times `dt`.

# %%
def my_reward_terms(robot_pos, ball_pos, ball_vel, attack_goal, outcome, dt=0.1):
    # BEGIN SOLUTION
    robot_pos, ball_pos = np.asarray(robot_pos, float), np.asarray(ball_pos, float)
    to_goal = np.asarray(attack_goal, float) - ball_pos
    d = np.linalg.norm(to_goal)
    u = to_goal / max(d, 1e-9)
    gaps = np.linalg.norm(robot_pos[:, None, :] - robot_pos[None, :, :], axis=2)
    np.fill_diagonal(gaps, np.inf)
    too_close = (gaps.min(axis=1) < NEIGHBOR_DISTANCE) if len(robot_pos) > 1 else np.zeros(len(robot_pos), bool)
    return {"termination": DEFAULT_SCALES["termination"] * float(outcome),
            "ball_velocity": DEFAULT_SCALES["ball_velocity"] * dt * float(np.dot(ball_vel, u)),
            "ball_position": DEFAULT_SCALES["ball_position"] * dt * float(np.exp(-d * d)),
            "neighbor": DEFAULT_SCALES["neighbor"] * dt * float(too_close.mean())}
    # END SOLUTION


def check_reward_terms(fn):
    rng = np.random.default_rng(3)
    for k in range(50):
        R = 1 + k % 3
        pos = rng.uniform(-3, 3, (R, 2))
        if R > 1 and k % 2:
            pos[1] = pos[0] + rng.uniform(-0.5, 0.5, 2)               # a pair closer than 1 m
        args = (pos, rng.uniform(-8, 8, 2), rng.uniform(-3, 3, 2), np.array([8.0, 0.0]), [-1, 0, 1][k % 3])
        got, want = fn(*args), reward_terms(*args)
        if set(got) != set(want):
            raise AssertionError(f"exercise 1 (my_reward_terms): terms {sorted(got)}, expected {sorted(want)}")
        for term in want:
            check(f"exercise 1 (my_reward_terms): {term}, case {k}", got[term], want[term])
    print("my_reward_terms: correct")


check_reward_terms(my_reward_terms)

# %% [markdown]
# ## 3. Self-play: which opponent does a match draw?
#
# The paper says only that the opponents use "earlier policies". Here
# (`rl/selfplay.py`): a pool of at most $K_\max$ snapshots of the learner,
# starting with the initial policy; a snapshot joins when the learner's
# recent win rate against the pool reaches a threshold (after a minimum of
# iterations), the oldest leaving when the pool is full. Per match the
# opponent is the newest snapshot with probability $p$, else one drawn
# uniformly from the $K$ in the pool — the newest included. So
#
# $$P(\text{newest}) = p + \frac{1-p}{K}, \qquad P(\text{any other}) = \frac{1-p}{K}.$$
#
# With $p = \tfrac12$ and a full pool of 8, the newest plays 56 % of the
# matches and each older one 6 %: the learner mostly meets its current
# rival, and still the older styles it must not forget.
#
# **Exercise 2.** Return the (K,) probabilities, oldest first, newest last.

# %%
def draw_probabilities(K, p_latest):
    # BEGIN SOLUTION
    probs = np.full(K, (1.0 - p_latest) / K)
    probs[-1] += p_latest
    return probs
    # END SOLUTION


def check_draw_probabilities(fn):
    for K, p in ((1, 0.5), (4, 0.5), (8, 0.5), (3, 0.0), (5, 1.0)):
        got = np.asarray(fn(K, p), float)
        check(f"exercise 2 (draw_probabilities): K={K}, p={p} sums to 1", got.sum(), 1.0)
        want = np.r_[np.full(K - 1, (1 - p) / K), p + (1 - p) / K]
        check(f"exercise 2 (draw_probabilities): K={K}, p={p}", got, want)
    # and against the pool's own draws
    venv = sim.make_vec("soccer", n_envs=1, seed=0, record=False)
    pool = SelfPlayVecEnv(venv, SelfPlayConfig(p_latest=0.5, seed=1))
    from gee import ActorCritic
    ac = ActorCritic(pool.local_dim, pool.entity_dims, pool.action_dim, seed=0)
    pool.attach_learner(ac, None, pool.action_low, pool.action_high)
    for it in range(4):
        pool.snapshot(it)
    freq = np.bincount([pool.draw()["id"] for _ in range(20000)], minlength=4) / 20000
    check("exercise 2 (draw_probabilities) vs rl.selfplay's draws (20000)", fn(4, 0.5), freq, atol=0.015)
    print("draw_probabilities: correct; pool frequencies", np.round(freq, 3))


check_draw_probabilities(draw_probabilities)

# %% [markdown]
# ## 4. A few self-play iterations
#
# `multientity train soccer` wraps the batch in `SelfPlayVecEnv`; here the
# same with a small network and budget. The trainer calls the wrapper after
# every update (the snapshot rule) and checkpoints the pool with its RNG.
# Watch `pool_size` and the win rate against the pool.

# %%
iterations = 3 if CI else 60
venv = SelfPlayVecEnv(sim.make_vec("soccer", n_envs=4, seed=0, record=False, time_limit_s=10.0),
                      SelfPlayConfig(window=8, min_iterations=5, win_threshold=0.5))
cfg = PPOConfig(num_steps_per_env=32, num_learning_epochs=2, num_mini_batches=2)
summary = train(venv, os.path.join(OUT, "selfplay_run"), iterations, cfg,
                dict(encoder_hidden=(32,), encoder_out=8, policy_hidden=(32,), value_hidden=(32,)),
                seed=0, verbose=False)
print("pool after", iterations, "iterations:", [(e["id"], e["iteration"]) for e in venv.pool],
      "| matches vs the pool (win/draw/loss):", venv.totals)

# %% [markdown]
# ## 5. The shipped policies
#
# `checkpoints/soccer_gee.npz` was trained in three stages, observing
# teammates and opponents: against robots that stand still, then twice
# against the scripted bot with 64 matches per rollout;
# `checkpoints/soccer_unaware.npz` with the same commands, observing neither
# (the categories stay, empty). Neither uses self-play: no self-play recipe
# measured did better across seeds (docs/soccer.md, "Results of the shipped
# runs"). One match of the
# aware policy against the scripted bot, then the study's numbers from
# `reports/soccer/results.json` (regenerate with `multientity reproduce soccer`).

# %%
shipped = ROOT / "checkpoints" / "soccer_gee.npz"
if shipped.is_file():
    policy = load_policy(shipped)
    env = sim.make("soccer", n_robots=3, n_opponents=3, opponent="bot", seed=0,
                   time_limit_s=5.0 if CI else 45.0)
    obs = env.reset(seed=0)
    while not env.done:
        obs = env.step(policy.act(obs, deterministic=True))[0]
    print("aware policy vs the bot:", env.outcome, f"after {env.steps * env.dt:.1f} s")
else:
    print("no shipped soccer policy in", shipped.parent)
results = ROOT / "reports" / "soccer" / "results.json"
if results.is_file():
    import json
    both = json.loads(results.read_text())["aware_vs_unaware_both_roles"]
    print(f"aware vs unaware over {both['matches']} matches: {both['win_rate']:.1%} wins "
          f"(95 % {100 * both['win_ci95'][0]:.1f}-{100 * both['win_ci95'][1]:.1f} %; paper 86.4 %)")
