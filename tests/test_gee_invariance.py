"""Permutation invariance and padding invariance of the GEE, exactly.

What is exact and what is rounding (see the note at the top of gee/network.py):
- outputs and input gradients: bit for bit under any permutation of the
  entities at the sizes tested here (the per-entity matmul treats rows
  independently on this machine's BLAS for these row counts;
  test_blas_rows_are_position_independent checks that premise directly, so a
  BLAS that breaks it is reported there as a skip, and the exact checks
  fall back to rounding-level ones). OpenBLAS does not keep it on every CPU
  nor for every small row count (gee/network.py's note): there the GEE is
  invariant to rounding, not bit for bit;
- added masked padding changes the row count, and with it the BLAS blocking:
  outputs and input gradients agree to a few ulps (<= 1e-12 relative), and
  the padding rows get exactly zero gradient;
- parameter gradients: sums over entities in a different order, equal to a
  few ulps (<= 1e-12 relative).
"""

import numpy as np
import pytest

from gee import ActorCritic, GlobalEntityEncoder

GRAD_RTOL = 1e-12


def obs_batch(rng, B=64, K=8, d=20, L=30, dtype=np.float64):
    obs = {"local": rng.standard_normal((B, L)).astype(dtype)}
    for c in ("neighbors", "goals"):
        obs[c] = rng.standard_normal((B, K, d)).astype(dtype)
        m = rng.random((B, K)) < 0.8
        m[:, 0] = True
        obs[c + "_mask"] = m
    return obs


def run(ac, obs, up):
    ac.zero_grad()
    out = ac.forward(obs)
    dinp = ac.backward(up)
    return out, dinp, {k: v.copy() for k, v in ac.grads.items()}


def upstream(rng, B, m, dtype):
    return {"alpha": rng.standard_normal((B, m)).astype(dtype),
            "beta": rng.standard_normal((B, m)).astype(dtype),
            "value": rng.standard_normal(B).astype(dtype)}


def _rows(dtype):
    """4,096 matmul rows of 20 features, a (64, 20) weight and a permutation of the rows."""
    rng = np.random.default_rng(0)
    return (rng.standard_normal((4096, 20)).astype(dtype), rng.standard_normal((64, 20)).astype(dtype),
            rng.permutation(4096))


def blas_rows_are_position_independent(dtype) -> bool:
    """The premise of bit-exact invariance at this file's sizes: a matmul row's result does not depend
    on where the row sits (4,096 rows of 20 features), nor on how many rows follow it."""
    x, w, perm = _rows(dtype)
    return (np.array_equal((x @ w.T)[perm], x[perm] @ w.T)
            and np.array_equal((x @ w.T)[:1000], x[:1000] @ w.T))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_blas_rows_are_position_independent(dtype):
    # Not every OpenBLAS kernel keeps this: on one machine of 2026-12-21 float32 rows rounded by
    # position even here (float64 held). There the exact checks below become rounding-level
    # checks, and this test says so as a skip rather than failing the suite on a BLAS property.
    x, w, perm = _rows(dtype)                       # whatever the kernel, rows agree to rounding
    tol = 1e-12 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(x[perm] @ w.T, (x @ w.T)[perm], rtol=tol, atol=tol)
    if not blas_rows_are_position_independent(dtype):
        pytest.skip(f"this BLAS rounds {np.dtype(dtype).name} matmul rows by their position: "
                    "permutation invariance holds to rounding here, not bit for bit (gee/network.py)")


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_permuting_entities_changes_nothing(dtype):
    rng = np.random.default_rng(1)
    ac = ActorCritic(30, {"neighbors": 20, "goals": 20}, 3, seed=0, dtype=dtype)
    obs = obs_batch(rng, dtype=dtype)
    up = upstream(rng, 64, 3, dtype)
    out, dinp, grads = run(ac, obs, up)
    # a different random permutation of the entity axis for every agent
    perm = np.argsort(rng.random((64, 8)), axis=1)
    rows = np.arange(64)[:, None]
    pobs = dict(obs)
    for c in ("neighbors", "goals"):
        pobs[c] = obs[c][rows, perm]
        pobs[c + "_mask"] = obs[c + "_mask"][rows, perm]
    pout, pdinp, pgrads = run(ac, pobs, up)
    tol = GRAD_RTOL if dtype == np.float64 else 1e-5
    for k in out:       # always equal to rounding; bit for bit where the BLAS premise holds
        np.testing.assert_allclose(pout[k], out[k], rtol=tol, atol=tol * np.abs(out[k]).max())
    for c in ("neighbors", "goals"):
        np.testing.assert_allclose(pdinp[c], dinp[c][rows, perm], rtol=tol, atol=tol * np.abs(dinp[c]).max())
    if blas_rows_are_position_independent(dtype):
        for k in out:
            np.testing.assert_array_equal(out[k], pout[k])
        for c in ("neighbors", "goals"):
            np.testing.assert_array_equal(dinp[c][rows, perm], pdinp[c])
    for k in grads:
        np.testing.assert_allclose(pgrads[k], grads[k], rtol=tol, atol=tol * np.abs(grads[k]).max())


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_masked_padding_changes_nothing(dtype):
    rng = np.random.default_rng(2)
    ac = ActorCritic(30, {"neighbors": 20, "goals": 20}, 3, seed=0, dtype=dtype)
    obs = obs_batch(rng, dtype=dtype)
    up = upstream(rng, 64, 3, dtype)
    out, dinp, grads = run(ac, obs, up)
    padded = dict(obs)
    pad = 5
    for c in ("neighbors", "goals"):
        junk = (100 * rng.standard_normal((64, pad, 20))).astype(dtype)   # large finite junk
        padded[c] = np.concatenate([obs[c], junk], axis=1)
        padded[c + "_mask"] = np.concatenate([obs[c + "_mask"], np.zeros((64, pad), bool)], axis=1)
    pout, pdinp, pgrads = run(ac, padded, up)
    tol = GRAD_RTOL if dtype == np.float64 else 1e-5
    for k in out:
        np.testing.assert_allclose(pout[k], out[k], rtol=tol, atol=tol * np.abs(out[k]).max())
    for c in ("neighbors", "goals"):
        np.testing.assert_allclose(pdinp[c][:, :8], dinp[c], rtol=tol, atol=tol * np.abs(dinp[c]).max())
        assert np.all(pdinp[c][:, 8:] == 0)
    for k in grads:
        np.testing.assert_allclose(pgrads[k], grads[k], rtol=tol, atol=tol * np.abs(grads[k]).max())


def test_encoder_alone_is_invariant_and_sees_the_set():
    rng = np.random.default_rng(3)
    enc = GlobalEntityEncoder(4, seed=0)
    x = rng.standard_normal((10, 6, 4))
    m = np.ones((10, 6), bool)
    g = enc.forward(x, m)
    np.testing.assert_array_equal(g, enc.forward(x[:, ::-1], m))
    # not trivially constant: changing one entity changes the output
    x2 = x.copy()
    x2[:, 0] += 3.0
    assert not np.allclose(g, enc.forward(x2, m))
    # duplicating an entity does not change a max
    np.testing.assert_array_equal(g, enc.forward(np.concatenate([x, x[:, :1]], 1), np.ones((10, 7), bool)))
