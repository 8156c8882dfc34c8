"""rl.beta against scipy.stats.beta and against finite differences."""

import numpy as np
import pytest
import scipy.integrate
import scipy.stats as st

from rl import beta

# Shapes from the edge of the policy's range (alpha, beta -> 1) to very peaked.
A = np.array([1.0, 1.0001, 1.5, 3.0, 50.0, 1e3, 1e4, 1e5, 2.0])
B = np.array([1.0, 500.0, 7.0, 2.0, 80.0, 2e3, 1e4, 3e4, 1e5])
XS = [1e-6, 1e-4, 1e-2, 0.3, 0.5, 0.77, 1 - 1e-2, 1 - 1e-4, 1 - 1e-6]


def _err(a, ref):
    """Relative error with an absolute floor of 1 (values near 0 compared absolutely)."""
    return float(np.max(np.abs(np.asarray(a) - ref) / np.maximum(1.0, np.abs(ref))))


@pytest.mark.parametrize("x", XS)
def test_log_prob_matches_scipy(x):
    assert _err(beta.log_prob(x, A, B), st.beta.logpdf(x, A, B)) <= 1e-10


def test_entropy_and_mean_match_scipy():
    assert _err(beta.entropy(A, B), st.beta.entropy(A, B)) <= 1e-10
    assert _err(beta.mean(A, B), st.beta.mean(A, B)) <= 1e-14


def _fd(f, a, b, rel_h=3e-3):
    """Five-point centred differences w.r.t. a and b, step relative to the value.

    For peaked shapes (b = 1e5) log p and H are differences of terms ~1e6, so
    each evaluation carries ~1e-10 of rounding; the fourth-order stencil lets
    the step be large enough for that noise to stay below 1e-8 after dividing
    by h, with truncation error O(h^4) ~ 1e-10.
    """
    def d5(g, v, h):
        return (-g(v + 2 * h) + 8 * g(v + h) - 8 * g(v - h) + g(v - 2 * h)) / (12 * h)
    ha, hb = rel_h * np.maximum(1.0, a), rel_h * np.maximum(1.0, b)
    return d5(lambda v: f(v, b), a, ha), d5(lambda v: f(a, v), b, hb)


@pytest.mark.parametrize("x", XS)
def test_log_prob_grad_matches_finite_differences(x):
    ga, gb = beta.log_prob_grad(x, A, B)
    na, nb = _fd(lambda a, b: beta.log_prob(x, a, b), A, B)
    assert _err(ga, na) <= 1e-7 and _err(gb, nb) <= 1e-7


def test_entropy_grad_matches_finite_differences():
    ga, gb = beta.entropy_grad(A, B)
    na, nb = _fd(beta.entropy, A, B)
    assert _err(ga, na) <= 1e-7 and _err(gb, nb) <= 1e-7


def test_entropy_grad_is_not_trivially_small():
    # Guard against a check that passes because both sides are ~0.
    ga, gb = beta.entropy_grad(np.array([1.5, 3.0]), np.array([7.0, 2.0]))
    assert np.all(np.abs(ga) > 1e-2) and np.all(np.abs(gb) > 1e-2)


def test_kl_closed_form_matches_numerical_integration():
    for a1, b1, a2, b2 in [(2.0, 3.0, 1.5, 1.2), (1.0, 1.0, 4.0, 2.0), (30.0, 10.0, 25.0, 12.0)]:
        p, q = st.beta(a1, b1), st.beta(a2, b2)
        ref, _ = scipy.integrate.quad(lambda x: p.pdf(x) * (p.logpdf(x) - q.logpdf(x)), 0, 1,
                                      epsabs=1e-13, epsrel=1e-12, limit=200)
        assert abs(beta.kl(a1, b1, a2, b2) - ref) <= 1e-9
    assert beta.kl(3.0, 4.0, 3.0, 4.0) == 0.0
    rng = np.random.default_rng(0)
    a1, b1, a2, b2 = 1 + 10 * rng.random((4, 100))
    assert np.all(beta.kl(a1, b1, a2, b2) >= 0)


def test_clamp_at_support_edges():
    a, b = np.array([1.3, 4.0]), np.array([2.0, 1.1])
    for edge, inner in ((0.0, beta.EPS), (1.0, 1 - beta.EPS), (-0.5, beta.EPS), (1.5, 1 - beta.EPS)):
        np.testing.assert_array_equal(beta.log_prob(edge, a, b), beta.log_prob(inner, a, b))
        for g, gi in zip(beta.log_prob_grad(edge, a, b), beta.log_prob_grad(inner, a, b)):
            np.testing.assert_array_equal(g, gi)
    assert np.all(np.isfinite(beta.log_prob(0.0, a, b)))


def test_sample_is_clamped_reproducible_and_has_the_right_mean():
    a = np.array([1.0, 2.0, 30.0])
    b = np.array([1e4, 5.0, 1.0])  # first column puts mass right at the edge 0
    x1 = beta.sample(np.broadcast_to(a, (20000, 3)), np.broadcast_to(b, (20000, 3)), np.random.default_rng(3))
    x2 = beta.sample(np.broadcast_to(a, (20000, 3)), np.broadcast_to(b, (20000, 3)), np.random.default_rng(3))
    np.testing.assert_array_equal(x1, x2)
    assert x1.min() >= beta.EPS and x1.max() <= 1 - beta.EPS
    # Standard error of the mean < 0.003 for every column; 5 sigma band.
    np.testing.assert_allclose(x1[:, 1:].mean(axis=0), beta.mean(a, b)[1:], atol=0.01)
    assert (x1[:, 0] == beta.EPS).mean() > 0.01  # the clamp is active here


def test_scaling_and_log_jacobian_match_scipy_loc_scale():
    low, high = np.array([-2.0, -1.0, -1.5]), np.array([2.0, 1.0, 1.5])
    a, b = np.array([1.5, 3.0, 2.2]), np.array([2.5, 1.2, 2.2])
    x = np.array([0.2, 0.9, 0.5])
    u = beta.scale(x, low, high)
    np.testing.assert_allclose(beta.unscale(u, low, high), x, rtol=0, atol=1e-15)
    ref = st.beta.logpdf(u, a, b, loc=low, scale=high - low)
    assert _err(beta.log_prob_scaled(u, a, b, low, high), ref) <= 1e-10
    ref_h = st.beta.entropy(a, b, loc=low, scale=high - low)
    assert _err(beta.entropy_scaled(a, b, low, high), ref_h) <= 1e-10
    np.testing.assert_allclose(beta.scale(beta.mean(a, b), low, high), st.beta.mean(a, b, loc=low, scale=high - low))


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="alpha and beta must be > 0"):
        beta.sample(np.array([0.0]), np.array([1.0]), np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng"):
        beta.sample(np.array([1.0]), np.array([1.0]), 0)
    with pytest.raises(ValueError, match="high > low"):
        beta.scale(0.5, np.array([1.0]), np.array([1.0]))


def _complex_step(f, a, b, h=1e-30):
    """d f / d a and d f / d b by the complex step: Im f(v + i h) / h (no cancellation at all)."""
    return np.imag(f(a + 1j * h, b)) / h, np.imag(f(a, b + 1j * h)) / h


def _log_prob_ref(x, a, b):
    from scipy.special import loggamma
    return (a - 1) * np.log(x) + (b - 1) * np.log1p(-x) - (loggamma(a) + loggamma(b) - loggamma(a + b))


def _entropy_ref(a, b):
    from scipy.special import loggamma, psi
    return (loggamma(a) + loggamma(b) - loggamma(a + b) - (a - 1) * psi(a) - (b - 1) * psi(b)
            + (a + b - 2) * psi(a + b))


@pytest.mark.parametrize("x", [1e-4, 0.3, 0.5, 1 - 1e-4])
def test_log_prob_grad_relative_to_complex_step(x):
    # Relative (with only a 1e-14 floor): holds for the tiny gradients of very
    # peaked shapes, where the finite-difference check above is nearly absolute.
    ga, gb = beta.log_prob_grad(x, A, B)
    ra, rb = _complex_step(lambda a, b: _log_prob_ref(x, a, b), A.astype(complex), B.astype(complex))
    for g, r in ((ga, ra), (gb, rb)):
        assert np.all(np.abs(g - r) <= 1e-6 * np.abs(r) + 1e-14), (g, r)


def test_entropy_grad_relative_to_complex_step():
    ga, gb = beta.entropy_grad(A, B)
    ra, rb = _complex_step(_entropy_ref, A.astype(complex), B.astype(complex))
    # relative 1e-6 with a 1e-14 floor: at alpha = beta = 1 the gradient is exactly 0
    assert np.all(np.abs(ga - ra) <= 1e-6 * np.abs(ra) + 1e-14), (ga, ra)
    assert np.all(np.abs(gb - rb) <= 1e-6 * np.abs(rb) + 1e-14), (gb, rb)


def test_trigamma_matches_scipy_to_a_few_ulps():
    from scipy.special import polygamma
    x = np.concatenate([np.geomspace(1e-3, 1e7, 4000), 1 + 30 * np.random.default_rng(0).random(2000),
                        [1.0, 2.0, 11.5, 12.0, 12.000001, 1e-8]])
    ref = polygamma(1, x)
    assert np.max(np.abs(beta.trigamma(x) - ref) / ref) <= 2e-15
    assert beta.trigamma(np.array([[3.0, 40.0]])).shape == (1, 2)
    assert np.all(np.isnan(beta.trigamma(np.array([0.0, -2.5, np.nan]))))


def test_loss_terms_are_the_four_functions_bit_for_bit():
    rng = np.random.default_rng(1)
    a, b = 1 + 20 * rng.random((50, 3)), 1 + 20 * rng.random((50, 3))
    x = np.concatenate([rng.random((48, 3)), np.zeros((1, 3)), np.ones((1, 3))])   # support edges clamp
    logp, (ga, gb), ent, (ha, hb) = beta.loss_terms(x, a, b)
    np.testing.assert_array_equal(logp, beta.log_prob(x, a, b))
    for got, ref in zip((ga, gb), beta.log_prob_grad(x, a, b)):
        np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(ent, beta.entropy(a, b))
    for got, ref in zip((ha, hb), beta.entropy_grad(a, b)):
        np.testing.assert_array_equal(got, ref)
