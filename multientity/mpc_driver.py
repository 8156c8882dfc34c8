"""Controllers for the pymunk centroid task (:mod:`sim.centroid`) and one episode runner for all of them.

Glue between :mod:`sim` and :mod:`mpc`, so it lives here at the edge: ``sim`` and ``mpc`` import
nothing of each other.

Every controller has ``act(obs) -> (A, 3)`` body-frame velocity commands
(vx m/s, vy m/s, yaw_rate rad/s) and ``reset()``. They all go through
``env.step``: the same pymunk bodies, the same force-limited control-body
tracking, the same 10 Hz decision rate (5 physics steps of 0.02 s) -- so
:func:`run_episode` with an RL policy, :class:`CentroidPController` or
:class:`MPCController` gives logs and metrics that compare side by side.

MPC in the 10 Hz loop (:class:`MPCController`). :class:`mpc.CentroidMPC`
plans with the paper's ``dt = 1/30`` s and ``N = 30`` (a 1 s horizon) and
returns accelerations for the first 1/30 s step. The env decides every 0.1 s,
so the MPC is solved once per decision, from the measured states (world
frame: position, yaw, the pymunk body's velocity and yaw rate), and its plan
is turned into the command held for the next 0.1 s = ``K = 3`` plan steps:

- ``command="mean"`` (default): the constant body-frame command that, held
  for the control period ``T = K dt``, moves the robot by the plan's
  displacement ``d = p_K - p_0`` and turns it by ``dyaw = yaw_K - yaw_0``:
  yaw rate ``dyaw / T`` and ``v_b = R(yaw_0 + dyaw/2)^T d / (T sinc(dyaw/2))``
  (a constant body-frame velocity at a constant yaw rate drives an arc whose
  chord is along the mid-period heading). With perfect tracking the robot is
  then where the plan puts it at the next decision.
- ``command="next"``: the plan's body-frame velocity at step 1
  (``info["v_body_next"]``), held for the whole period.
- ``command="end"``: the plan's body-frame velocity at step K (0.1 s ahead).

Each is clipped to the command bounds (the plan already satisfies them: the
MPC's body-velocity constraints). When the MPC's own check rejects its plan
(``info["fallback"]``: constraint violation or a failed solve) the command is
"stop" (zeros), the same safe action as the MPC's fallback. The MPC's model
assumes it can change velocity within one 1/30 s step; the pymunk robot's
tracking is force-limited (600 N on 50 kg: 12 m/s^2), the model mismatch the
closed loop has to absorb: a robot cannot stop within the plan's first
step, and the command is held for 0.1 s. With the paper's ``rho = 0.8`` the
pairs that the plan brings to exactly 1.6 m overshoot in pymunk (seeded R=2,
seed 1: 1.45-1.57 m depending on ``command``, see the report in
``benchmarks/bench_sim.py --mpc``). So the controller plans with
``rho + rho_margin``, ``rho_margin`` = 0.1 m by default (1.8 m apart); with it
the measured minimum stays >= 1.6 m. ``rho_margin=0`` is the paper's problem
as written.

The MPC reads the true world state (privileged, like a centralized planner
that receives every robot's state through the hub); the P-controller and an
RL policy use only the observation.

    from multientity.mpc_driver import MPCController, run_mpc_episode
    env = sim.make("centroid", n_robots=2, seed=0, settle_hold_s=1.0)
    log = run_mpc_episode(env, MPCController(env), seed=0)
    log["success"], log["settling_time_s"], log["solve_ms"].mean()
"""

from __future__ import annotations

import time

import numpy as np

from mpc import CentroidMPC, MPCConfig, body_velocity
from sim.centroid import pair_sq_distances
from sim.world import CMD_HIGH, CMD_LOW

COMMANDS = ("mean", "next", "end")
DEFAULT_RHO_MARGIN = 0.1          # m added to the MPC's rho when the controller builds it


def arc_command(p0, yaw0, p1, yaw1, T):
    """Constant body-frame command ``(vx, vy, yaw_rate)`` (R, 3) that, held for ``T`` s,
    takes robots from ``p0`` (R, 2) m, ``yaw0`` (R,) rad to ``p1``, ``yaw1`` (world frame).

    A constant body-frame velocity at a constant yaw rate ``w = dyaw / T``
    drives an arc whose chord points along the mid-period heading
    ``yaw0 + dyaw/2`` and has length ``|v| T sinc(dyaw/2)``; inverting gives
    ``v_b = R(yaw0 + dyaw/2)^T (p1 - p0) / (T sinc(dyaw/2))``.
    """
    d = np.asarray(p1, float) - np.asarray(p0, float)
    dyaw = np.asarray(yaw1, float) - np.asarray(yaw0, float)
    chord = np.sinc(dyaw / (2 * np.pi))                      # sin(dyaw/2) / (dyaw/2), 1 at 0
    th = np.asarray(yaw0, float) + dyaw / 2
    c, s = np.cos(th), np.sin(th)
    return np.column_stack([(c * d[:, 0] + s * d[:, 1]) / (T * chord),
                            (-s * d[:, 0] + c * d[:, 1]) / (T * chord), dyaw / T])


class CentroidPController:
    """Scripted sanity controller: every robot moves with the centroid error (P-control).

    Each robot commands the same *world* velocity ``v = kp (goal - centroid)``
    (read from its own observation: ``obs["local"][:, 3:5]`` is that vector in
    its body frame), capped in norm at ``v_max`` (m/s, <= 1 so every robot's
    body-frame command fits ``|vx| <= 2, |vy| <= 1`` whatever its heading),
    yaw rate 0. All robots then translate together: the formation, and so
    every pairwise distance, is kept (up to tracking transients), and the
    centroid converges to the goal. Decentralized: it uses only ``obs``.
    """

    def __init__(self, kp=1.0, v_max=1.0):
        if not float(kp) > 0:
            raise ValueError(f"kp must be > 0 (1/s), got {kp!r}")
        if not 0 < float(v_max) <= 1.0:
            raise ValueError(f"v_max must be in (0, 1] m/s, got {v_max!r}")
        self.kp, self.v_max = float(kp), float(v_max)

    def reset(self):
        pass

    def act(self, obs, deterministic=True):
        """obs of :class:`sim.centroid.CentroidEnv` -> (A, 3) body-frame commands."""
        e = np.asarray(obs["local"])[:, 3:5]                         # goal - centroid, body frame (m)
        v = self.kp * e
        n = np.hypot(v[:, 0], v[:, 1])
        v = v * np.minimum(1.0, self.v_max / np.maximum(n, 1e-12))[:, None]
        return np.concatenate([v, np.zeros((len(v), 1))], 1)


class MPCController:
    """:class:`mpc.CentroidMPC` driving the pymunk robots of ``env`` (see the module docstring).

    ``ctrl``: a CentroidMPC for ``env.n_agents`` robots, or None to build one
    per episode from ``mpc_options``, keyword options of CentroidMPC (fields of
    :class:`mpc.MPCConfig`, or ``config=MPCConfig(...)``; the paper's parameters
    by default), with ``rho`` raised by ``rho_margin`` m.
    ``command`` in :data:`COMMANDS`. After each :meth:`act`: ``last_info`` (the
    MPC's info dict) and ``last_solve_ms``.
    """

    def __init__(self, env, ctrl=None, command="mean", rho_margin=None, **mpc_options):
        if command not in COMMANDS:
            raise ValueError(f"command must be one of {COMMANDS}, got {command!r}")
        if ctrl is not None and (mpc_options or rho_margin is not None):
            raise ValueError("give either ctrl or mpc_options/rho_margin, not both")
        rho_margin = DEFAULT_RHO_MARGIN if rho_margin is None else rho_margin
        if not float(rho_margin) >= 0:
            raise ValueError(f"rho_margin must be >= 0 m, got {rho_margin!r}")
        self.env, self.ctrl, self.command = env, ctrl, command
        self.rho_margin, self.mpc_options = float(rho_margin), dict(mpc_options)
        self._own = ctrl is None
        self.last_info, self.last_solve_ms = None, float("nan")

    def _controller(self):
        R = self.env.n_agents
        if self.ctrl is None or (self._own and self.ctrl.R != R):
            opts = dict(self.mpc_options)
            base = opts["config"].rho if opts.get("config") is not None else MPCConfig.rho
            opts["rho"] = opts.get("rho", base) + self.rho_margin
            self.ctrl = CentroidMPC(R, **opts)
        if self.ctrl.R != R:
            raise ValueError(f"ctrl is a CentroidMPC for {self.ctrl.R} robots, the env has {R}")
        K = int(round(self.env.dt / self.ctrl.dt))
        if K < 1 or K > self.ctrl.N or abs(K * self.ctrl.dt - self.env.dt) > 1e-9:
            raise ValueError(f"the env's control period {self.env.dt} s must be a whole number K <= N="
                             f"{self.ctrl.N} of MPC steps dt={self.ctrl.dt} s")
        return self.ctrl, K

    def reset(self):
        """Forget the warm start (new episode); call after env.reset()."""
        if self.ctrl is not None and self.ctrl.R == self.env.n_agents:
            self.ctrl.reset()

    @staticmethod
    def states(world):
        """MPC states (R, 6) [x, y, yaw, vx, vy, yaw_rate], world frame, from a :class:`sim.world.World`."""
        return np.column_stack([world.robot_pos, world.robot_yaw, world.robot_vel, world.robot_omega])

    def act(self, obs=None, deterministic=True):
        """Solve the MPC at the env's current state -> (A, 3) body-frame commands (``obs`` unused)."""
        ctrl, K = self._controller()
        w = self.env.world
        x0 = self.states(w)
        _, info = ctrl.solve(x0, self.env.goal)
        self.last_info, self.last_solve_ms = info, float(info["solve_ms"])
        if info["fallback"]:
            return np.zeros((len(x0), 3))
        xp = info["x_plan"]                                          # (N+1, R, 6) world frame
        if self.command == "next":
            cmd = info["v_body_next"].copy()
        elif self.command == "end":
            cmd = body_velocity(xp[K])
        else:
            cmd = arc_command(xp[0, :, :2], x0[:, 2], xp[K, :, :2], x0[:, 2] + (xp[K, :, 2] - xp[0, :, 2]),
                              K * ctrl.dt)
        return np.clip(cmd, CMD_LOW, CMD_HIGH)


def run_episode(controller, env, seed=None, reset=True, max_steps=None, progress=False):
    """Run one episode of ``env`` (a :class:`sim.centroid.CentroidEnv`) with ``controller``.

    ``controller.act(obs) -> (A, 3)``; an RL policy (``rl.load_policy``), a
    :class:`CentroidPController` or an :class:`MPCController`. ``reset=False``
    continues from the env's current state (after ``reset_to``). Returns a dict:
    per-decision logs over t = 0..T (T decisions, 0.1 s apart)
    ``centroid_error`` (T+1,) m, ``min_distance`` (T+1,) m (pairs at the decision
    instants), ``step_min_distance`` (T,) m (over each decision's physics steps),
    ``positions`` (T+1, R, 2) m and ``body_velocity`` (T+1, R, 3) measured
    (m/s, rad/s, body frame), ``commands`` (T, R, 3) as sent (after the env's
    clipping), ``act_ms`` (T,) wall time of ``act``, ``solve_ms`` (T,) the
    controller's own solver time when it reports one (MPC) else ``act_ms``,
    ``status`` (list of T str, MPC only), ``reward`` (T,); and the episode's
    metrics (:meth:`CentroidEnv.episode_metrics`: success, tracking_error_m,
    settling_time_s, centroid_travel_m, min_distance_m, collisions, ...).
    """
    obs = env.reset(seed=seed) if reset else env._obs()
    if hasattr(controller, "reset"):
        controller.reset()
    limit = env.max_steps if max_steps is None else int(max_steps)

    def snapshot():
        w = env.world
        c, s = np.cos(w.robot_yaw), np.sin(w.robot_yaw)
        v = w.robot_vel
        bv = np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], w.robot_omega])
        md = float(np.sqrt(pair_sq_distances(w.robot_pos).min())) if env.n_agents > 1 else np.inf
        return w.robot_pos.copy(), bv, md
    p, bv, md = snapshot()
    log = {"positions": [p], "body_velocity": [bv], "min_distance": [md], "commands": [], "act_ms": [],
           "solve_ms": [], "status": [], "reward": [], "step_min_distance": []}
    t_start = time.perf_counter()
    while not env.done and env.steps < limit:
        t0 = time.perf_counter()
        a = np.asarray(controller.act(obs), dtype=np.float64)
        dt_ms = 1e3 * (time.perf_counter() - t0)
        obs, r, te, tr, info = env.step(a)
        log["commands"].append(np.clip(a, env.action_low, env.action_high))
        log["act_ms"].append(dt_ms)
        log["solve_ms"].append(getattr(controller, "last_solve_ms", dt_ms))
        mi = getattr(controller, "last_info", None)
        if mi is not None:
            log["status"].append(mi["status"] + (" (fallback: stop)" if mi.get("fallback") else ""))
        log["reward"].append(float(r[0]))
        log["step_min_distance"].append(info["step_min_distance_m"])
        p, bv, md = snapshot()
        log["positions"].append(p)
        log["body_velocity"].append(bv)
        log["min_distance"].append(md)
        if progress and env.steps % 20 == 0:
            el = time.perf_counter() - t_start
            eta = el / env.steps * (limit - env.steps)
            print(f"  t {env.steps * env.dt:5.1f} s  centroid error {info['centroid_error_m']:.3f} m  "
                  f"solve {log['solve_ms'][-1]:.1f} ms  ETA <= {eta:.0f} s", flush=True)
    out = {k: (v if k == "status" else np.array(v)) for k, v in log.items()}
    out["centroid_error"] = np.array(env.errors)
    out.update(env.episode_metrics())
    return out


def run_mpc_episode(env, ctrl=None, seed=None, reset=True, max_steps=None, progress=False, **options):
    """One episode driven by the MPC: ``ctrl`` an :class:`MPCController` (or a ``mpc.CentroidMPC``,
    wrapped; or None: a new controller from ``options``). Returns :func:`run_episode`'s dict."""
    if not isinstance(ctrl, MPCController):
        ctrl = MPCController(env, ctrl, **options)
    elif options:
        raise ValueError(f"options {sorted(options)} only apply when ctrl is not an MPCController")
    return run_episode(ctrl, env, seed=seed, reset=reset, max_steps=max_steps, progress=progress)
