"""Centralized centroid MPC (paper §IV-D, appendix Table "MPC Parameters").

R robots, each a planar body with state (world frame, SI units)

    x_i = [x, y, yaw, vx, vy, yaw_rate]    m, m, rad, m/s, m/s, rad/s

where the *velocities are world-frame* time derivatives of (x, y, yaw). The
input is the world-frame acceleration u_i = [ax, ay, yaw_acc]. Dynamics are
the paper's semi-implicit Euler step (A, B of §IV-D), per coordinate q:

    v_{k+1} = v_k + dt u_k,        q_{k+1} = q_k + dt v_{k+1}.

The OCP over k = 1..N (states) and k = 0..N-1 (inputs) is

    min  sum_k  ||c_k - c*||_{1,W_c} + ||cdot_k - cdot*||^2_{W_cdot}
               + sum_i ||x_ik - x*_i||^2_{W_x} + ||u_ik||^2_{W_u}
    s.t. ||p_ik - p_jk||^2 >= (2 rho)^2                  (all pairs i < j)
         |b_vx_ik| <= vx_max, |b_vy_ik| <= vy_max, |yaw_rate_ik| <= w_max,

with c_k the centroid of the positions, cdot* = 0, and the body-frame velocity
[b_vx, b_vy] = Rot(yaw)^T [vx, vy]. (The paper's sum starts at k = 0, whose
state is the measured one and cannot change; we shift the state terms to
k = 1..N so the last input also matters.) The reference state x*_i is
[measured x, y, yaw, 0, 0, 0] unless ``yaw_ref`` is given (positions carry
zero weight in W_x, so only the yaw reference and zero velocities matter).
The 1-norm is smoothed: |e| ~ sqrt(e^2 + eps^2) - eps, eps = ``l1_eps``.

This file is the controller: :meth:`CentroidMPC.solve`, one control step, and its steps in the
order it takes them. Every parameter and solver option is a field of :class:`MPCConfig`
(``mpc/config.py``); the model, its condensed form and the OCP's cost and constraint rows with
their derivatives are in ``mpc/condensed.py``.

How it is solved (see notebook 05 for the derivations):

* Condensed, inputs only. The decision variables are velocity increments
  d_k = dt u_k (m/s, well scaled), optionally held constant over blocks of
  steps ("input blocking", T maps block values to steps). Every position and
  velocity is affine in them:  v_k = v_0 + Mv d,  q_k = q_0 + k dt v_0 + Mp d,
  Mv[k-1, j] = 1 (j < k),  Mp[k-1, j] = dt (k - j) (j < k), times T.
* Analytic objective gradient; one stacked dense constraint Jacobian
  (squared-distance rows, body-velocity rows) for scipy SLSQP.
* Yaw handling, ``yaw_mode``:
  - "exact": yaw accelerations are decision variables and the body-frame rows
    keep their exact nonlinear form with the exact Jacobian (product rule:
    d b_vx = cos d vx + sin d vy + b_vy d yaw, d b_vy = -sin d vx + cos d vy
    - b_vx d yaw). This is the paper's problem.
  - "fixed" (fast, default): the yaw plan is solved first from the yaw terms
    alone (a small bounded linear least-squares problem in the yaw rates,
    |yaw_rate| <= w_max held), then frozen. The
    body-frame rows become linear in the x, y variables. The feasible set is a
    restriction of the paper's (the robots do not turn to travel faster), so
    every returned plan is feasible for the paper's OCP, possibly suboptimal.
* Near-pair filtering: a pair farther apart than ``pair_radius`` gets no
  collision rows. The default radius 2 rho + 2 N dt hypot(vx_max, vy_max) is
  *safe*: under the velocity bounds no such pair can meet within the horizon.
* Lazy rows: SLSQP first sees only the rows near-active at the warm start
  (slack < ``active_margin``) plus the velocity rows at step 1 and each block
  end; rows the solution violates are added and it re-solves (at most
  ``max_rounds`` SLSQP calls of at most ``maxiter`` iterations each). The
  final answer therefore satisfies *all* rows, as if all had been passed.
* Preconditioning: SLSQP restarts its BFGS matrix at the identity on every
  call; solving in w = L^T z with L L^T = the exact objective Hessian makes
  that identity correct, which cut warm solves from ~20 to ~3 iterations.
* Warm start from the previous plan shifted by one step; cold start "stop now"
  (first block of length 1): feasible whenever the measured state is.
* Every returned plan is checked here (all pairs, all steps, all bounds):
  ``info["max_violation"]`` (m or m/s, rad/s); status "constraint_violation"
  when it exceeds ``violation_tol`` (SLSQP may report success while violating);
  then, by default (``fallback="stop"``), u is the stop command u = -v/dt.
  ``info["status_message"]`` says in words what happened, e.g. why a plan
  from an SLSQP run stopped at its iteration cap (exit 9) is still returned.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import lsq_linear, minimize

from mpc.condensed import (INPUT_DIM, STATE_DIM, CondensedOCP, Problem, block_matrix, body_velocity,
                           pairwise_distances, prediction_matrices, step)
from mpc.config import MPCConfig, make_config

__all__ = ["CentroidMPC", "MPCConfig", "Problem", "INPUT_DIM", "STATE_DIM", "block_matrix", "body_velocity",
           "pairwise_distances", "prediction_matrices", "step"]


class CentroidMPC(CondensedOCP):
    """Centroid-tracking MPC for ``n_robots`` planar robots; :meth:`solve` is one control step.

    ``CentroidMPC(R)`` uses the defaults of :class:`MPCConfig` (the paper's parameters, fast solver
    settings), ``CentroidMPC(R, config)`` a config of yours; keyword options set single fields
    (``CentroidMPC(R, maxiter=50)``). ``paper_formulation=True`` uses :meth:`MPCConfig.paper`, the
    paper's OCP as written, and raises ValueError if an option it fixes is given another value.
    The config's fields are also attributes (``ctrl.rho``; ``ctrl.W_x`` etc.: arrays of this
    controller's own); the condensed maths (cost, rows, derivatives) is :class:`CondensedOCP`'s.
    """

    def __init__(self, n_robots: int = 4, config: MPCConfig | None = None, *, paper_formulation: bool = False,
                 **options):
        if int(n_robots) != n_robots or n_robots < 1:
            raise ValueError(f"n_robots must be a positive integer, got {n_robots!r}")
        self.config = c = make_config(config, paper_formulation, **options)
        super().__init__(n_robots, c)
        self.rho, self.yaw_mode, self.maxiter, self.ftol = c.rho, c.yaw_mode, c.maxiter, c.ftol
        self.violation_tol, self.active_margin, self.max_rounds = c.violation_tol, c.active_margin, c.max_rounds
        self.precondition, self.fallback, self.recover_speed = c.precondition, c.fallback, c.recover_speed
        self.key_steps = np.unique(np.r_[0, np.cumsum(self.T.sum(0)).astype(int) - 1])  # step 1, block ends
        safe = 2 * self.rho + 2 * self.N * self.dt * np.hypot(self.v_max[0], self.v_max[1])
        self.pair_radius = safe if c.pair_radius is None else c.pair_radius
        self.pairs_all = np.triu_indices(self.R, 1)
        self._prev = None                                  # previous plan d (R, 3, N), for warm start

    def reset(self):
        """Forget the warm start (call between episodes)."""
        self._prev = None

    # ---- the public entry point
    def solve(self, states, goal, yaw_ref=None):
        """One MPC step.

        states (R, 6): [x, y, yaw, vx, vy, yaw_rate] per robot, world frame (m, rad, m/s, rad/s).
        goal (2,): centroid target, world frame (m). yaw_ref (R,) optional yaw reference (rad;
        default: the measured yaw). Returns u (R, 3) world-frame accelerations [ax, ay, yaw_acc]
        (m/s^2, rad/s^2) for the first step, and info with
          status: "optimal" | "iteration_limit" (SLSQP exit 9: the last round reached maxiter before
                  converging; the plan meets every constraint, so it is used, possibly suboptimal) |
                  "constraint_violation" (plan violates a bound by more than violation_tol) |
                  "failed" (other SLSQP exit); prefixed "infeasible_start:" when the measured
                  state already has a pair closer than 2 rho - violation_tol: that pair's rows are
                  relaxed to ||p_i - p_j|| >= min(2 rho, d_now + recover_speed t_k) (listed in
                  relaxed_pairs);
          status_message: the status in words (what SLSQP reported, what was returned and why);
          iterations (SLSQP, summed over rounds), solve_ms (wall), solve_cpu_ms (process CPU),
          min_distance (m, over the plan's steps 1..N), max_violation (m or m/s, all pairs, steps,
          bounds), x_plan (N+1, R, 6), u_plan (N, R, 3), v_body_next (R, 3) body-frame velocity
          command of step 1, objective, n_vars, n_cons (rows in the last round), n_pairs, rounds,
          slsqp_status, slsqp_message, fallback (True when u is the stop command because the plan
          was unusable, see ``fallback``; x_plan/u_plan then still show the rejected plan).
        Coinciding robots (distance < 1e-6 m) raise ValueError.
        """
        t0, c0 = time.perf_counter(), time.process_time()
        states, goal = self._check_inputs(states, goal)
        yaw_ref = states[:, 2] if yaw_ref is None else self._check_yaw_ref(yaw_ref)
        yaw_ref = states[:, 2] + np.angle(np.exp(1j * (yaw_ref - states[:, 2])))   # turn the short way
        need, keep, relaxed = self._required_distances(states)
        p, Dy = self._problem(states, goal, yaw_ref, need, keep)
        z, res, rows, iters, rounds = self._solve_lazily(self._warm_start(states), p)
        self._prev, u_plan, x_plan = self._plan(states, z, Dy)     # the plan warm-starts the next solve
        viol, dist_min = self.check_plan(x_plan, min_dist=need.T)
        status, use_fallback, message = self._verdict(z, res, viol, rounds, relaxed)
        u0 = u_plan[0].copy()
        if use_fallback:
            u0 = -states[:, 3:] / self.dt          # stop every robot now: v_1 = 0, p_1 = p_0
            self._prev = None                      # next solve starts cold from "stop"
        info = dict(fallback=bool(use_fallback), status=status, status_message=message, iterations=iters,
                    solve_ms=1e3 * (time.perf_counter() - t0), solve_cpu_ms=1e3 * (time.process_time() - c0),
                    min_distance=float(dist_min), max_violation=float(viol), x_plan=x_plan, u_plan=u_plan,
                    v_body_next=body_velocity(x_plan[1]), objective=float(res.fun),
                    slsqp_status=int(res.status), slsqp_message=str(res.message),
                    n_vars=int(z.size), n_cons=int(len(rows["vr"]) + len(rows["ck"])),
                    n_pairs=int(len(p["pairs"][0])), rounds=rounds, relaxed_pairs=relaxed)
        return u0, info

    # ---- the steps of solve, in order
    def _required_distances(self, states):
        """Required distance per (pair, step) (P_all, N) m, the near-pair mask (P_all,) and the
        pairs (i, j) relaxed because they already overlap. A pair closer than 2 rho - violation_tol
        must instead grow its distance at recover_speed (m/s) until 2 rho is back."""
        pos = states[:, :2]
        d_now = np.linalg.norm(pos[self.pairs_all[0]] - pos[self.pairs_all[1]], axis=1)
        if np.any(d_now < 1e-6):
            k = int(np.argmin(d_now))
            raise ValueError(f"states: robots {self.pairs_all[0][k]} and {self.pairs_all[1][k]} "
                             f"coincide (distance {d_now[k]:.2e} m); the collision rows are undefined")
        overlap = d_now < 2 * self.rho - self.violation_tol
        need = np.minimum(2 * self.rho, np.where(overlap[:, None], d_now[:, None] + self.recover_speed * self.kdt,
                                                 2 * self.rho))
        relaxed = [(int(i), int(j)) for i, j in zip(self.pairs_all[0][overlap], self.pairs_all[1][overlap])]
        return need, d_now <= self.pair_radius, relaxed

    def _problem(self, states, goal, yaw_ref, need, keep):
        """The :class:`Problem` of this solve and, with yaw_mode="fixed", the frozen yaw plan's
        velocity increments Dy (R, N) rad/s (None with "exact")."""
        d = self.d
        pairs = (self.pairs_all[0][keep], self.pairs_all[1][keep])          # near-pair filter
        q_ref = np.concatenate([states[:, :2], yaw_ref[:, None]], 1)
        p = Problem(goal=goal, q0=states[:, :d], v0=states[:, 3:3 + d], q_ref=q_ref, pairs=pairs,
                    dmin2=need[keep] ** 2, f_const=0.0)
        Dy = None
        if d == 2:   # yaw plan solved first and frozen; its cost is a constant of the x, y problem
            Dy, yaw, w = self._yaw_plan(states[:, 2], states[:, 5], yaw_ref)
            p["yaw"] = yaw
            p["f_const"] = (self.W_x[2] * np.sum((yaw - yaw_ref[:, None]) ** 2) + self.W_x[5] * np.sum(w ** 2)
                            + self.W_u[2] * np.sum((Dy / self.dt) ** 2))
        return p, Dy

    def _yaw_plan(self, yaw0, w0, yaw_ref):
        """Yaw-only subproblem (yaw_mode="fixed"), per robot, in the yaw rates w_1..w_N:
        min sum_k Wx_yaw (yaw_k - ref)^2 + Wx_w w_k^2 + Wu_yaw ((w_k - w_{k-1}) / dt)^2
        s.t. |w_k| <= w_max, with yaw_k = yaw0 + dt (w_1 + ... + w_k): bounded linear least
        squares. yaw0, w0, yaw_ref (R,) rad, rad/s. Returns increments D (R, N) rad/s, yaw (R, N)
        rad, yaw rates w (R, N) rad/s."""
        N, dt = self.N, self.dt
        sa, sb, sc = np.sqrt(self.W_x[2]), np.sqrt(self.W_x[5]), np.sqrt(self.W_u[2]) / dt
        diff = np.eye(N) - np.eye(N, k=-1)                          # (w_k - w_{k-1}), w_0 given
        A = np.vstack([sa * dt * np.tril(np.ones((N, N))), sb * np.eye(N), sc * diff])
        W = np.zeros((self.R, N))
        for r in range(self.R):
            rhs = np.concatenate([np.full(N, -sa * (yaw0[r] - yaw_ref[r])), np.zeros(N),
                                  sc * w0[r] * (np.arange(N) == 0)])
            W[r] = np.linalg.lstsq(A, rhs, rcond=None)[0]          # unconstrained first
            if np.max(np.abs(W[r])) > self.v_max[2]:                # bound active: bounded LSQ
                W[r] = lsq_linear(A, rhs, bounds=(-self.v_max[2], self.v_max[2])).x
        D = np.diff(np.concatenate([w0[:, None], W], 1), axis=1)
        return D, yaw0[:, None] + dt * np.cumsum(W, 1), W

    def _warm_start(self, states):
        """Initial variables z (R*d*B,): the previous plan shifted one step (last step repeated),
        averaged over blocks; cold, "stop now" when the first block is step 0 alone (feasible
        whenever the measured state is), else zero increments."""
        d = self.d
        if self._prev is not None:
            prev = np.concatenate([self._prev[:, :d, 1:], self._prev[:, :d, -1:]], axis=2)
            return (prev @ self.T / self.T.sum(0)).ravel()
        Z = np.zeros((self.R, d, self.B))
        if self.T[0].sum() == 1 and self.T[:, 0].sum() == 1:
            Z[:, :, 0] = -states[:, 3:3 + d]
        return Z.ravel()

    def _solve_lazily(self, z, p):
        """SLSQP with lazy constraint generation from z. Rows: those near-active at z, then every
        row the solution violates is added and SLSQP re-solves from there (<= max_rounds calls); a
        round that hit the iteration cap while still infeasible is resumed the same way.
        Returns z, the last SLSQP result, the last round's rows, iterations (summed), rounds."""
        rows = self._select_rows(z, p, self.active_margin, always_key_steps=True)
        iters, rounds = 0, 0
        while True:
            rounds += 1
            z, res = self._slsqp(z, p, rows, self.maxiter)
            iters += int(res.nit)
            if not np.all(np.isfinite(z)) or rounds >= self.max_rounds:
                break
            new = self._union(rows, self._select_rows(z, p, -1e-6))
            if new is not None:
                rows = new                                 # new rows: solve again with them
            elif res.status != 9 or self._slacks_min(z, p) >= -self.violation_tol:
                break                                      # converged, or capped but feasible
        return z, res, rows, iters, rounds

    def _select_rows(self, z, p, margin, always_key_steps=False):
        """Rows whose slack at z is below ``margin`` (all rows if margin is inf); with
        ``always_key_steps`` also every velocity row at step 1 and at each block's last step.
        (With blocking, v is piecewise linear in k, so with constant yaw the extremes of b lie
        at those steps: these rows bound the body velocity over the whole plan.)"""
        vs, cs = self._slacks(z, p)
        sel = vs < margin
        if always_key_steps:
            sel[:, :, self.key_steps] = True
        vr, vc, vk, vsi = np.nonzero(sel)
        cp, ck = np.nonzero(cs < margin)
        return dict(vr=vr, vc=vc, vk=vk, vs=np.where(vsi == 0, 1.0, -1.0), cp=cp, ck=ck)

    @staticmethod
    def _union(rows, extra):
        """Rows of ``rows`` plus those of ``extra`` not already in it; None if nothing is new."""
        out, added = {}, False
        for keys in (("vr", "vc", "vk", "vs"), ("cp", "ck")):
            old = set(zip(*(rows[k].tolist() for k in keys)))
            add = [t for t in zip(*(extra[k].tolist() for k in keys)) if t not in old]
            added |= bool(add)
            allrows = sorted(old) + add
            for n, k in enumerate(keys):
                out[k] = np.array([t[n] for t in allrows], dtype=rows[k].dtype)
        return out if added else None

    def _slsqp(self, z0, p, rows, maxiter):
        """SLSQP on the selected rows. Preconditioned (``precondition=True``): with the objective
        Hessian H = L L^T at z0, SLSQP works on w = L^T z, whose objective Hessian is I there,
        i.e. exactly SLSQP's initial BFGS matrix (each solve restarts BFGS from I; without this
        most iterations are spent relearning curvature). Returns (z, scipy result)."""
        if self.precondition:
            L = np.linalg.cholesky(self._hessian(z0, p))
            M = np.linalg.inv(L).T                     # z = M w, M = L^-T
        else:
            M = np.eye(z0.size)
        cache = {}

        def fun(w):
            f, g = self._objective(M @ w, p)
            return f, M.T @ g

        def cons(w):
            if "w" not in cache or not np.array_equal(cache["w"], w):
                cache["w"] = w.copy()
                g, J = self._constraints(M @ w, p, rows, jac=True)
                cache["g"], cache["J"] = g, J @ M
            return cache["g"]

        def cons_jac(w):
            cons(w)
            return cache["J"]

        w0 = np.linalg.solve(M, z0)
        constraints = [{"type": "ineq", "fun": cons, "jac": cons_jac}] if len(cons(w0)) else []
        res = minimize(fun, w0, jac=True, method="SLSQP", constraints=constraints,
                       options={"maxiter": maxiter, "ftol": self.ftol})
        return M @ res.x, res

    def _plan(self, states, z, Dy):
        """Increments D (R, 3, N) m/s, rad/s of the solution z (and the frozen yaw plan Dy), the
        input plan u (N, R, 3) m/s^2, rad/s^2 and its states (N+1, R, 6)."""
        D = np.zeros((self.R, 3, self.N))
        D[:, :self.d] = z.reshape(self.R, self.d, self.B) @ self.T.T
        if Dy is not None:
            D[:, 2] = Dy
        u_plan = D.transpose(2, 0, 1) / self.dt
        return D, u_plan, self.rollout(states, u_plan)

    def _verdict(self, z, res, viol, rounds, relaxed):
        """info["status"] (see :meth:`solve`; our own check of the plan first, then SLSQP's exit),
        whether u falls back to the stop command, and info["status_message"], the same in words."""
        finite = bool(np.all(np.isfinite(z)))
        if not finite:
            status = "failed"
        elif viol > self.violation_tol:
            status = "constraint_violation"
        else:
            status = {0: "optimal", 9: "iteration_limit"}.get(int(res.status), "failed")
        fallback = self.fallback == "stop" and (status == "constraint_violation" or not finite)
        slsqp = f"SLSQP exit {int(res.status)} ({res.message})"
        returned = ("the stop command u = -v/dt is returned instead" if fallback else
                    "its first input is returned anyway (fallback='none')")
        if not finite:
            message = f"{slsqp}: the variables are not finite; {returned}"
        elif status == "constraint_violation":
            message = (f"{slsqp}, but the plan violates a constraint by {viol:.3g} (m, m/s or rad/s) > "
                       f"violation_tol={self.violation_tol:g}; {returned}")
        elif status == "optimal":
            message = f"{slsqp}: converged; the plan meets every constraint (max violation {viol:.2g})"
        elif status == "iteration_limit":
            message = (f"{slsqp}: the last of {rounds} SLSQP round(s) stopped at maxiter={self.maxiter} "
                       f"iterations before the objective converged to ftol={self.ftol:g}. The plan meets every "
                       f"constraint (max violation {viol:.2g} <= violation_tol={self.violation_tol:g}), so it "
                       "is used: safe, possibly suboptimal. Warm-started solves usually converge a few steps "
                       "later; a larger maxiter trades solve time for optimality")
        else:
            message = (f"{slsqp}: not converged, but the plan meets every constraint (max violation "
                       f"{viol:.2g}), so it is used")
        if relaxed:
            status = "infeasible_start:" + status
            message = (f"the measured state has pairs {relaxed} closer than 2 rho = {2 * self.rho:g} m; their "
                       f"rows ask for ||p_i - p_j|| >= min(2 rho, d_now + {self.recover_speed:g} m/s t). {message}")
        return status, fallback, message

    # ---- the plan, checked against every row
    def rollout(self, states, u_plan):
        """states (R, 6), u_plan (N, R, 3) accelerations -> (N+1, R, 6) states (semi-implicit Euler)."""
        xs = [np.asarray(states, float)]
        for u in u_plan:
            xs.append(step(xs[-1], u, self.dt))
        return np.stack(xs)

    def check_plan(self, x_plan, min_dist=None):
        """Largest constraint violation of a plan (N+1, R, 6) over steps 1..N, every pair and bound
        (m for distances, m/s or rad/s for velocities), and the plan's minimum pairwise distance (m).
        min_dist: optional required distance per pair, (R(R-1)/2,) or per step and pair
        (N, R(R-1)/2) (default 2 rho)."""
        xs = x_plan[1:]
        viol = max(0.0, float(np.max(np.abs(body_velocity(xs)) - self.v_max)))
        if self.R < 2:
            return viol, np.inf
        dist = pairwise_distances(xs[:, :, :2])                               # (N, P)
        need = 2 * self.rho if min_dist is None else np.asarray(min_dist)
        return max(viol, float(np.max(need - dist))), float(dist.min())

    # ---- input validation
    def _check_inputs(self, states, goal):
        states = np.asarray(states, dtype=float)
        if states.shape != (self.R, STATE_DIM):
            raise ValueError(f"states must have shape (n_robots={self.R}, 6) "
                             f"[x, y, yaw, vx, vy, yaw_rate], got {states.shape}")
        if not np.all(np.isfinite(states)):
            raise ValueError("states must be finite, got NaN or inf")
        goal = np.asarray(goal, dtype=float)
        if goal.shape != (2,):
            raise ValueError(f"goal must have shape (2,) [x, y] world frame, got {goal.shape}")
        if not np.all(np.isfinite(goal)):
            raise ValueError("goal must be finite, got NaN or inf")
        return states, goal

    def _check_yaw_ref(self, yaw_ref):
        yaw_ref = np.asarray(yaw_ref, dtype=float)
        if yaw_ref.shape != (self.R,) or not np.all(np.isfinite(yaw_ref)):
            raise ValueError(f"yaw_ref must be finite with shape ({self.R},), got {yaw_ref.shape}")
        return yaw_ref
