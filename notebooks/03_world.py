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
# # 03 — The world: robots, walls, the local map and the navigation task
#
# The paper trains its policies on wheeled-legged robots in a GPU simulator.
# This project replaces that with a small 2D `pymunk` world (`sim/world.py`,
# one file to read top to bottom). In this notebook you
# 1. meet the *kinematic robot abstraction*: a 0.8 m x 0.5 m, 50 kg box whose
#    body-frame velocity command is bounded and tracked with finite force,
# 2. write the **body-frame transform** every observation uses (exercise),
# 3. look at what the 4.35 m x 2.85 m local map sees,
# 4. read the observation dict of the navigation (MRMG) task,
# 5. watch the scripted greedy baseline — the heuristic the paper argues
#    against — as an animation.

# %%
import os
import tempfile

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt
import numpy as np

import sim
from sim.baseline import GreedyBaseline, run_episode
from sim.render import draw
from sim.world import CMD_HIGH, World, world_to_body

CI = os.environ.get("MULTIENTITY_CI") == "1"
OUT = tempfile.mkdtemp(prefix="multientity_nb03_") if CI else os.path.join("runs", "nb03")
os.makedirs(OUT, exist_ok=True)
print("figures and GIFs go to", OUT)


def check(name, got, want, atol=1e-12):
    """Raise AssertionError naming `name` unless `got` has the shape of `want`
    and matches it within atol."""
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float),
                               rtol=0, atol=atol, err_msg=name)

# %% [markdown]
# ## 1. The robot abstraction
#
# A command $u = (v_x, v_y, \omega)$ is given in the **body frame** (x forward,
# y left) and clipped to $|v_x| \le 2$ m/s, $|v_y| \le 1$ m/s,
# $|\omega| \le 1.5$ rad/s. A kinematic *control body* moves with the
# command; a PivotJoint and a GearJoint with finite `max_force` (600 N,
# 60 N m) and `max_bias = 0` drag the robot after it. So the robot
# accelerates at most ~12 m/s², pushes boxes with finite force, and a wall
# simply stops it.

# %%
w = World(bounds=(-10, -10, 10, 10))
w.add_robot(0.0, 0.0, 0.3)
w.finalize()
print("asked for (5, -3, 4), got", w.set_velocity_commands(np.array([[5.0, -3.0, 4.0]]))[0])
speeds = []
for _ in range(40):                       # 0.8 s of 0.02 s physics steps
    w.step(1)
    vb = world_to_body(w.robot_vel, w.robot_yaw)[0]
    speeds.append([vb[0], vb[1], w.robot_omega[0]])
speeds = np.array(speeds)
print("body-frame velocity after 0.8 s:", speeds[-1].round(4), " bounds:", CMD_HIGH)
if not np.all(np.abs(speeds) <= CMD_HIGH + 1e-3):
    raise AssertionError(f"the robot exceeded its velocity bounds {CMD_HIGH}: {np.abs(speeds).max(axis=0)}")

# %% [markdown]
# ## 2. Exercise — the body frame
#
# Every entity a robot observes (neighbours, goals, the local map points) is
# expressed in its body frame. A robot at yaw $\theta$ has the rotation
# $R(\theta) = \begin{pmatrix}\cos\theta & -\sin\theta\\ \sin\theta & \cos\theta\end{pmatrix}$
# mapping body to world vectors, so a world vector is seen as
# $v_b = R(\theta)^\top v_w$:
# $x_b = \cos\theta\, x + \sin\theta\, y$, $\;y_b = -\sin\theta\, x + \cos\theta\, y$.
#
# Implement `to_body(vec_w, yaw)` for arrays `vec_w (..., 2)` and `yaw (...)`.

# %%
def to_body(vec_w, yaw):
    """World-frame vectors (..., 2) -> body frame of a robot with yaw (...) rad."""
    # BEGIN SOLUTION
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * vec_w[..., 0] + s * vec_w[..., 1],
                     -s * vec_w[..., 0] + c * vec_w[..., 1]], axis=-1)
    # END SOLUTION


# Check 1: against the library, on random vectors and headings (and one batch axis more).
rng = np.random.default_rng(0)
v, th = rng.normal(size=(100, 2)), rng.uniform(-np.pi, np.pi, 100)
check("exercise (to_body): body-frame vectors vs sim.world.world_to_body", to_body(v, th), world_to_body(v, th))
check("exercise (to_body): a (4, 25, 2) batch vs sim.world.world_to_body",
      to_body(v.reshape(4, 25, 2), th.reshape(4, 25)), world_to_body(v, th).reshape(4, 25, 2))
# Check 2: a neighbour 3 m north of a robot facing north is straight ahead (+x) ...
env = sim.make("navigation", n_robots=2, n_goals=1, seed=0)
obs = env.reset_to([[0.0, 0.0], [0.0, 3.0]], [np.pi / 2, 0.0], [[-5.0, 0.0]])
rel = to_body(env.world.robot_pos[1] - env.world.robot_pos[0], env.world.robot_yaw[0])
check("exercise (to_body): a neighbour 3 m north of a robot facing north is 3 m ahead (+x)",
      rel, [3.0, 0.0], atol=1e-6)
check("exercise (to_body): the same neighbour vs obs['neighbors']", obs["neighbors"][0, 0, :2], rel, atol=1e-6)
# ... and a goal 5 m west of it is on its left (+y).
check("observation: a goal 5 m west of a robot facing north is 5 m to its left (+y)",
      obs["goals"][0, 0, :2], [0.0, 5.0], atol=1e-6)
print("body-frame transform: correct")

# %% [markdown]
# ## 3. What the local map sees
#
# The paper's robots observe a 4.35 m x 2.85 m height scan around themselves.
# Here it is a grid of points in the body frame (29 x 19 at 0.15 m;
# by default every other point, 15 x 10 at 0.30 m, to keep the observation
# small for a NumPy learner — `local_map="full"` gives all 551) reading a
# 0.05 m raster of the walls made once per episode. Red points are walls.

# %%
env_map = sim.make("navigation", n_robots=1, n_goals=1, local_map="full", seed=0)
obs = env_map.reset_to([[0.0, 0.0]], [0.5], [[10.0, 0.0]],
                       walls=[(1.0, -3.0, 1.4, 1.0), (-2.0, 1.2, 0.5, 1.5)])
m = obs["local"][0, 6:].reshape(29, 19)
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
draw(env_map.world, axes[0], show_map=0, stride=1)
axes[0].set_xlim(-3, 3)
axes[0].set_ylim(-3, 3)
axes[0].set_title("world frame: robot, walls, map points")
axes[1].imshow(m.T, origin="lower", extent=(-2.175, 2.175, -1.425, 1.425), cmap="Greys")
axes[1].set_xlabel("x forward (m)")
axes[1].set_ylabel("y left (m)")
axes[1].set_title("the same map in the body frame")
fig.savefig(os.path.join(OUT, "local_map.png"), dpi=80)
plt.close(fig)
print(f"{int(m.sum())} of {m.size} map points see a wall")

# %% [markdown]
# ## 4. The observation dict
#
# One dict per step, agent axis first (docs/architecture.md, "The observation dict"). `local` holds own body
# velocity and yaw rate, the current short goal, the fraction of time left
# and the map; each entity category has its rows and a mask. A reached goal
# stays an entity with its reached flag set (the paper's reach mask).

# %%
env = sim.make("navigation", n_robots=3, n_goals=4, terrain="obstacles", seed=1)
obs = env.reset()
for k, a in obs.items():
    print(f"{k:15s} {str(a.shape):14s} {a.dtype}")
print("local_dim", env.local_dim, "entity_dims", env.entity_dims, "action_dim", env.action_dim)
print("goal features of robot 0 (dx, dy, dist, ux, uy, reached):\n", obs["goals"][0].round(2))

# %% [markdown]
# ## 5. The scripted baseline
#
# Greedy nearest-unreached-goal assignment (privileged: it reads the true
# state), steering straight at the goal through the same position controller
# a policy uses. It is fast on open ground and stuck behind the first wall;
# `planner="grid"` adds shortest paths on the true map. The full evaluation
# is `multientity baseline --terrain cross_corridor --episodes 100`.

# %%
n_eval = 3 if CI else 20
for terrain, planner in [("open", "straight"), ("cross_corridor", "straight"), ("cross_corridor", "grid")]:
    env = sim.make("navigation", n_robots=4, n_goals=3, terrain=terrain, record=False)
    agent = GreedyBaseline(env, planner=planner)
    res = [run_episode(env, agent, seed=k) for k in range(n_eval)]
    ok = [r["completion_time_s"] for r in res if r["success"]]
    print(f"{terrain:15s} {planner:8s} success {np.mean([r['success'] for r in res]):.0%} "
          f"over {n_eval} episodes, mean completion {np.mean(ok) if ok else float('nan'):.1f} s")

env = sim.make("navigation", n_robots=4, n_goals=3, terrain="cross_corridor", time_limit_s=8.0 if CI else 45.0)
agent = GreedyBaseline(env, planner="grid")
info = run_episode(env, agent, seed=0)
gif = env.render(path=os.path.join(OUT, "baseline_cross_corridor.gif"))
print("success:", info["success"], " goals reached:", info["goals_reached"], "  GIF:", gif)
