"""Decentralized deployment of a navigation policy over the hub (docs/architecture.md, "Deployment").

One episode of the navigation task, run the way real robots would run it:

* the **hub** (``comms/hub.py``) in its own process: the latest shared state
  of every robot id;
* the **world** in the launching process (``deploy()``,
  ``multientity/deploy_world.py``): it owns the physics
  (a :class:`sim.navigation.NavigationEnv`), plays every robot's onboard
  sensors and state estimator, and applies the actions it receives;
* **one process per robot** (``multientity/deploy_robot.py``): it loads the
  shipped policy, publishes its own state to the hub, fetches the others'
  states, builds its neighbour entities from them and acts on its own
  observation only.

All processes use the ``multiprocessing`` "spawn" context (gRPC does not
survive ``fork``), talk over loopback only, and stop by themselves: a robot
exits on ``stop``, when its pipe to the world closes, or after ``idle_s``
without a message; the hub exits on ``stop`` or when its pipe closes.
``deploy()`` sends ``stop``, joins with a bounded wait and kills what is
left, in a ``finally`` block.

World <-> robot: one duplex ``multiprocessing.Pipe`` per robot (pickled tuples).

    world -> robot   ("obs", tick, stamp, local (L,), goals (G, 6), goals_mask (G,), state (S,))
                     ("stop",)
    robot -> world   ("ready", id)  after loading the policy and joining the hub
                     ("act", id, tick, action (2,), neighbour ids, ages (s), hub_ms, policy_ms,
                      left_out = sync mode: neighbours still stale at the wait's deadline)
                     ("error", id, traceback text)

``local`` and ``goals`` are the robot's rows of the env observation (its own
sensors: velocity, short goal, time left, local map; the goals it sees);
``state`` is its shared state vector (:func:`sim.navigation.robot_states`:
world-frame position, yaw, velocity, position history, current short goal)
and ``stamp`` the world's clock (``time.time()``, s) when it was measured --
the same value for every robot of one tick. The robot publishes ``state``
with that stamp, and rebuilds the env's ``neighbors`` rows from its own state
and the fetched ones with the env's own function
(:func:`sim.navigation.neighbor_features`), neighbours in robot-id order
(= the env's index order). Robot ids are the env's robot indices.

Synchronous mode (``mode="sync"``): the world sends tick ``t`` to every live
robot and steps only when all their actions for ``t`` are in. A robot waits
until every neighbour on the hub has published a state with this tick's
stamp; a neighbour whose entry is older is waited for until it updates or
expires (hub time-out), so a dead robot drops out at the next tick. The
robots thus see exactly the neighbour states the env would have computed, and
the episode equals :func:`run_in_process` bit for bit (each robot evaluates
the policy on its own observation, a batch of one: a batched matmul over all
robots can differ from per-row products by an ulp, so the in-process
reference also acts robot by robot).

Free-running mode (``mode="free"``): the world steps every ``0.1 s`` of wall
clock with the latest action of each robot (holding the last one; zero --
"stay" -- before the first), then sends the new observation. Each robot runs
its own loop at its own rate (``rates_hz``), acting on the newest
observation it has and whatever neighbour states the hub has (entries of
every age up to the time-out). The result reports the latencies observed:
observation-to-action round trip, hub calls, policy time, neighbour state age
and how many ticks old each applied action was.

A robot that vanishes (process died, or no action for ``act_timeout_s``) is
dropped by the world; **the world keeps its body where it stopped**: from
then on its action is ``(0, 0)`` (target = its current position), so the
position controller halts it and it stays in the scene as an obstacle (it can
still touch a goal it stands on). Its hub entry expires after the hub's
time-out and it disappears from the others' neighbour sets, which the GEE
handles by construction (fewer rows in the neighbour mask).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time

import numpy as np

import sim
from gee.checkpoint import atomic_path, write_json_atomic
from multientity.deploy_robot import robot_observation
from multientity.deploy_world import DeployError, World, start_processes, stop_processes
from rl import load_policy
from sim.navigation import TERRAINS

__all__ = ["DeployError", "MODES", "deploy", "load_navigation_policy", "robot_observation",
           "run_in_process", "save_outputs"]
MODES = ("sync", "free")
DECISION_HZ = 10.0                      # the navigation task decides every 0.1 s


# ============================================================================
# Policy and environment
# ============================================================================

def load_navigation_policy(checkpoint, n_robots, n_goals, terrain="open", time_limit_s=None,
                           difficulty=0.5, record=True):
    """The shipped policy and an env built to its observation layout.

    checkpoint : path of a navigation policy (``rl.load_policy`` file).
    n_robots, n_goals : counts of this episode (1-10).
    time_limit_s : episode length (s); None keeps the policy's (default 45 s).
    Returns ``(env, policy)``; ValueError naming the argument on bad input.
    """
    for name, v in (("n_robots", n_robots), ("n_goals", n_goals)):
        if not isinstance(v, (int, np.integer)) or not 1 <= v <= 10:
            raise ValueError(f"{name}: expected an int in [1, 10], got {v!r}")
    if terrain not in TERRAINS:
        raise ValueError(f"terrain: expected one of {TERRAINS}, got {terrain!r}")
    if time_limit_s is not None and not (math.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s: expected a positive number of seconds, got {time_limit_s!r}")
    path = os.fspath(checkpoint)
    if not os.path.isfile(path):
        raise ValueError(f"checkpoint: no such file {path!r} (train one with "
                         "`multientity train navigation`, or pass --checkpoint)")
    policy = load_policy(path)
    extra = policy.spec.get("extra", {})
    if extra.get("task") != "navigation":
        raise ValueError(f"checkpoint: {path} is a policy for task {extra.get('task')!r}, not navigation")
    opts = dict(extra.get("env_options", {}))
    if opts.get("entity_order", "index") != "index":     # the robots order neighbours by id (deploy_robot.py)
        raise ValueError(f"checkpoint: {path} was trained with entity_order={opts['entity_order']!r}; deploy "
                         "orders neighbours by robot id only (a GEE policy does not depend on the order)")
    opts.update(n_robots=int(n_robots), n_goals=int(n_goals), terrain=terrain,
                difficulty=float(difficulty), record=bool(record))
    if time_limit_s is not None:
        opts["time_limit_s"] = float(time_limit_s)
    env = sim.make("navigation", **opts)
    have = policy.spec.get("obs_layout")
    want = (env.local_dim, dict(env.entity_dims), env.action_dim)
    if have is not None and (have["local_dim"], dict(have["entity_dims"]), have["action_dim"]) != want:
        raise ValueError(f"checkpoint: {path} was trained on observation layout {have}, this "
                         f"environment gives local_dim, entity_dims, action_dim = {want}")
    return env, policy


# ============================================================================
# The in-process reference
# ============================================================================

def run_in_process(checkpoint, n_robots, n_goals, terrain="open", seed=0, time_limit_s=None,
                   difficulty=0.5, max_ticks=None):
    """The same seeded episode in one process: each robot acts on its own env observation row.

    Returns ``{"pos": (T+1, A, 2) m, "yaw": (T+1, A) rad, "actions": (T, A, 2) m,
    "success", "completion_time_s", "goals_reached", "ticks"}``.
    """
    env, policy = load_navigation_policy(checkpoint, n_robots, n_goals, terrain, time_limit_s,
                                         difficulty, record=False)
    obs = env.reset(seed=seed)
    pos, yaw, acts = [env.world.robot_pos.copy()], [env.world.robot_yaw.copy()], []
    info, A = {}, env.n_agents
    for _ in range(env.max_steps if max_ticks is None else int(max_ticks)):
        a = np.concatenate([policy.act({k: v[i:i + 1] for k, v in obs.items()}, deterministic=True)
                            for i in range(A)])
        obs, _, term, trunc, info = env.step(a)
        acts.append(a)
        pos.append(env.world.robot_pos.copy())
        yaw.append(env.world.robot_yaw.copy())
        if term[0] or trunc[0]:
            break
    return {"pos": np.stack(pos), "yaw": np.stack(yaw), "actions": np.stack(acts).reshape(-1, A, 2),
            "success": bool(info.get("success", False)), "completion_time_s": env.completion_time_s,
            "goals_reached": int(env.reached.sum()), "ticks": len(acts)}


# ============================================================================
# The decentralized episode
# ============================================================================

def deploy(checkpoint, n_robots, n_goals, terrain="open", seed=0, mode="sync", time_limit_s=None,
           timeout_s=1.0, rates_hz=None, kill=None, difficulty=0.5, progress=True, record=True,
           act_timeout_s=None, startup_s=120.0, idle_s=None):
    """Run one decentralized episode: hub + world (this process) + one process per robot.

    checkpoint : navigation policy file; n_robots, n_goals, terrain, seed, difficulty,
        time_limit_s : the episode (``env.reset(seed=seed)``).
    mode : "sync" (world steps when every live robot's action for the tick is in) or
        "free" (world steps at 10 Hz wall clock with the latest actions).
    timeout_s : hub time-out (s): a robot silent for this long leaves the others' neighbour sets.
    rates_hz : free mode, each robot's loop rate (Hz): a number or one per robot (default 10).
    kill : {robot_id: t_s} SIGKILL that robot's process once the episode reaches t_s
        (s of episode time, right after the world has sent it that tick): a demonstration
        of a robot vanishing mid-episode.
    act_timeout_s : drop a robot whose action is this late (sync) or that has been
        silent this long (free); default ``2 * timeout_s + 2``.
    idle_s : a robot process stops by itself after this long without a message
        (default ``max(10, 4 * act_timeout_s)``).

    Returns a dict: ``env`` (for rendering), ``arrays`` (npz-ready: pos (T+1, A, 2) m,
    yaw (T+1, A) rad, actions (T, A, 2) m, live (T, A), action_tick (T, A) int,
    nb_seen (T, A, A) bool = robot i's neighbour set behind the action applied at
    tick t, per-message logs msg_*), and ``summary`` (JSON-ready).
    """
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout_s: expected a positive number of seconds, got {timeout_s!r}")
    env, _ = load_navigation_policy(checkpoint, n_robots, n_goals, terrain, time_limit_s, difficulty,
                                    record=record)
    A = int(n_robots)
    rates = [DECISION_HZ] * A if rates_hz is None else (
        [float(rates_hz)] * A if np.isscalar(rates_hz) else [float(r) for r in rates_hz])
    if len(rates) != A or not all(math.isfinite(r) and 0 < r <= 1000 for r in rates):
        raise ValueError(f"rates_hz: expected one rate in (0, 1000] Hz or {A} of them, got {rates_hz!r}")
    if mode == "free" and min(rates) * timeout_s < 2:
        raise ValueError(f"rates_hz: a robot must publish at least twice per hub time-out "
                         f"({timeout_s:g} s), got {min(rates):g} Hz")
    kill = dict(kill or {})
    for rid, t in kill.items():
        if not (isinstance(rid, (int, np.integer)) and 0 <= rid < A) or not t >= 0:
            raise ValueError(f"kill: expected {{robot_id in [0, {A - 1}]: time >= 0 s}}, got {kill!r}")
    act_timeout_s = 2 * timeout_s + 2.0 if act_timeout_s is None else float(act_timeout_s)
    idle_s = max(10.0, 4 * act_timeout_s) if idle_s is None else float(idle_s)
    say = (lambda s: print(s, flush=True)) if progress is True else (progress or (lambda s: None))

    obs = env.reset(seed=seed)
    ctx = mp.get_context("spawn")
    t_launch = time.monotonic()
    hub_proc, hub_conn, procs, conns, address = start_processes(
        ctx, A, checkpoint, mode, rates, timeout_s, env, startup_s, idle_s)
    say(f"deploy [{mode}]: hub at {address}, {A} robot processes ready after "
        f"{time.monotonic() - t_launch:.1f} s; episode of at most {env.max_steps} decisions "
        f"({env.time_limit_s:g} s)")
    try:
        settings = dict(checkpoint=os.fspath(checkpoint), n_robots=A, n_goals=int(n_goals),
                        terrain=terrain, seed=int(seed), mode=mode, timeout_s=float(timeout_s),
                        act_timeout_s=act_timeout_s, rates_hz=rates, hub=address,
                        time_limit_s=env.time_limit_s,
                        kill={str(k): float(v) for k, v in kill.items()})
        world = World(env, obs, mode, procs, conns, kill, act_timeout_s, say)
        wall = world.run()
        arrays = world.arrays()
        return {"env": env, "arrays": arrays, "summary": world.summary(arrays, wall, settings)}
    finally:
        stop_processes(hub_proc, hub_conn, procs, conns)


# ============================================================================
# Outputs
# ============================================================================

def save_outputs(result, out_dir, gif=True):
    """Write trajectory.npz, trajectory.json (summary + trajectory), summary.json and (if gif)
    episode.gif into out_dir atomically.

    Returns the list of paths written.
    """
    out = os.fspath(out_dir)
    os.makedirs(out, exist_ok=True)
    npz = os.path.join(out, "trajectory.npz")
    with atomic_path(npz, suffix=".npz") as tmp:       # np.savez keeps a name ending in .npz
        np.savez_compressed(tmp, **result["arrays"])
    paths = [npz]
    a = result["arrays"]
    doc = dict(result["summary"], trajectory={
        "pos_m": a["pos"].tolist(), "yaw_rad": a["yaw"].tolist(), "actions_m": a["actions"].tolist(),
        "live": a["live"].tolist()})
    for name, content, indent in (("trajectory.json", doc, None), ("summary.json", result["summary"], 1)):
        js = os.path.join(out, name)
        write_json_atomic(js, content, indent=indent)
        paths.append(js)
    if gif:
        paths.append(result["env"].render(path=os.path.join(out, "episode.gif")))
    return paths
