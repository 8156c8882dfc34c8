"""Centroid MPC: condensed model, derivatives, closed-loop safety and settling, bad input."""

import numpy as np
import pytest

from mpc import CentroidMPC, MPCConfig, block_matrix, body_velocity, pairwise_distances, prediction_matrices, step
from mpc.blas_threads import _libraries, blas_threads
from mpc.closed_loop import run_closed_loop, spawn

V_MAX = np.array([2.0, 1.0, 1.5])


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    # Small matrices: OpenBLAS threads only slow these tests down on a shared machine
    # (restored after this module).
    with blas_threads(1):
        yield


def _problem(ctrl, rng, R):
    """Random states and the internal problem dict used by the private callbacks."""
    st = np.zeros((R, 6))
    st[:, :2] = rng.uniform(-3, 3, (R, 2))
    st[:, 2] = rng.uniform(-3, 3, R)
    st[:, 3:] = rng.uniform(-1, 1, (R, 3))
    d = ctrl.d
    p = dict(goal=np.array([5.0, 2.0]), q0=st[:, :d], v0=st[:, 3:3 + d], q_ref=st[:, :3],
             pairs=ctrl.pairs_all, dmin2=np.full((len(ctrl.pairs_all[0]), ctrl.N), 2.56), f_const=0.0)
    if d == 2:
        p["yaw"] = ctrl._yaw_plan(st[:, 2], st[:, 5], st[:, 2])[1]
    return st, p


def _fd(f, z, h=1e-6):
    cols = []
    for i in range(z.size):
        e = np.zeros_like(z)
        e[i] = h
        cols.append((np.atleast_1d(f(z + e)) - np.atleast_1d(f(z - e))) / (2 * h))
    return np.stack(cols, -1)


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def test_condensed_prediction_matches_euler_rollout():
    rng = np.random.default_rng(0)
    N, dt = 30, 1 / 30
    T = block_matrix(N, 6)
    Mv, Mp = prediction_matrices(N, dt)
    x0 = rng.normal(size=(3, 6))
    z = rng.normal(size=(3, 3, 6))                      # (R, coord, block) velocity increments
    dvs = z @ T.T                                       # (R, 3, N)
    xs = [x0]
    for k in range(N):
        xs.append(step(xs[-1], dvs[:, :, k] / dt, dt))
    xs = np.stack(xs)
    kdt = dt * np.arange(1, N + 1)
    q = x0[:, :3, None] + x0[:, 3:, None] * kdt + dvs @ Mp.T
    v = x0[:, 3:, None] + dvs @ Mv.T
    np.testing.assert_allclose(q, xs[1:, :, :3].transpose(1, 2, 0), atol=1e-12)
    np.testing.assert_allclose(v, xs[1:, :, 3:].transpose(1, 2, 0), atol=1e-12)


@pytest.mark.parametrize("yaw_mode", ["fixed", "exact"])
@pytest.mark.parametrize("n_blocks", [5, 30])
def test_objective_gradient_hessian_and_constraint_jacobian(yaw_mode, n_blocks):
    rng = np.random.default_rng(1)
    ctrl = CentroidMPC(3, yaw_mode=yaw_mode, n_blocks=n_blocks)
    _, p = _problem(ctrl, rng, 3)
    z = 0.3 * rng.normal(size=ctrl.R * ctrl.d * ctrl.B)
    f, g = ctrl._objective(z, p)
    assert _rel(g, _fd(lambda w: ctrl._objective(w, p)[0], z)[0]) <= 1e-6
    assert _rel(ctrl._hessian(z, p), _fd(lambda w: ctrl._objective(w, p)[1], z)) <= 1e-6
    rows = ctrl._select_rows(z, p, np.inf)             # every row: all steps, pairs, bounds
    gc, J = ctrl._constraints(z, p, rows, jac=True)
    n_body = 2 if yaw_mode == "fixed" else 3           # b_vx, b_vy (, yaw_rate) bounds
    assert J.shape == (len(gc), z.size) and len(gc) == 3 * n_body * 2 * 30 + 3 * 30
    assert _rel(J, _fd(lambda w: ctrl._constraints(w, p, rows, jac=False), z)) <= 1e-6


def test_row_count_of_the_full_problem():
    ctrl = CentroidMPC(4, paper_formulation=True)
    rng = np.random.default_rng(2)
    _, p = _problem(ctrl, rng, 4)
    rows = ctrl._select_rows(np.zeros(4 * 3 * 30), p, np.inf)
    # 4 robots x 3 body bounds x 2 signs x 30 steps + 6 pairs x 30 steps
    assert len(rows["vr"]) == 720 and len(rows["ck"]) == 180


def _assert_safe_and_settled(log, R):
    assert log["min_distance"].min() >= 1.6 - 0.01
    assert np.all(np.abs(log["body_velocity"]) <= V_MAX + 1e-6)
    assert np.isfinite(log["settling_time_s"])
    assert np.all(log["centroid_error"][-30:] <= 0.1)
    assert all(not s.startswith(("failed", "constraint_violation")) for s in log["status"])


@pytest.mark.parametrize("R,seed", [(2, 0), (2, 1), (2, 2), (4, 0), (4, 1), (4, 2)])
def test_closed_loop_safe_and_settles(R, seed):
    states, goal = spawn(R, seed)
    d0 = np.linalg.norm(states[:, :2].mean(0) - goal)
    assert 4.0 <= d0 <= 16.0
    log = run_closed_loop(CentroidMPC(R), states, goal, duration_s=12.0)
    _assert_safe_and_settled(log, R)


def test_closed_loop_with_model_mismatch_stays_near_safe():
    # The plant is not the model: velocities follow the planned step-1 velocity with a lag, and
    # positions get 5 mm noise per step. Pairs can dip below 1.6 m; the controller must report
    # it ("infeasible_start:...") and push them apart again, never fail.
    rng = np.random.default_rng(100)

    def plant(x, u, info, lag=0.6, noise=0.005):
        x = x.copy()
        x[:, 3:] += lag * (info["x_plan"][1, :, 3:] - x[:, 3:])
        x[:, :3] += x[:, 3:] / 30
        x[:, :2] += noise * rng.normal(size=(len(x), 2))
        return x

    states, goal = spawn(4, 0)
    log = run_closed_loop(CentroidMPC(4), states, goal, duration_s=12.0, plant=plant)
    assert log["min_distance"].min() >= 1.55
    assert any(s.startswith("infeasible_start:") for s in log["status"])   # the dip happened
    assert all(s.split(":")[-1] in ("optimal", "iteration_limit") for s in log["status"])
    assert np.all(np.abs(log["body_velocity"]) <= V_MAX + 1e-6)
    assert np.all(log["centroid_error"][-30:] <= 0.1)


def test_closed_loop_exact_yaw_mode():
    states, goal = spawn(2, 3)
    log = run_closed_loop(CentroidMPC(2, yaw_mode="exact"), states, goal, duration_s=12.0)
    _assert_safe_and_settled(log, 2)


def test_collision_rows_become_active_when_overtaking():
    # Robot 0 faces +x (2 m/s allowed along x), robot 1 just ahead faces +y (1 m/s along x):
    # driving the centroid to +x, robot 0 must go around robot 1, so the 1.6 m rows bind.
    st = np.zeros((2, 6))
    st[1, 0], st[1, 2] = 1.8, np.pi / 2
    log = run_closed_loop(CentroidMPC(2), st, np.array([10.0, 0.0]), duration_s=8.0)
    assert log["min_distance"].min() >= 1.6 - 0.01
    assert log["min_distance"].min() <= 1.65          # the constraint was active
    assert np.all(np.abs(log["body_velocity"]) <= V_MAX + 1e-6)
    assert np.all(log["centroid_error"][-30:] <= 0.1)


@pytest.mark.parametrize("yaw_mode", ["fixed", "exact"])
def test_lazy_rows_give_the_all_rows_solution(yaw_mode):
    st = np.zeros((2, 6))
    st[1, 0], st[1, 2] = 1.8, np.pi / 2                # the overtaking start: collision rows bind
    goal = np.array([10.0, 0.0])
    u1, i1 = CentroidMPC(2, yaw_mode=yaw_mode).solve(st, goal)
    u2, i2 = CentroidMPC(2, yaw_mode=yaw_mode, active_margin=np.inf).solve(st, goal)
    assert i1["n_cons"] < i2["n_cons"]
    assert i1["min_distance"] == pytest.approx(1.6, abs=1e-6)
    assert i1["objective"] == pytest.approx(i2["objective"], rel=1e-6)
    np.testing.assert_allclose(u1, u2, atol=1e-5 * np.abs(u2).max())


def test_blas_threads_restores_the_thread_count():
    libs = _libraries()
    with blas_threads(2):                             # (this module otherwise runs with 1)
        before = [g() for _, g in libs]
        with blas_threads(1) as n:
            assert n == len(libs)
            assert all(g() == 1 for _, g in libs)
        assert [g() for _, g in libs] == before


def test_single_robot_and_permutation_equivariance():
    u, info = CentroidMPC(1).solve(np.array([[3.0, 4.0, 0.3, 0.0, 0.0, 0.0]]), np.zeros(2))
    assert u.shape == (1, 3) and info["status"] == "optimal" and info["min_distance"] == np.inf
    states, goal = spawn(3, 5)
    perm = np.array([2, 0, 1])
    u1, _ = CentroidMPC(3).solve(states, goal)
    u2, _ = CentroidMPC(3).solve(states[perm], goal)
    np.testing.assert_allclose(u2, u1[perm], atol=1e-4 * max(1.0, np.abs(u1).max()))


@pytest.mark.parametrize("yaw_mode", ["fixed", "exact"])
def test_far_yaw_reference_respects_the_yaw_rate_bound(yaw_mode):
    states, goal = spawn(2, 4)
    ctrl = CentroidMPC(2, yaw_mode=yaw_mode)
    target = states[:, 2] + np.array([3.0, -2.5])       # rad: needs > 1 s at 1.5 rad/s
    _, info = ctrl.solve(states, goal, yaw_ref=target)
    assert info["status"] in ("optimal", "iteration_limit") and not info["fallback"]
    w = info["x_plan"][1:, :, 5]
    assert np.all(np.abs(w) <= 1.5 + 1e-6)
    assert np.all(np.sign(w[5]) == np.sign(target - states[:, 2]))    # turning towards the target
    # 2 pi away is the same heading as the default reference (the measured yaw): same plan
    u1, _ = CentroidMPC(2, yaw_mode=yaw_mode).solve(states, goal, yaw_ref=states[:, 2] + 2 * np.pi)
    u2, _ = CentroidMPC(2, yaw_mode=yaw_mode).solve(states, goal)
    np.testing.assert_allclose(u1, u2, atol=1e-6 * max(1.0, np.abs(u2).max()))


def test_paper_formulation_single_solve_is_feasible():
    states, goal = spawn(2, 0)
    ctrl = CentroidMPC(2, paper_formulation=True)
    u, info = ctrl.solve(states, goal)
    assert info["n_vars"] == 2 * 3 * 30 and info["n_cons"] == 2 * 3 * 2 * 30 + 30
    assert info["status"] in ("optimal", "iteration_limit") and info["max_violation"] <= 1e-3
    assert info["x_plan"].shape == (31, 2, 6) and info["u_plan"].shape == (30, 2, 3)
    np.testing.assert_allclose(info["u_plan"][0], u)
    np.testing.assert_allclose(info["v_body_next"], body_velocity(step(states, u, ctrl.dt)))


@pytest.mark.parametrize("states,goal,match", [
    (np.zeros((3, 6)), np.zeros(2), r"states must have shape \(n_robots=2, 6\)"),
    (np.zeros((2, 5)), np.zeros(2), r"states must have shape"),
    (np.zeros(12), np.zeros(2), r"states must have shape"),
    (np.array([[0, 0, 0, 0, 0, 0], [5, 0, np.nan, 0, 0, 0]], float), np.zeros(2), "states must be finite"),
    (np.array([[0, 0, 0, 0, 0, 0], [5, 0, 0, 0, 0, 0]], float), np.zeros(3), r"goal must have shape \(2,\)"),
    (np.array([[0, 0, 0, 0, 0, 0], [5, 0, 0, 0, 0, 0]], float), np.array([np.inf, 0]), "goal must be finite"),
    (np.zeros((2, 6)), np.zeros(2), "coincide"),
])
def test_bad_input_raises(states, goal, match):
    with pytest.raises(ValueError, match=match):
        CentroidMPC(2).solve(states, goal)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="n_robots"):
        CentroidMPC(0)
    with pytest.raises(ValueError, match="fallback"):
        CentroidMPC(2, fallback="brake")
    with pytest.raises(ValueError, match="yaw_mode"):
        CentroidMPC(2, yaw_mode="approx")
    with pytest.raises(ValueError, match="n_blocks"):
        CentroidMPC(2, n_blocks=31)
    with pytest.raises(ValueError, match="n_blocks"):
        CentroidMPC(2, n_blocks=[10, 10])
    with pytest.raises(ValueError, match="yaw_ref"):
        CentroidMPC(2).solve(np.array([[0, 0, 0, 0, 0, 0], [5, 0, 0, 0, 0, 0]], float), np.zeros(2),
                             yaw_ref=np.zeros(3))


def test_overlapping_start_is_reported_and_relaxed():
    st = np.zeros((3, 6))
    st[:, 0] = [0.0, 1.0, 6.0]                     # robots 0 and 1 are 1.0 m apart (< 1.6 m)
    st[0, 3], st[1, 3] = 1.0, -1.0                # and closing
    u, info = CentroidMPC(3).solve(st, np.array([10.0, 0.0]))
    assert info["status"].startswith("infeasible_start:")
    assert info["relaxed_pairs"] == [(0, 1)]
    d01 = np.linalg.norm(info["x_plan"][1:, 0, :2] - info["x_plan"][1:, 1, :2], axis=1)
    t = np.arange(1, 31) / 30
    assert np.all(d01 >= np.minimum(1.6, 1.0 + 0.3 * t) - 1e-3)   # separating at >= recover_speed
    assert info["max_violation"] <= 1e-3          # measured against the relaxed distance


def test_own_check_flags_a_bad_solver_answer(monkeypatch):
    # If SLSQP returned a plan that violates the constraints, solve() must say so.
    ctrl = CentroidMPC(2, max_rounds=1)
    st = np.zeros((2, 6))
    st[1, 0] = 2.0
    bad = np.zeros(ctrl.R * ctrl.d * ctrl.B)
    bad[0] = 3.0                                   # robot 0 jumps to +3 m/s in x: too fast, and into robot 1

    class Res:
        x, nit, status, message, fun = bad, 1, 0, "Optimization terminated successfully", 0.0

    monkeypatch.setattr(ctrl, "_slsqp", lambda z0, p, rows, maxiter: (bad.copy(), Res))
    st[0, 3] = 0.5
    u, info = ctrl.solve(st, np.zeros(2))
    assert info["status"] == "constraint_violation"
    assert info["max_violation"] >= 0.9
    assert info["fallback"]                        # the stop command, not the bad plan
    np.testing.assert_allclose(step(st, u, ctrl.dt)[:, 3:], 0.0, atol=1e-12)
    ctrl2 = CentroidMPC(2, max_rounds=1, fallback="none")
    monkeypatch.setattr(ctrl2, "_slsqp", lambda z0, p, rows, maxiter: (bad.copy(), Res))
    u2, info2 = ctrl2.solve(st, np.zeros(2))
    assert info2["status"] == "constraint_violation" and not info2["fallback"]
    np.testing.assert_allclose(u2, info2["u_plan"][0])


def test_check_plan_measures_violations():
    ctrl = CentroidMPC(2)
    x = np.zeros((31, 2, 6))
    x[:, 1, 0] = 1.5                               # 0.1 m too close
    viol, dmin = ctrl.check_plan(x)
    assert viol == pytest.approx(0.1) and dmin == pytest.approx(1.5)
    x[:, 1, 0] = 5.0
    x[5, 0, 4] = 1.3                               # yaw 0: body vy = world vy = 1.3 > 1
    viol, _ = ctrl.check_plan(x)
    assert viol == pytest.approx(0.3)
    assert pairwise_distances(x[:, :, :2]).shape == (31, 1)


# ---- the config: one dataclass, keyword options, no shared arrays, no silent overrides
def test_editing_one_controllers_weights_leaves_every_other_alone():
    first = CentroidMPC(2)
    first.W_x[2] = 0.0                             # in-place edits of one controller's arrays
    first.W_u[:] = 1.0
    first.v_max[0] = 0.5
    later = CentroidMPC(2)
    np.testing.assert_array_equal(later.W_x, [0.0, 0.0, 10.0, 0.04, 0.04, 0.04])
    np.testing.assert_array_equal(later.W_u, [1e-5, 1e-5, 0.01])
    np.testing.assert_array_equal(later.v_max, V_MAX)
    assert first.config.W_x[2] == 10.0 and MPCConfig().W_x[2] == 10.0
    mine = np.array([0.0, 0.0, 5.0, 1.0, 1.0, 1.0])
    ctrl = CentroidMPC(2, W_x=mine)
    mine[2] = -1.0                                 # the caller's array is copied, not kept
    assert ctrl.W_x[2] == 5.0


def test_config_and_keyword_options_build_the_same_controller():
    states, goal = spawn(2, 0)
    u_kw, i_kw = CentroidMPC(2, maxiter=50, rho=0.9).solve(states, goal)
    cfg = MPCConfig(maxiter=50, rho=0.9)
    u_cfg, i_cfg = CentroidMPC(2, cfg).solve(states, goal)
    np.testing.assert_array_equal(u_kw, u_cfg)
    np.testing.assert_array_equal(i_kw["x_plan"], i_cfg["x_plan"])
    over = CentroidMPC(2, cfg, maxiter=7)          # keyword options replace fields of a config
    assert over.maxiter == 7 and over.rho == 0.9 and cfg.maxiter == 50
    assert CentroidMPC(2).config == MPCConfig()


@pytest.mark.parametrize("options,error,match", [
    (dict(maxiterations=5), TypeError, "maxiterations"),
    (dict(W_x=(1.0, 2.0)), ValueError, r"W_x must be 6 finite numbers >= 0, got \(1.0, 2.0\)"),
    (dict(v_max=(2.0, 0.0, 1.5)), ValueError, "v_max must be 3 finite numbers > 0"),
    (dict(dt=0.0), ValueError, "dt must be a finite number > 0, got 0.0"),
    (dict(maxiter=2.5), ValueError, "maxiter must be a positive integer, got 2.5"),
    (dict(active_margin=float("nan")), ValueError, "active_margin"),
    (dict(pair_radius=-1.0), ValueError, "pair_radius"),
])
def test_bad_options_raise_naming_the_option(options, error, match):
    with pytest.raises(error, match=match):
        CentroidMPC(2, **options)


@pytest.mark.parametrize("option", [dict(yaw_mode="fixed"), dict(n_blocks=5), dict(maxiter=30),
                                    dict(active_margin=0.3)])
def test_paper_formulation_refuses_options_it_would_override(option):
    (name, value), = option.items()
    with pytest.raises(ValueError, match=rf"paper_formulation=True .* conflicts with {name}={value!r}"):
        CentroidMPC(2, paper_formulation=True, **option)


def test_paper_formulation_accepts_the_values_it_sets_and_other_options():
    ctrl = CentroidMPC(2, paper_formulation=True, yaw_mode="exact", n_blocks=30, maxiter=100, rho=0.9)
    c = ctrl.config
    assert (c.n_blocks, c.yaw_mode, c.maxiter, c.active_margin, c.rho) == (30, "exact", 100, np.inf, 0.9)
    assert ctrl.B == 30 and ctrl.d == 3
    assert MPCConfig.paper(N=20).n_blocks == 20
    with pytest.raises(ValueError, match="not both"):
        CentroidMPC(2, MPCConfig(), paper_formulation=True)


def test_iteration_limit_is_explained_in_the_status_message():
    # One SLSQP iteration per round cannot converge from the cold start: exit status 9.
    states, goal = spawn(2, 0)
    u, info = CentroidMPC(2, maxiter=1).solve(states, goal)
    assert info["slsqp_status"] == 9 and info["status"] == "iteration_limit" and not info["fallback"]
    msg = info["status_message"]
    assert "exit 9" in msg and "maxiter=1" in msg and "meets every constraint" in msg
    np.testing.assert_array_equal(u, info["u_plan"][0])       # the capped but feasible plan is used
    _, ok = CentroidMPC(2).solve(states, goal)
    assert ok["status"] == "optimal" and "converged" in ok["status_message"]


def test_rejected_plan_and_relaxed_pairs_are_explained(monkeypatch):
    ctrl = CentroidMPC(2, max_rounds=1)
    bad = np.zeros(ctrl.R * ctrl.d * ctrl.B)
    bad[0] = 3.0                                   # too fast, and into robot 1

    class Res:
        x, nit, status, message, fun = bad, 30, 9, "Iteration limit reached", 0.0

    monkeypatch.setattr(ctrl, "_slsqp", lambda z0, p, rows, maxiter: (bad.copy(), Res))
    st = np.zeros((2, 6))
    st[1, 0] = 1.2                                 # already closer than 1.6 m
    _, info = ctrl.solve(st, np.zeros(2))
    assert info["status"] == "infeasible_start:constraint_violation" and info["fallback"]
    msg = info["status_message"]
    assert "pairs [(0, 1)] closer than 2 rho" in msg and "exit 9" in msg
    assert "violates a constraint" in msg and "stop command" in msg
