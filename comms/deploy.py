"""Decentralized deployment of a navigation policy over the hub (docs/architecture.md, "Deployment").

One episode of the navigation task, run the way real robots would run it:

* the **hub** (``comms/hub.py``) in its own process: the latest shared state
  of every robot id;
* the **world** in the launching process (``deploy()``): it owns the physics
  (a :class:`sim.navigation.NavigationEnv`), plays every robot's onboard
  sensors and state estimator, and applies the actions it receives;
* **one process per robot**: it loads the shipped policy, publishes its own
  state to the hub, fetches the others' states, builds its neighbour entities
  from them and acts on its own observation only.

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
import traceback
from multiprocessing.connection import wait as mp_wait

import numpy as np

MODES = ("sync", "free")
DECISION_HZ = 10.0                      # the navigation task decides every 0.1 s


class DeployError(RuntimeError):
    """A deployment that cannot go on (a robot or the hub failed to start, a robot raised)."""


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
    import sim
    from rl import load_policy
    from sim.navigation import TERRAINS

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


def robot_observation(local, goals, goals_mask, own_state, neighbour_states, history_steps,
                      comm_radius=None):
    """One robot's policy input (a batch of one) from what it has on board.

    local (L,), goals (G, 6), goals_mask (G,): its rows of the env observation;
    own_state (S,) and neighbour_states (K, S): shared state vectors (world
    frame, :func:`sim.navigation.robot_states`), neighbours in robot-id order.
    Returns the obs dict of ``policy.act``: local (1, L), neighbors (1, K, 8 + 2H),
    neighbors_mask (1, K), goals (1, G, 6), goals_mask (1, G).
    """
    from sim.navigation import neighbor_features, state_dim

    S = state_dim(history_steps)
    own = np.asarray(own_state, dtype=np.float64).reshape(1, S)
    others = np.asarray(neighbour_states, dtype=np.float64).reshape(1, -1, S)
    nb, mask = neighbor_features(own, others, history_steps, comm_radius)
    return {"local": np.asarray(local, dtype=np.float64)[None], "neighbors": nb, "neighbors_mask": mask,
            "goals": np.asarray(goals, dtype=np.float64)[None],
            "goals_mask": np.asarray(goals_mask, dtype=bool)[None]}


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
# The hub process and the robot processes
# ============================================================================

def _hub_main(conn, state_dim, timeout_s):
    """Hub process: serve on a free loopback port, report it, stop on 'stop' or a closed pipe."""
    from comms.hub import HubServer
    server = None
    try:
        server = HubServer("127.0.0.1:0", state_dim=state_dim, timeout_s=timeout_s).start()
        conn.send(("port", server.port))
        while True:
            if conn.poll(0.5) and conn.recv() == ("stop",):
                break
    except (EOFError, BrokenPipeError):
        pass                                          # the launching process is gone
    finally:
        if server is not None:
            server.stop()
        conn.close()


def _robot_main(robot_id, address, checkpoint, conn, mode, rate_hz, timeout_s, history_steps,
                comm_radius, idle_s):
    """Robot process: policy + hub client; acts on the observations the world sends."""
    hub = None
    try:
        from comms.hub import HubClient
        from rl import load_policy
        from sim.navigation import state_dim
        policy = load_policy(checkpoint)
        hub = HubClient(address, robot_id=robot_id, deadline_s=max(1.0, timeout_s))
        # Stamp 0 = "no state yet": the others wait for this robot's first real state.
        last = (np.zeros(state_dim(history_steps)), 0.0)
        hub.publish(last[0], stamp=last[1])
        conn.send(("ready", robot_id))
        loop = _robot_sync_loop if mode == "sync" else _robot_free_loop
        loop(robot_id, hub, policy, conn, last, rate_hz, timeout_s, history_steps, comm_radius, idle_s)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass                                          # the world is gone: stop
    except Exception:                                 # report, then stop
        try:
            conn.send(("error", robot_id, traceback.format_exc()))
        except OSError:
            pass
    finally:
        if hub is not None:
            hub.close()                               # leave the hub at once
        conn.close()


def _publish(hub, state, stamp):
    """Publish, tolerating a hub that does not answer (the robot then acts alone, see comms/hub.py)."""
    from comms.hub import HubUnavailable
    try:
        hub.publish(state, stamp=stamp)
    except HubUnavailable:
        pass


def _act(robot_id, policy, msg, others, history_steps, comm_radius, t_start, left_out=0):
    """Policy step on one observation message and the chosen neighbour states -> "act" reply."""
    _, tick, stamp, local, goals, goals_mask, state = msg
    ids = sorted(others)
    nb = np.stack([others[i].state for i in ids]) if ids else np.zeros((0, len(state)))
    t_hub = time.perf_counter()
    obs = robot_observation(local, goals, goals_mask, state, nb, history_steps, comm_radius)
    action = policy.act(obs, deterministic=True)[0]
    t_end = time.perf_counter()
    ages = [stamp - others[i].stamp for i in ids]
    return ("act", robot_id, tick, action, ids, ages, 1e3 * (t_hub - t_start), 1e3 * (t_end - t_hub),
            left_out)


def _robot_sync_loop(robot_id, hub, policy, conn, last, rate_hz, timeout_s, history_steps,
                     comm_radius, idle_s):
    from comms.hub import HubUnavailable
    quiet = 0.0
    while True:
        if not conn.poll(timeout_s / 4):
            quiet += timeout_s / 4
            if quiet > idle_s:
                return
            _publish(hub, *last)                      # heartbeat: same state and stamp, entry stays live
            continue
        quiet, msg = 0.0, conn.recv()
        if msg[0] == "stop":
            return
        t0 = time.perf_counter()
        stamp, state = msg[2], msg[6]
        _publish(hub, state, stamp)
        last = (state, stamp)
        # Wait until every neighbour on the hub has published this tick (or expired).
        deadline = time.monotonic() + timeout_s + 0.5
        others, fetched, published = {}, {}, time.monotonic()
        while True:
            if time.monotonic() - published > timeout_s / 4:
                _publish(hub, state, stamp)           # keep our own entry live while we wait
                published = time.monotonic()
            try:
                fetched = hub.fetch_states()
                others = {i: s for i, s in fetched.items() if s.stamp == stamp}
                if len(others) == len(fetched):
                    break
            except HubUnavailable:
                pass
            if time.monotonic() > deadline:           # stale or unreachable: act on what is current
                break
            time.sleep(0.002)
        conn.send(_act(robot_id, policy, msg, others, history_steps, comm_radius, t0,
                       left_out=len(fetched) - len(others)))


def _robot_free_loop(robot_id, hub, policy, conn, last, rate_hz, timeout_s, history_steps,
                     comm_radius, idle_s):
    from comms.hub import HubUnavailable
    period, newest = 1.0 / rate_hz, None
    heard = time.monotonic()
    next_t = heard
    while True:
        while conn.poll(0):                           # keep only the newest observation
            msg = conn.recv()
            if msg[0] == "stop":
                return
            newest, heard = msg, time.monotonic()
        if time.monotonic() - heard > idle_s:
            return
        if newest is None:
            if conn.poll(timeout_s / 4):
                continue
            _publish(hub, *last)                      # heartbeat until the first observation
            continue
        t0 = time.perf_counter()
        try:
            hub.publish(newest[6], stamp=newest[2])
            others = {i: s for i, s in hub.fetch_states().items() if s.stamp > 0}
        except HubUnavailable:
            others = {}                               # hub down: act alone
        conn.send(_act(robot_id, policy, newest, others, history_steps, comm_radius, t0))
        next_t += period
        delay = next_t - time.monotonic()
        if delay < -period:                           # far behind: restart the robot's clock
            next_t, delay = time.monotonic(), 0.0
        if delay > 0:
            time.sleep(delay)                         # own rate: messages wait in the pipe


# ============================================================================
# The world (launching process)
# ============================================================================

def _start_processes(ctx, n_robots, checkpoint, mode, rates, timeout_s, env, startup_s, idle_s):
    """Start the hub and the robots; return (hub_proc, hub_conn, procs, conns, address) once all are ready."""
    from sim.navigation import state_dim
    hub_conn, child = ctx.Pipe()
    hub_proc = ctx.Process(target=_hub_main, args=(child, state_dim(env.H), timeout_s),
                           name="deploy-hub", daemon=True)
    hub_proc.start()
    child.close()
    procs, conns = [], []
    try:
        if not hub_conn.poll(startup_s):
            raise DeployError(f"the hub process did not report its port within {startup_s:g} s")
        try:
            _, port = hub_conn.recv()
        except EOFError:
            raise DeployError("the hub process failed to start (see its error above)") from None
        address = f"127.0.0.1:{port}"
        for i in range(n_robots):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_robot_main, name=f"deploy-robot-{i}", daemon=True,
                            args=(i, address, os.fspath(checkpoint), child, mode, rates[i], timeout_s,
                                  env.H, env.comm_radius, idle_s))
            p.start()
            child.close()
            procs.append(p)
            conns.append(parent)
        waiting, deadline = set(range(n_robots)), time.monotonic() + startup_s
        while waiting:
            left = deadline - time.monotonic()
            ready = mp_wait([conns[i] for i in waiting] + [procs[i].sentinel for i in waiting],
                            timeout=max(left, 0))
            if not ready:
                raise DeployError(f"robots {sorted(waiting)} were not ready within {startup_s:g} s")
            for i in list(waiting):
                if conns[i] in ready:
                    msg = conns[i].recv()
                    if msg[0] == "error":
                        raise DeployError(f"robot {i} failed to start:\n{msg[2]}")
                    waiting.discard(i)
                elif procs[i].sentinel in ready:
                    raise DeployError(f"robot {i} exited during start-up (exit code {procs[i].exitcode})")
    except BaseException:
        _stop_processes(hub_proc, hub_conn, procs, conns)
        raise
    return hub_proc, hub_conn, procs, conns, address


def _stop_processes(hub_proc, hub_conn, procs, conns, wait_s=5.0):
    """Ask everyone to stop, wait a bounded time, kill what is left."""
    for c in conns + [hub_conn]:
        try:
            c.send(("stop",))
        except (OSError, ValueError):
            pass
    deadline = time.monotonic() + wait_s
    for p in procs + [hub_proc]:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs + [hub_proc]:
        if p.is_alive():
            p.kill()
            p.join(2.0)
    for c in conns + [hub_conn]:
        c.close()


def _percentiles(values, unit="ms"):
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return None
    p50, p95 = np.percentile(a, [50, 95])
    return {"n": int(a.size), "p50": float(p50), "p95": float(p95), "max": float(a.max()),
            "mean": float(a.mean()), "unit": unit}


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
    hub_proc, hub_conn, procs, conns, address = _start_processes(
        ctx, A, checkpoint, mode, rates, timeout_s, env, startup_s, idle_s)
    say(f"deploy [{mode}]: hub at {address}, {A} robot processes ready after "
        f"{time.monotonic() - t_launch:.1f} s; episode of at most {env.max_steps} decisions "
        f"({env.time_limit_s:g} s)")
    try:
        return _world_loop(env, obs, mode, procs, conns, kill, act_timeout_s, timeout_s, rates, say,
                           dict(checkpoint=os.fspath(checkpoint), n_robots=A, n_goals=int(n_goals),
                                terrain=terrain, seed=int(seed), mode=mode, timeout_s=float(timeout_s),
                                act_timeout_s=act_timeout_s, rates_hz=rates, hub=address,
                                time_limit_s=env.time_limit_s,
                                kill={str(k): float(v) for k, v in kill.items()}))
    finally:
        _stop_processes(hub_proc, hub_conn, procs, conns)


def _world_loop(env, obs, mode, procs, conns, kill, act_timeout_s, timeout_s, rates, say, settings):
    A, dt, T = env.n_agents, env.dt, env.max_steps
    live = set(range(A))
    dropped, killed = {}, {}
    actions = np.zeros((A, 2))                        # the action each robot's body gets (held)
    action_tick = np.full(A, -1)
    nb_now = np.zeros((A, A), dtype=bool)
    rec = {k: [] for k in ("pos", "yaw", "actions", "live", "action_tick", "nb_seen", "tick_wall")}
    rec["pos"].append(env.world.robot_pos.copy())
    rec["yaw"].append(env.world.robot_yaw.copy())
    msgs = {k: [] for k in ("robot", "tick", "wall", "rtt_ms", "hub_ms", "policy_ms", "nb_age_max_ms",
                            "left_out", "nb")}
    sent_at = {}                                      # tick -> world monotonic time it was sent
    t0 = time.monotonic()
    overruns, info, done, tick = 0, {}, False, 0

    def drop(i, reason):
        if i in live:
            live.discard(i)
            actions[i] = 0.0                          # hold the body where it stops
            dropped[i] = {"tick": tick, "time_s": tick * dt, "wall_s": time.monotonic() - t0,
                          "reason": reason}
            try:
                conns[i].send(("stop",))
            except OSError:
                pass

    def send_obs():
        stamp = time.time()
        states = env.robot_states()
        sent_at[tick] = time.monotonic()
        for i in sorted(live):
            try:
                conns[i].send(("obs", tick, stamp, obs["local"][i], obs["goals"][i], obs["goals_mask"][i],
                               states[i]))
            except OSError:
                drop(i, "pipe closed")
        for i, t_kill in kill.items():
            if i not in killed and tick * dt >= t_kill - 1e-9:
                procs[i].kill()                       # SIGKILL: no goodbye to the hub
                killed[i] = {"tick": tick, "time_s": tick * dt, "wall_s": time.monotonic() - t0}

    def receive(i):
        """Handle one message of robot i; returns the tick of an action, else None."""
        try:
            msg = conns[i].recv()
        except (EOFError, OSError):
            drop(i, "pipe closed")
            return None
        if msg[0] == "error":
            raise DeployError(f"robot {i} raised:\n{msg[2]}")
        _, _, k, a, ids, ages, hub_ms, pol_ms, left_out = msg
        now = time.monotonic()
        msgs["robot"].append(i), msgs["tick"].append(k), msgs["wall"].append(now - t0)
        msgs["rtt_ms"].append(1e3 * (now - sent_at[k])), msgs["hub_ms"].append(hub_ms)
        msgs["policy_ms"].append(pol_ms), msgs["left_out"].append(left_out)
        msgs["nb_age_max_ms"].append(1e3 * max(ages) if ages else np.nan)
        row = np.zeros(A, dtype=bool)
        row[list(ids)] = True
        msgs["nb"].append(row)
        if i in live:
            actions[i], action_tick[i], nb_now[i] = a, k, row
        return k

    def wait_events(pending, timeout):
        objs = [conns[i] for i in pending] + [procs[i].sentinel for i in pending]
        if not objs:                                  # nobody left: just let the clock run
            time.sleep(max(timeout, 0.0))
            return False, []
        ready = mp_wait(objs, timeout=max(timeout, 0.0))
        got = []
        for i in list(pending):
            if conns[i] in ready:
                got.append((i, receive(i)))
            elif procs[i].sentinel in ready and not conns[i].poll():
                procs[i].join(0.5)
                drop(i, f"process exited (code {procs[i].exitcode})")
        return bool(ready), got

    next_report = max(1, T // 10)
    send_obs()
    last_heard = {i: time.monotonic() for i in live}
    t_tick = time.monotonic()
    while not done:
        if mode == "sync":
            pending, deadline = set(live), time.monotonic() + act_timeout_s
            while pending:
                any_ready, got = wait_events(pending, deadline - time.monotonic())
                for i, k in got:
                    if k == tick:
                        pending.discard(i)
                pending &= live
                if not any_ready:
                    for i in sorted(pending):
                        drop(i, f"no action within {act_timeout_s:g} s")
                    pending.clear()
        else:
            t_tick += dt
            while True:
                left = t_tick - time.monotonic()
                if left <= 0:
                    break
                _, got = wait_events(set(live), left)
                for i, _k in got:
                    last_heard[i] = time.monotonic()
            for i in sorted(live):
                if time.monotonic() - last_heard[i] > act_timeout_s:
                    drop(i, f"silent for {act_timeout_s:g} s")
            if time.monotonic() - t_tick > dt:
                overruns += 1
        lv = np.zeros(A, dtype=bool)
        lv[list(live)] = True
        rec["live"].append(lv), rec["actions"].append(actions.copy())
        rec["action_tick"].append(np.where(lv, action_tick, -1)), rec["nb_seen"].append(nb_now & lv[:, None])
        obs, _, term, trunc, info = env.step(actions)
        rec["pos"].append(env.world.robot_pos.copy()), rec["yaw"].append(env.world.robot_yaw.copy())
        tick += 1
        rec["tick_wall"].append(time.monotonic() - t0)
        done = bool(term[0] or trunc[0])
        if tick % next_report == 0 or done:
            el = time.monotonic() - t0
            say(f"  [{mode}] t {tick * dt:5.1f}/{env.time_limit_s:g} s  live robots {sorted(live)}  "
                f"goals {int(env.reached.sum())}/{env.n_goals}  ETA {el / tick * (T - tick):.0f} s")
        if not done:
            send_obs()
    wall = time.monotonic() - t0
    arrays = {k: np.asarray(v) for k, v in rec.items()}
    n_msgs = len(msgs["robot"])
    for k, v in msgs.items():
        if k == "nb":
            arrays["msg_nb"] = np.stack(v) if v else np.zeros((0, A), dtype=bool)
        else:
            arrays[f"msg_{k}"] = np.asarray(v, dtype=np.int64 if k in ("robot", "tick", "left_out") else np.float64)
    assert all(len(arrays[f"msg_{k}"]) == n_msgs for k in msgs)
    summary = dict(settings, ticks=tick, wall_s=wall, success=bool(info.get("success", False)),
                   completion_time_s=None if not info.get("success") else float(env.completion_time_s),
                   goals_reached=int(env.reached.sum()), n_goals_total=int(env.n_goals),
                   dropped={str(k): v for k, v in dropped.items()}, killed={str(k): v for k, v in killed.items()},
                   world_overruns=overruns, sync_states_left_out=int(sum(msgs["left_out"])),
                   vanished_from_neighbour_sets=_vanish_delays(arrays, dropped, killed),
                   latency={"obs_to_action_round_trip": _percentiles(msgs["rtt_ms"]),
                            "robot_hub_calls": _percentiles(msgs["hub_ms"]),
                            "robot_policy": _percentiles(msgs["policy_ms"]),
                            "neighbour_state_age_max": _percentiles(msgs["nb_age_max_ms"]),
                            "applied_action_age_ticks": _percentiles(
                                [t - k for t, row in enumerate(arrays["action_tick"]) for k in row if k >= 0],
                                unit="ticks")})
    return {"env": env, "arrays": arrays, "summary": summary}


def _vanish_delays(arrays, dropped, killed):
    """Per vanished robot d: for each other robot, the wall delay (s) from d's kill (or drop) to the
    first of that robot's actions after which d never appears in its neighbour set again."""
    out = {}
    rob, wall, nb = arrays["msg_robot"], arrays["msg_wall"], arrays["msg_nb"]
    for d in sorted(set(dropped) | set(killed)):
        t_gone = (killed.get(d) or dropped[d])["wall_s"]
        per = {}
        for j in sorted(set(rob.tolist()) - {d}):
            sel = (rob == j) & (wall >= t_gone)
            w, has = wall[sel], nb[sel, d]
            if w.size == 0:
                per[str(j)] = None
                continue
            still = np.nonzero(has)[0]
            k = 0 if still.size == 0 else still[-1] + 1
            per[str(j)] = None if k >= w.size else float(w[k] - t_gone)
        out[str(d)] = per
    return out


# ============================================================================
# Outputs
# ============================================================================

def save_outputs(result, out_dir, gif=True):
    """Write trajectory.npz, trajectory.json (summary + trajectory), summary.json and (if gif)
    episode.gif into out_dir atomically.

    Returns the list of paths written.
    """
    import json
    out = os.fspath(out_dir)
    os.makedirs(out, exist_ok=True)
    paths = []
    npz = os.path.join(out, "trajectory.npz")
    tmp = npz + ".tmp.npz"
    np.savez_compressed(tmp, **result["arrays"])
    os.replace(tmp, npz)
    paths.append(npz)
    a = result["arrays"]
    doc = dict(result["summary"], trajectory={
        "pos_m": a["pos"].tolist(), "yaw_rad": a["yaw"].tolist(), "actions_m": a["actions"].tolist(),
        "live": a["live"].tolist()})
    for name, content, indent in (("trajectory.json", doc, None), ("summary.json", result["summary"], 1)):
        js = os.path.join(out, name)
        with open(js + ".tmp", "w") as f:
            json.dump(content, f, indent=indent)
        os.replace(js + ".tmp", js)
        paths.append(js)
    if gif:
        paths.append(result["env"].render(path=os.path.join(out, "episode.gif")))
    return paths
