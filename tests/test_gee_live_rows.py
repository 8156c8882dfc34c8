"""The encoders' live-rows path equals the dense computation it replaces.

With padding in the batch, ``GlobalEntityEncoder`` runs its MLP only on the
real entities (gathered entity-major) and pools from a -inf-padded layout;
the dense computation runs the MLP on every slot and pools with
``MaskedMaxPool``. Both are computed here on the same batch, in float64:
outputs and input gradients agree to 1e-12 relative (bit for bit where the
BLAS treats rows independently of their count, as on the machines this was
written on), parameter gradients to 1e-12 (their sums run over the rows in
another order and without the zero rows of the padding), padding gets exactly
zero gradient, and ties split the gradient as in ``MaskedMaxPool``.
"""

import numpy as np
import pytest

from gee import ActorCritic, GlobalEntityEncoder, MaskedMaxPool

RTOL = 1e-12


def dense_reference(enc, x, mask, dg):
    """The dense computation: MLP on all B*K slots, MaskedMaxPool; -> g, dx, grads."""
    B, K, d = x.shape
    pool = MaskedMaxPool()
    enc.zero_grad()
    h = enc.mlp.forward(x.reshape(B * K, d)).reshape(B, K, enc.out_dim)
    g = pool.forward(h, mask)
    dx = enc.mlp.backward(pool.backward(dg).reshape(B * K, enc.out_dim)).reshape(B, K, d)
    return g, dx, {k: v.copy() for k, v in enc.grads.items()}


def live_rows(enc, x, mask, dg):
    enc.zero_grad()
    g = enc.forward(x, mask)
    dx = enc.backward(dg)
    return g, dx, {k: v.copy() for k, v in enc.grads.items()}


def padded_batch(rng, B=40, K=6, d=5):
    x = rng.standard_normal((B, K, d))
    mask = rng.random((B, K)) < 0.55
    mask[0] = False                      # an agent that sees no entity of this category
    mask[1] = True                       # one with every slot real
    mask[2, 1:] = False                  # one real entity only
    x[~mask] = 100 * rng.standard_normal((int((~mask).sum()), d))   # large finite junk in the padding
    return x, mask


def assert_close(a, b):
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("activation", ["elu", "tanh", "relu"])
def test_live_rows_equal_the_dense_computation(activation):
    rng = np.random.default_rng(0)
    enc = GlobalEntityEncoder(5, hidden=(16, 8), out_dim=7, activation=activation, seed=1)
    x, mask = padded_batch(rng)
    dg = rng.standard_normal((x.shape[0], 7))
    g, dx, grads = live_rows(enc, x, mask, dg)
    assert enc._rows is not None                           # the live-rows path ran
    g_ref, dx_ref, grads_ref = dense_reference(enc, x, mask, dg)
    assert_close(g, g_ref)
    np.testing.assert_array_equal(g[0], 0)                 # empty row pools to zero
    assert_close(dx, dx_ref)
    assert np.all(dx[~mask] == 0)                          # padding: exactly no gradient
    assert np.all(dx[0] == 0)
    for k in grads:
        assert_close(grads[k], grads_ref[k])


def test_live_rows_split_ties_like_the_dense_pool():
    rng = np.random.default_rng(1)
    enc = GlobalEntityEncoder(3, hidden=(8,), out_dim=4, seed=2)
    x, mask = padded_batch(rng, B=12, K=5, d=3)
    x[:, 3] = x[:, 1]                                      # exact duplicates: ties in every channel
    mask[:, 1] = mask[:, 3] = True
    mask[0] = False
    dg = rng.standard_normal((12, 4))
    g, dx, grads = live_rows(enc, x, mask, dg)
    g_ref, dx_ref, grads_ref = dense_reference(enc, x, mask, dg)
    np.testing.assert_array_equal(g, g_ref)                # the max is exact; duplicates give equal rows
    np.testing.assert_array_equal(dx[:, 1], dx[:, 3])      # tied entities share the gradient evenly
    assert_close(dx, dx_ref)
    for k in grads:
        assert_close(grads[k], grads_ref[k])


def test_every_slot_padding_pools_to_zero_with_zero_gradients():
    enc = GlobalEntityEncoder(4, seed=0)
    x = np.random.default_rng(2).standard_normal((6, 3, 4))
    mask = np.zeros((6, 3), bool)
    enc.zero_grad()
    np.testing.assert_array_equal(enc.forward(x, mask), np.zeros((6, enc.out_dim)))
    np.testing.assert_array_equal(enc.backward(np.ones((6, enc.out_dim))), np.zeros_like(x))
    assert all(np.all(g == 0) for g in enc.grads.values())


def test_all_real_batches_keep_the_dense_path_bit_for_bit():
    rng = np.random.default_rng(3)
    enc = GlobalEntityEncoder(5, seed=0)
    x = rng.standard_normal((20, 4, 5))
    mask = np.ones((20, 4), bool)
    dg = rng.standard_normal((20, enc.out_dim))
    g, dx, grads = live_rows(enc, x, mask, dg)
    assert enc._rows is None
    g_ref, dx_ref, grads_ref = dense_reference(enc, x, mask, dg)
    np.testing.assert_array_equal(g, g_ref)
    np.testing.assert_array_equal(dx, dx_ref)
    for k in grads:
        np.testing.assert_array_equal(grads[k], grads_ref[k])


@pytest.mark.parametrize("encoder", ["gee", "concat"])
def test_training_backward_without_input_gradients_gives_the_same_parameter_gradients(encoder):
    """input_grads=False computes only the encoder columns of dL/dfeatures in the heads' first layers."""
    rng = np.random.default_rng(4)
    ac = ActorCritic(9, {"neighbors": 5, "goals": 3}, 2, encoder=encoder, max_entities=6, seed=0)
    obs = {"local": rng.standard_normal((30, 9))}
    for c, d in (("neighbors", 5), ("goals", 3)):
        obs[c], obs[c + "_mask"] = padded_batch(rng, B=30, K=6, d=d)
    up = {"alpha": rng.standard_normal((30, 2)), "beta": rng.standard_normal((30, 2)),
          "value": rng.standard_normal(30)}
    grads = []
    for input_grads in (True, False):
        ac.zero_grad()
        ac.forward(obs)
        out = ac.backward(up, input_grads=input_grads)
        assert (out is None) == (not input_grads)
        grads.append({k: v.copy() for k, v in ac.grads.items()})
    for k in grads[0]:
        assert_close(grads[1][k], grads[0][k])
