"""Every option of the centroid MPC in one read-only dataclass, :class:`MPCConfig`.

The first fields are the paper's problem (appendix Table "MPC Parameters": horizon, step, robot
radius, weights, body-frame velocity bounds); the rest are the solver options that make it fast
(input blocking, the frozen yaw plan, near-pair filtering, lazy rows, preconditioning) and what
to do with an unusable plan. ``CentroidMPC(R, **options)`` builds one from keyword options.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mpc.condensed import block_matrix


@dataclasses.dataclass(frozen=True)
class MPCConfig:
    """Every option of :class:`CentroidMPC`; defaults: the paper's table, then the fast solver settings.

    SI units; velocities are body frame where the field says so. Read-only (weights are tuples):
    derive variants with ``dataclasses.replace(config, maxiter=50)``; a controller copies the values
    into arrays of its own. :meth:`paper` gives the paper's OCP as written.
    """

    # ---- the paper's problem (appendix Table "MPC Parameters")
    N: int = 30                          # horizon (steps): states k = 1..N, inputs k = 0..N-1
    dt: float = 1.0 / 30.0               # step (s)
    rho: float = 0.8                     # robot radius (m): every pair of centres stays >= 2 rho apart
    W_c: tuple = (10.0, 10.0)            # centroid error [x, y] weights of the smoothed 1-norm (per m)
    W_cdot: tuple = (0.6, 0.6)           # centroid velocity [vx, vy] weights (per (m/s)^2)
    W_x: tuple = (0.0, 0.0, 10.0, 0.04, 0.04, 0.04)  # state [x, y, yaw, vx, vy, yaw_rate] weights (per unit^2)
    W_u: tuple = (1e-5, 1e-5, 0.01)      # input [ax, ay, yaw_acc] weights (per (m/s^2)^2, (rad/s^2)^2)
    v_max: tuple = (2.0, 1.0, 1.5)       # bounds on |body-frame vx| (m/s), |body-frame vy| (m/s), |yaw_rate| (rad/s)
    # ---- how it is solved (not in the paper)
    l1_eps: float = 0.01                 # smoothing of the 1-norm: |e| ~ sqrt(e^2 + eps^2) - eps (m)
    n_blocks: int | tuple = (1, 2, 3, 4, 5, 7, 8)  # input blocking: B equal blocks, or lengths summing to N
    yaw_mode: str = "fixed"              # "fixed": yaw plan first, then frozen; "exact": the paper's coupling
    pair_radius: float | None = None     # pairs farther apart (m) get no collision rows; None: the safe radius
    maxiter: int = 30                    # SLSQP iteration cap per round (SLSQP exit 9 when reached)
    ftol: float = 1e-6                   # SLSQP convergence tolerance on the objective
    violation_tol: float = 1e-3          # a plan violating a bound by more (m, m/s, rad/s) is rejected
    active_margin: float = 0.3           # rows with less slack (m, m/s) at the warm start start active; inf: all
    max_rounds: int = 4                  # SLSQP calls per solve at most (violated rows are added in between)
    precondition: bool = True            # solve in w = L^T z, L L^T = the objective Hessian
    fallback: str = "stop"               # unusable plan: "stop" returns u = -v/dt, "none" its own input
    recover_speed: float = 0.3           # a pair starting closer than 2 rho must separate this fast (m/s)

    @classmethod
    def paper(cls, **options) -> MPCConfig:
        """The paper's OCP as written, solved exactly: no input blocking (n_blocks = N), exact yaw
        coupling, every row at every step (active_margin = inf, no lazy rows) and maxiter = 100.
        ``options`` set the other fields; one of those four set to another value raises ValueError."""
        N = options.get("N", cls.N)
        fixed = dict(n_blocks=N, yaw_mode="exact", maxiter=100, active_margin=np.inf)
        clash = [f"{k}={options[k]!r}" for k in fixed if k in options and not _same_option(k, options[k], fixed[k], N)]
        if clash:
            raise ValueError(f"paper_formulation=True sets n_blocks=N={N}, yaw_mode='exact', maxiter=100 and "
                             f"active_margin=inf; it conflicts with {', '.join(clash)} (drop them, or drop "
                             f"paper_formulation and set every option yourself)")
        return cls(**{**options, **fixed})

    def __post_init__(self):
        put = object.__setattr__            # frozen: the fields are checked and normalised once, here
        for name, n, positive in (("W_c", 2, False), ("W_cdot", 2, False), ("W_x", 6, False),
                                  ("W_u", 3, False), ("v_max", 3, True)):
            put(self, name, _vector(name, getattr(self, name), n, positive))
        for name in ("N", "maxiter", "max_rounds"):
            put(self, name, _count(name, getattr(self, name)))
        for name, zero_ok in (("dt", False), ("rho", False), ("l1_eps", False), ("ftol", False),
                              ("violation_tol", True), ("recover_speed", True)):
            put(self, name, _number(name, getattr(self, name), zero_ok))
        if self.pair_radius is not None:
            put(self, "pair_radius", _number("pair_radius", self.pair_radius, True, inf_ok=True))
        if not isinstance(self.active_margin, (int, float, np.number)) or np.isnan(self.active_margin):
            raise ValueError(f"active_margin must be a number of m or m/s (inf: every row), got {self.active_margin!r}")
        put(self, "active_margin", float(self.active_margin))
        if self.yaw_mode not in ("exact", "fixed"):
            raise ValueError(f"yaw_mode must be 'exact' or 'fixed', got {self.yaw_mode!r}")
        if self.fallback not in ("stop", "none"):
            raise ValueError(f"fallback must be 'stop' or 'none', got {self.fallback!r}")
        block_matrix(self.N, self.n_blocks)                     # raises ValueError naming n_blocks
        put(self, "n_blocks", int(self.n_blocks) if np.isscalar(self.n_blocks) else tuple(map(int, self.n_blocks)))
        put(self, "precondition", bool(self.precondition))


def _vector(name, value, n, positive):
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = np.full(0, np.nan)
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a <= 0 if positive else a < 0):
        raise ValueError(f"{name} must be {n} finite numbers {'> 0' if positive else '>= 0'}, got {value!r}")
    return tuple(float(x) for x in a)


def _count(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) or value != int(value) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _number(name, value, zero_ok, inf_ok=False):
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
    v = float(value) if ok else np.nan
    if not (v >= 0 if zero_ok else v > 0) or (np.isinf(v) and not inf_ok):
        raise ValueError(f"{name} must be a {'' if inf_ok else 'finite '}number {'>= 0' if zero_ok else '> 0'}, "
                         f"got {value!r}")
    return v


def _same_option(name, value, paper_value, N):
    """Whether ``value`` of a field the paper's formulation fixes means the same as the paper's."""
    if name == "n_blocks":
        try:
            return np.array_equal(block_matrix(N, value), np.eye(N))
        except ValueError:
            return False
    return value == paper_value


def make_config(config: MPCConfig | None = None, paper_formulation: bool = False, **options) -> MPCConfig:
    """The config that ``CentroidMPC(R, config, paper_formulation=..., **options)`` means: ``config``
    (default :class:`MPCConfig`) with ``options`` replacing fields, or with ``paper_formulation``
    :meth:`MPCConfig.paper` of ``options``. Unknown option names raise TypeError."""
    unknown = sorted(set(options) - {f.name for f in dataclasses.fields(MPCConfig)})
    if unknown:
        raise TypeError(f"unknown MPC options {unknown}; the options are the fields of MPCConfig: "
                        f"{[f.name for f in dataclasses.fields(MPCConfig)]}")
    if config is not None and not isinstance(config, MPCConfig):
        raise TypeError(f"config must be an MPCConfig, got {type(config).__name__}")
    if paper_formulation:
        if config is not None:
            raise ValueError("give config or paper_formulation=True, not both "
                             "(config=MPCConfig.paper(...) is the paper's formulation)")
        return MPCConfig.paper(**options)
    return MPCConfig(**options) if config is None else dataclasses.replace(config, **options)
