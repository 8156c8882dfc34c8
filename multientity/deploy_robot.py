"""The hub process and the robot processes of a deployment (the protocol: ``multientity/deploy.py``).

Each runs in a process of its own, started by the world
(``multientity/deploy_world.py``) with the "spawn" context, so the targets
:func:`hub_main` and :func:`robot_main` are module-level functions. A robot
loads the policy, joins the hub, and answers each observation message from
the world with an "act" message; it rebuilds its neighbour rows from the
fetched shared states with the environment's own function
(:func:`robot_observation`), so they equal the env's rows bit for bit.
"""

from __future__ import annotations

import time
import traceback

import numpy as np

from comms.hub import HubClient, HubServer, HubUnavailable
from rl import load_policy
from sim.navigation import neighbor_features, state_dim


def robot_observation(local, goals, goals_mask, own_state, neighbour_states, history_steps,
                      comm_radius=None):
    """One robot's policy input (a batch of one) from what it has on board.

    local (L,), goals (G, 6), goals_mask (G,): its rows of the env observation;
    own_state (S,) and neighbour_states (K, S): shared state vectors (world
    frame, :func:`sim.navigation.robot_states`), neighbours in robot-id order.
    Returns the obs dict of ``policy.act``: local (1, L), neighbors (1, K, 8 + 2H),
    neighbors_mask (1, K), goals (1, G, 6), goals_mask (1, G).
    """
    S = state_dim(history_steps)
    own = np.asarray(own_state, dtype=np.float64).reshape(1, S)
    others = np.asarray(neighbour_states, dtype=np.float64).reshape(1, -1, S)
    nb, mask = neighbor_features(own, others, history_steps, comm_radius)
    return {"local": np.asarray(local, dtype=np.float64)[None], "neighbors": nb, "neighbors_mask": mask,
            "goals": np.asarray(goals, dtype=np.float64)[None],
            "goals_mask": np.asarray(goals_mask, dtype=bool)[None]}


def hub_main(conn, dim, timeout_s):
    """Hub process: serve on a free loopback port, report it, stop on 'stop' or a closed pipe.

    dim : length of every state vector (:func:`sim.navigation.state_dim`).
    """
    server = None
    try:
        server = HubServer("127.0.0.1:0", state_dim=dim, timeout_s=timeout_s).start()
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


def robot_main(robot_id, address, checkpoint, conn, mode, rate_hz, timeout_s, history_steps,
               comm_radius, idle_s):
    """Robot process: policy + hub client; acts on the observations the world sends."""
    hub = None
    try:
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
    """Sync mode: act on every observation once each neighbour on the hub has this tick's stamp."""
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
    """Free mode: at rate_hz, act on the newest observation and whatever states the hub has."""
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
