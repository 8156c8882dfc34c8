"""The centroid MPC's maths: the robot model, its condensed form, and the OCP's cost and
constraint rows with their derivatives as functions of the decision variables.

Model (world frame, SI units): per robot x = [x, y, yaw, vx, vy, yaw_rate] (m, rad, m/s, rad/s),
u = [ax, ay, yaw_acc] (m/s^2, rad/s^2), one semi-implicit Euler step v += dt u, q += dt v
(:func:`step`). Condensed over the horizon, every velocity and position at steps k = 1..N is
affine in the velocity increments d_k = dt u_k (:func:`prediction_matrices`), held constant over
blocks of steps by the 0/1 matrix T (:func:`block_matrix`).

Variables z (R*d*B,) are the increments of d coordinates per robot (x, y; with yaw_mode="exact"
also yaw) over B blocks, ordered (robot, coordinate, block). :class:`CondensedOCP` evaluates the
objective with its gradient and exact Hessian, the constraint slacks, and the selected
constraint rows with their dense Jacobian; notebook 05 derives each of them.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np

STATE_DIM, INPUT_DIM = 6, 3


def block_matrix(N: int, blocks) -> np.ndarray:
    """(N, B) 0/1 matrix: step k uses the input of block b. ``blocks`` is the
    number of equal blocks (int, B <= N) or a sequence of block lengths summing to N."""
    if np.isscalar(blocks):
        B = int(blocks)
        if not 1 <= B <= N:
            raise ValueError(f"n_blocks must be in [1, N={N}], got {blocks}")
        lengths = np.full(B, N // B)
        lengths[: N % B] += 1
    else:
        lengths = np.asarray(blocks, dtype=int)
        if lengths.ndim != 1 or np.any(lengths < 1) or lengths.sum() != N:
            raise ValueError(f"n_blocks as lengths must be positive and sum to N={N}, got {blocks}")
    T = np.zeros((N, len(lengths)))
    T[np.arange(N), np.repeat(np.arange(len(lengths)), lengths)] = 1.0
    return T


def prediction_matrices(N: int, dt: float):
    """Condensed maps from the velocity increments d (N,) of one coordinate to
    its velocities and positions at steps k = 1..N (semi-implicit Euler):
    v = v0 + Mv @ d, q = q0 + dt*k*v0 + Mp @ d.  Returns Mv, Mp, each (N, N)."""
    k = np.arange(1, N + 1)[:, None]
    j = np.arange(N)[None, :]
    Mv = (j < k).astype(float)
    Mp = dt * (k - j) * (j < k)
    return Mv, Mp


def step(states: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One semi-implicit Euler step. states (R, 6), u (R, 3) world-frame accelerations -> (R, 6)."""
    out = np.array(states, dtype=float, copy=True)
    out[:, 3:] += dt * u
    out[:, :3] += dt * out[:, 3:]
    return out


def body_velocity(states: np.ndarray) -> np.ndarray:
    """(..., 6) world-frame states -> (..., 3) body-frame [b_vx, b_vy, yaw_rate]."""
    c, s = np.cos(states[..., 2]), np.sin(states[..., 2])
    vx, vy = states[..., 3], states[..., 4]
    return np.stack([c * vx + s * vy, -s * vx + c * vy, states[..., 5]], axis=-1)


def pairwise_distances(pos: np.ndarray) -> np.ndarray:
    """(..., R, 2) -> (..., R(R-1)/2) distances of the pairs i < j (np.triu_indices order)."""
    i, j = np.triu_indices(pos.shape[-2], 1)
    return np.linalg.norm(pos[..., i, :] - pos[..., j, :], axis=-1)


class Problem(TypedDict, total=False):
    """The data of one solve, built by ``CentroidMPC._problem`` and read by the callbacks below.
    R robots, d optimised coordinates per robot (2: x, y with yaw_mode="fixed"; 3: x, y, yaw with
    "exact"), P pairs that get collision rows, N steps. World frame, SI units. Every key is
    present except ``yaw``, which only yaw_mode="fixed" has."""

    goal: np.ndarray     # (2,) centroid target c* [x, y] (m)
    q0: np.ndarray       # (R, d) measured [x, y(, yaw)] (m, rad)
    v0: np.ndarray       # (R, d) measured [vx, vy(, yaw_rate)] (m/s, rad/s)
    q_ref: np.ndarray    # (R, 3) reference [x, y, yaw] of x*_i (m, rad); x, y carry zero weight in W_x
    pairs: tuple         # (I, J), each (P,) int: robot indices i < j of the pairs that get collision rows
    dmin2: np.ndarray    # (P, N) required squared distance of each pair at steps 1..N (m^2)
    f_const: float       # cost of the terms z cannot change: the frozen yaw plan's ("fixed"), else 0
    yaw: np.ndarray      # (R, N) the frozen yaw plan at steps 1..N (rad); yaw_mode="fixed" only


class CondensedOCP:
    """The centroid OCP of ``n_robots`` robots in condensed form, for the weights, bounds, horizon
    and blocking of ``config`` (an :class:`mpc.config.MPCConfig`). Attributes: R, N, dt (s), d,
    B, the weights W_c (2,), W_cdot (2,), W_x (6,), W_u (3,) and bounds v_max (3,) as arrays of
    this object's own, l1_eps (m), T (N, B), the blocked maps Mv, Mp (N, B) and kdt (N,) the
    time of step k (s). :class:`mpc.CentroidMPC` builds on it."""

    def __init__(self, n_robots: int, config):
        c = config
        self.R, self.N, self.dt = int(n_robots), c.N, c.dt
        # arrays of this object's own: editing one controller's weights never touches another's
        self.W_c, self.W_cdot = np.array(c.W_c, float), np.array(c.W_cdot, float)
        self.W_x, self.W_u = np.array(c.W_x, float), np.array(c.W_u, float)
        self.v_max, self.l1_eps = np.array(c.v_max, float), c.l1_eps
        self.d = 3 if c.yaw_mode == "exact" else 2         # optimised coordinates per robot
        self.T = block_matrix(self.N, c.n_blocks)          # (N, B)
        self.B = self.T.shape[1]
        Mv, Mp = prediction_matrices(self.N, self.dt)
        self.Mv, self.Mp = Mv @ self.T, Mp @ self.T        # (N, B) blocked maps
        self.kdt = self.dt * np.arange(1, self.N + 1)      # (N,) time of step k (s)

    # ---- prediction: z (R*d*B,) -> positions Q, velocities V (R, d, N) at steps 1..N
    def _predict(self, z, q0, v0):
        """Planned coordinates Q (R, d, N) m, rad and velocities V (R, d, N) m/s, rad/s at steps
        1..N for the variables z, from the measured q0, v0 (R, d): q0 + k dt v0 + Mp z, v0 + Mv z."""
        Z = z.reshape(self.R * self.d, self.B)
        Q = (q0.reshape(-1, 1) + v0.reshape(-1, 1) * self.kdt + Z @ self.Mp.T).reshape(self.R, self.d, self.N)
        V = (v0.reshape(-1, 1) + Z @ self.Mv.T).reshape(self.R, self.d, self.N)
        return Q, V

    # ---- objective and its gradient
    def _objective(self, z, p):
        """Objective f (float) of the OCP at z (R*d*B,) for the :class:`Problem` p, and its
        gradient df/dz (R*d*B,): each term's gradient in Q, V, U, chained through the maps."""
        Q, V = self._predict(z, p["q0"], p["v0"])
        U = z.reshape(self.R, self.d, self.B) @ self.T.T / self.dt          # (R, d, N) accelerations
        R = self.R
        gQ, gV, gU = np.zeros_like(Q), np.zeros_like(V), np.zeros_like(U)
        # smooth 1-norm centroid error: f = w (sqrt(e^2+eps^2) - eps), df/de = w e / sqrt(.)
        e = Q[:, :2].mean(0) - p["goal"][:, None]                          # (2, N)
        s = np.sqrt(e ** 2 + self.l1_eps ** 2)
        f = np.sum(self.W_c[:, None] * (s - self.l1_eps))
        gQ[:, :2] += (self.W_c[:, None] * e / s / R)[None]
        # centroid velocity (reference 0): f = w cd^2, df/dV_i = 2 w cd / R
        cd = V[:, :2].mean(0)
        f += np.sum(self.W_cdot[:, None] * cd ** 2)
        gV[:, :2] += (2 * self.W_cdot[:, None] * cd / R)[None]
        # per-robot state terms (positions, then velocities) and inputs
        eq = Q - p["q_ref"][:, :self.d, None]
        wq, wv = self.W_x[:self.d, None], self.W_x[3:3 + self.d, None]
        f += np.sum(wq * eq ** 2) + np.sum(wv * V ** 2) + np.sum(self.W_u[:self.d, None] * U ** 2)
        gQ += 2 * wq * eq
        gV += 2 * wv * V
        gU += 2 * self.W_u[:self.d, None] * U
        f += p["f_const"]
        # chain rule through the affine maps: dQ/dZ = Mp, dV/dZ = Mv, dU/dZ = T / dt
        gZ = (gQ.reshape(-1, self.N) @ self.Mp + gV.reshape(-1, self.N) @ self.Mv
              + gU.reshape(-1, self.N) @ self.T / self.dt)
        return f, gZ.ravel()

    def _hessian(self, z, p):
        """Exact objective Hessian (n, n) at z. Per coordinate a, with variables ordered (r, a, b):
        H[(r,a),(r',a)] = C_a / R^2 + delta_rr' D_a, where
        C_a = Mp^T diag(W_c h''(e_a)) Mp + 2 W_cdot Mv^T Mv  (centroid terms, a = x, y),
        h''(e) = eps^2 / (e^2 + eps^2)^1.5 (the smoothed 1-norm), and
        D_a = 2 W_x[a] Mp^T Mp + 2 W_x[3+a] Mv^T Mv + 2 W_u[a] T^T T / dt^2 (per-robot terms)."""
        Q, _ = self._predict(z, p["q0"], p["v0"])
        e = Q[:, :2].mean(0) - p["goal"][:, None]
        h2 = self.W_c[:, None] * self.l1_eps ** 2 / (e ** 2 + self.l1_eps ** 2) ** 1.5     # (2, N)
        R, d, B = self.R, self.d, self.B
        H = np.zeros((R, d, B, R, d, B))
        MpMp, MvMv, TT = self.Mp.T @ self.Mp, self.Mv.T @ self.Mv, self.T.T @ self.T
        r = np.arange(R)
        for a in range(d):
            if a < 2:
                C = (self.Mp.T * h2[a]) @ self.Mp + 2 * self.W_cdot[a] * MvMv
                H[:, a, :, :, a, :] += C[None, :, None, :] / R ** 2
            D = 2 * self.W_x[a] * MpMp + 2 * self.W_x[3 + a] * MvMv + 2 * self.W_u[a] * TT / self.dt ** 2
            H[r, a, :, r, a, :] += D
        n = R * d * B
        return H.reshape(n, n)

    # ---- constraint slacks in natural units (m, m/s, rad/s) for every candidate row
    def _slacks(self, z, p):
        """Velocity slacks (R, nb, N, 2) = v_max -/+ b and collision slacks (P, N) = dist - d_min."""
        Q, V = self._predict(z, p["q0"], p["v0"])
        b = self._body(Q, V, p)[0]
        vs = self.v_max[:b.shape[1], None, None] - np.stack([b, -b], -1)
        I, J = p["pairs"]
        dist = np.linalg.norm(Q[I, :2] - Q[J, :2], axis=1)
        return vs, dist - np.sqrt(p["dmin2"])

    def _slacks_min(self, z, p):
        """Smallest slack over every candidate row at z (m or m/s); negative = violated."""
        vs, cs = self._slacks(z, p)
        return min(float(vs.min()), float(cs.min(initial=np.inf)))

    def _body(self, Q, V, p):
        """Body-frame rows b (R, nb, N): [b_vx, b_vy(, yaw_rate)] and the cos, sin of yaw (R, N)."""
        yaw = Q[:, 2] if self.d == 3 else p["yaw"]
        c, s = np.cos(yaw), np.sin(yaw)
        rows = [c * V[:, 0] + s * V[:, 1], -s * V[:, 0] + c * V[:, 1]]
        if self.d == 3:
            rows.append(V[:, 2])
        return np.stack(rows, 1), c, s

    # ---- the selected constraint rows g(z) >= 0, stacked, and their dense Jacobian (m, n)
    def _constraints(self, z, p, rows, jac: bool):
        """rows: vr, vc, vk, vs (robot, component, step index, sign) of velocity rows
        g = v_max[c] - sign b[r, c, k]; cp, ck (pair, step index) of collision rows
        g = ||p_i - p_j||^2 - d_min^2 (squared: smooth everywhere, polynomial in z)."""
        Q, V = self._predict(z, p["q0"], p["v0"])
        b, c, s = self._body(Q, V, p)
        vr, vc, vk, vs = rows["vr"], rows["vc"], rows["vk"], rows["vs"]
        I, J = p["pairs"][0][rows["cp"]], p["pairs"][1][rows["cp"]]
        ck = rows["ck"]
        delta = Q[I, :2, ck] - Q[J, :2, ck]                                  # (mc, 2)
        g = np.concatenate([self.v_max[vc] - vs * b[vr, vc, vk],
                            np.sum(delta ** 2, 1) - p["dmin2"][rows["cp"], ck]])
        if not jac:
            return g
        mv, mc = len(vr), len(ck)
        Jac = np.zeros((mv + mc, self.R, self.d, self.B))
        # velocity rows: v_k = v0 + Mv[k] z, yaw_k = yaw0 + k dt w0 + Mp[k] z, so
        # d b_vx = cos d vx + sin d vy + b_vy d yaw,  d b_vy = -sin d vx + cos d vy - b_vx d yaw
        cr, sr = c[vr, vk], s[vr, vk]
        kx = np.where(vc == 0, cr, np.where(vc == 1, -sr, 0.0))
        ky = np.where(vc == 0, sr, np.where(vc == 1, cr, 0.0))
        iv = np.arange(mv)
        Jac[iv, vr, 0] = -(vs * kx)[:, None] * self.Mv[vk]
        Jac[iv, vr, 1] = -(vs * ky)[:, None] * self.Mv[vk]
        if self.d == 3:
            kyaw = np.where(vc == 0, b[vr, 1, vk], np.where(vc == 1, -b[vr, 0, vk], 0.0))
            Jac[iv, vr, 2] = -vs[:, None] * (kyaw[:, None] * self.Mp[vk] + (vc == 2)[:, None] * self.Mv[vk])
        # collision rows: d||delta||^2 / dz[i, a] = 2 delta_a Mp[k], and minus that for robot j
        ic = mv + np.arange(mc)
        val = 2 * delta[:, :, None] * self.Mp[ck][:, None, :]                # (mc, 2, B)
        Jac[ic, I, :2] += val
        Jac[ic, J, :2] -= val
        return g, Jac.reshape(mv + mc, self.R * self.d * self.B)
