"""The world's side of a deployment (the protocol: ``multientity/deploy.py``).

The launching process starts the hub and one process per robot
(:func:`start_processes`, targets in ``multientity/deploy_robot.py``), runs
the episode (:class:`World`: the physics, every robot's sensors, the actions
it receives, the record) and stops everyone (:func:`stop_processes`).
"""

from __future__ import annotations

import os
import time
from multiprocessing.connection import wait as mp_wait

import numpy as np

from multientity.deploy_robot import hub_main, robot_main
from sim.navigation import state_dim

REC_KEYS = ("pos", "yaw", "actions", "live", "action_tick", "nb_seen", "tick_wall")
MSG_KEYS = ("robot", "tick", "wall", "rtt_ms", "hub_ms", "policy_ms", "nb_age_max_ms", "left_out", "nb")


class DeployError(RuntimeError):
    """A deployment that cannot go on (a robot or the hub failed to start, a robot raised)."""


# ============================================================================
# Starting and stopping the processes
# ============================================================================

def start_processes(ctx, n_robots, checkpoint, mode, rates, timeout_s, env, startup_s, idle_s):
    """Start the hub and the robots; return (hub_proc, hub_conn, procs, conns, address) once all are ready."""
    hub_conn, child = ctx.Pipe()
    hub_proc = ctx.Process(target=hub_main, args=(child, state_dim(env.H), timeout_s),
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
            p = ctx.Process(target=robot_main, name=f"deploy-robot-{i}", daemon=True,
                            args=(i, address, os.fspath(checkpoint), child, mode, rates[i], timeout_s,
                                  env.H, env.comm_radius, idle_s))
            p.start()
            child.close()
            procs.append(p)
            conns.append(parent)
        _wait_ready(procs, conns, startup_s)
    except BaseException:
        stop_processes(hub_proc, hub_conn, procs, conns)
        raise
    return hub_proc, hub_conn, procs, conns, address


def _wait_ready(procs, conns, startup_s):
    """Wait until every robot has sent "ready"; DeployError if one fails, exits or is too slow."""
    waiting, deadline = set(range(len(procs))), time.monotonic() + startup_s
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


def stop_processes(hub_proc, hub_conn, procs, conns, wait_s=5.0):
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


# ============================================================================
# The episode
# ============================================================================

class World:
    """One deployed episode as the world process runs it.

    env : the reset :class:`sim.navigation.NavigationEnv`, obs its first observation.
    procs, conns : the robot processes and the world's end of their pipes, by robot id.
    kill : {robot_id: t_s} SIGKILL that robot once the episode reaches t_s.
    act_timeout_s : drop a robot this late (sync) or silent this long (free).
    say : progress printer (one string per line).

    The loop's state is explicit here: ``live`` (ids still acting), ``actions``
    (A, 2) m (what each body gets, held between actions; zero once dropped),
    ``action_tick`` (A,) and ``nb_now`` (A, A) bool (tick and neighbour set
    behind each robot's current action), ``dropped`` / ``killed`` (id ->
    when), ``sent_at`` (tick -> monotonic s it was sent), ``rec`` (one row per
    tick) and ``msgs`` (one row per "act" message).
    """

    def __init__(self, env, obs, mode, procs, conns, kill, act_timeout_s, say):
        self.env, self.obs, self.mode = env, obs, mode
        self.procs, self.conns, self.kill = procs, conns, kill
        self.act_timeout_s, self.say = act_timeout_s, say
        A = env.n_agents
        self.live = set(range(A))
        self.dropped, self.killed = {}, {}
        self.actions = np.zeros((A, 2))
        self.action_tick = np.full(A, -1)
        self.nb_now = np.zeros((A, A), dtype=bool)
        self.rec = {k: [] for k in REC_KEYS}
        self.rec["pos"].append(env.world.robot_pos.copy())
        self.rec["yaw"].append(env.world.robot_yaw.copy())
        self.msgs = {k: [] for k in MSG_KEYS}
        self.sent_at = {}
        self.t0 = time.monotonic()
        self.overruns, self.info, self.tick = 0, {}, 0
        self.last_heard, self.t_tick = {}, None       # free mode: id -> monotonic s; next tick's time

    def run(self):
        """Play the episode to its end; returns the wall time it took (s)."""
        next_report = max(1, self.env.max_steps // 10)
        self.send_obs()
        self.last_heard = {i: time.monotonic() for i in self.live}
        self.t_tick = time.monotonic()
        done = False
        while not done:
            if self.mode == "sync":
                self.wait_sync()
            else:
                self.wait_free()
            done = self.step()
            if self.tick % next_report == 0 or done:
                self.report()
            if not done:
                self.send_obs()
        return time.monotonic() - self.t0

    # ---- talking to the robots ----------------------------------------------

    def drop(self, i, reason):
        """Robot i no longer acts: hold its body where it stops, tell its process to stop."""
        if i in self.live:
            self.live.discard(i)
            self.actions[i] = 0.0                     # hold the body where it stops
            self.dropped[i] = {"tick": self.tick, "time_s": self.tick * self.env.dt,
                               "wall_s": time.monotonic() - self.t0, "reason": reason}
            try:
                self.conns[i].send(("stop",))
            except OSError:
                pass

    def send_obs(self):
        """Send this tick's observation to every live robot, then kill those due."""
        obs, tick, dt = self.obs, self.tick, self.env.dt
        stamp = time.time()
        states = self.env.robot_states()
        self.sent_at[tick] = time.monotonic()
        for i in sorted(self.live):
            try:
                self.conns[i].send(("obs", tick, stamp, obs["local"][i], obs["goals"][i],
                                    obs["goals_mask"][i], states[i]))
            except OSError:
                self.drop(i, "pipe closed")
        for i, t_kill in self.kill.items():
            if i not in self.killed and tick * dt >= t_kill - 1e-9:
                self.procs[i].kill()                  # SIGKILL: no goodbye to the hub
                self.killed[i] = {"tick": tick, "time_s": tick * dt, "wall_s": time.monotonic() - self.t0}

    def receive(self, i):
        """Handle one message of robot i; returns the tick of an action, else None."""
        try:
            msg = self.conns[i].recv()
        except (EOFError, OSError):
            self.drop(i, "pipe closed")
            return None
        if msg[0] == "error":
            raise DeployError(f"robot {i} raised:\n{msg[2]}")
        _, _, k, a, ids, ages, hub_ms, pol_ms, left_out = msg
        now = time.monotonic()
        row = np.zeros(self.env.n_agents, dtype=bool)
        row[list(ids)] = True
        for key, value in (("robot", i), ("tick", k), ("wall", now - self.t0),
                           ("rtt_ms", 1e3 * (now - self.sent_at[k])), ("hub_ms", hub_ms),
                           ("policy_ms", pol_ms), ("left_out", left_out),
                           ("nb_age_max_ms", 1e3 * max(ages) if ages else np.nan), ("nb", row)):
            self.msgs[key].append(value)
        if i in self.live:
            self.actions[i], self.action_tick[i], self.nb_now[i] = a, k, row
        return k

    def wait_events(self, pending, timeout):
        """Wait up to timeout (s) for the pending robots; returns (anything ready, [(id, tick or None)])."""
        conns, procs = self.conns, self.procs
        objs = [conns[i] for i in pending] + [procs[i].sentinel for i in pending]
        if not objs:                                  # nobody left: just let the clock run
            time.sleep(max(timeout, 0.0))
            return False, []
        ready = mp_wait(objs, timeout=max(timeout, 0.0))
        got = []
        for i in list(pending):
            if conns[i] in ready:
                got.append((i, self.receive(i)))
            elif procs[i].sentinel in ready and not conns[i].poll():
                procs[i].join(0.5)
                self.drop(i, f"process exited (code {procs[i].exitcode})")
        return bool(ready), got

    def wait_sync(self):
        """Sync mode: wait until every live robot's action for this tick is in (or drop it)."""
        pending, deadline = set(self.live), time.monotonic() + self.act_timeout_s
        while pending:
            any_ready, got = self.wait_events(pending, deadline - time.monotonic())
            for i, k in got:
                if k == self.tick:
                    pending.discard(i)
            pending &= self.live
            if not any_ready:
                for i in sorted(pending):
                    self.drop(i, f"no action within {self.act_timeout_s:g} s")
                pending.clear()

    def wait_free(self):
        """Free mode: take actions until the next 0.1 s of wall clock; drop robots silent too long."""
        dt = self.env.dt
        self.t_tick += dt
        while True:
            left = self.t_tick - time.monotonic()
            if left <= 0:
                break
            _, got = self.wait_events(set(self.live), left)
            for i, _k in got:
                self.last_heard[i] = time.monotonic()
        for i in sorted(self.live):
            if time.monotonic() - self.last_heard[i] > self.act_timeout_s:
                self.drop(i, f"silent for {self.act_timeout_s:g} s")
        if time.monotonic() - self.t_tick > dt:
            self.overruns += 1

    # ---- the physics and the record -------------------------------------------

    def step(self):
        """Record the actions of this tick, step the env with them; returns True when the episode ended."""
        rec, env = self.rec, self.env
        lv = np.zeros(env.n_agents, dtype=bool)
        lv[list(self.live)] = True
        rec["live"].append(lv)
        rec["actions"].append(self.actions.copy())
        rec["action_tick"].append(np.where(lv, self.action_tick, -1))
        rec["nb_seen"].append(self.nb_now & lv[:, None])
        self.obs, _, term, trunc, self.info = env.step(self.actions)
        rec["pos"].append(env.world.robot_pos.copy())
        rec["yaw"].append(env.world.robot_yaw.copy())
        self.tick += 1
        rec["tick_wall"].append(time.monotonic() - self.t0)
        return bool(term[0] or trunc[0])

    def report(self):
        env, tick = self.env, self.tick
        el = time.monotonic() - self.t0
        self.say(f"  [{self.mode}] t {tick * env.dt:5.1f}/{env.time_limit_s:g} s  live robots "
                 f"{sorted(self.live)}  goals {int(env.reached.sum())}/{env.n_goals}  "
                 f"ETA {el / tick * (env.max_steps - tick):.0f} s")

    def arrays(self):
        """The record as npz-ready arrays (see ``deploy()``)."""
        A = self.env.n_agents
        arrays = {k: np.asarray(v) for k, v in self.rec.items()}
        for k, v in self.msgs.items():
            if k == "nb":
                arrays["msg_nb"] = np.stack(v) if v else np.zeros((0, A), dtype=bool)
            else:
                dtype = np.int64 if k in ("robot", "tick", "left_out") else np.float64
                arrays[f"msg_{k}"] = np.asarray(v, dtype=dtype)
        n_msgs = len(self.msgs["robot"])
        assert all(len(arrays[f"msg_{k}"]) == n_msgs for k in self.msgs)
        return arrays

    def summary(self, arrays, wall, settings):
        """The JSON-ready summary of the episode: ``settings`` plus outcome, drops and latencies."""
        env, info, msgs = self.env, self.info, self.msgs
        action_ages = [t - k for t, row in enumerate(arrays["action_tick"]) for k in row if k >= 0]
        return dict(
            settings, ticks=self.tick, wall_s=wall, success=bool(info.get("success", False)),
            completion_time_s=None if not info.get("success") else float(env.completion_time_s),
            goals_reached=int(env.reached.sum()), n_goals_total=int(env.n_goals),
            dropped={str(k): v for k, v in self.dropped.items()},
            killed={str(k): v for k, v in self.killed.items()},
            world_overruns=self.overruns, sync_states_left_out=int(sum(msgs["left_out"])),
            vanished_from_neighbour_sets=vanish_delays(arrays, self.dropped, self.killed),
            latency={"obs_to_action_round_trip": percentiles(msgs["rtt_ms"]),
                     "robot_hub_calls": percentiles(msgs["hub_ms"]),
                     "robot_policy": percentiles(msgs["policy_ms"]),
                     "neighbour_state_age_max": percentiles(msgs["nb_age_max_ms"]),
                     "applied_action_age_ticks": percentiles(action_ages, unit="ticks")})


def percentiles(values, unit="ms"):
    """{n, p50, p95, max, mean, unit} of the finite values; None if there are none."""
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return None
    p50, p95 = np.percentile(a, [50, 95])
    return {"n": int(a.size), "p50": float(p50), "p95": float(p95), "max": float(a.max()),
            "mean": float(a.mean()), "unit": unit}


def vanish_delays(arrays, dropped, killed):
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
