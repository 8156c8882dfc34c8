"""The Beta distribution as a bounded action distribution (docs/translation.md, "Beta-PPO").

The policy outputs, per action dimension, the two shape parameters
``alpha = softplus(z_a) + 1`` and ``beta = softplus(z_b) + 1`` (both > 1, so
the density is unimodal). A sample ``x ~ Beta(alpha, beta)`` lives in (0, 1)
and is scaled linearly to the action bounds ``u = low + (high - low) * x``.
The deterministic action is the mean ``alpha / (alpha + beta)``.

Everything here is elementwise over arrays that broadcast together; sums over
the action dimension are the caller's business (``rl/ppo.py``). All maths is
done in float64 whatever the input dtype, because digamma differences such as
``psi(a) - psi(a + b)`` lose digits quickly in float32.

Formulas (``B`` the beta function, ``psi`` digamma, ``psi1`` trigamma; derived
in notebooks/02_beta_ppo.py):

    log p(x)        = (a-1) log x + (b-1) log(1-x) - log B(a, b)
    d log p / da    = log x     - psi(a) + psi(a+b)
    d log p / db    = log(1-x)  - psi(b) + psi(a+b)
    H(a, b)         = log B(a,b) - (a-1) psi(a) - (b-1) psi(b) + (a+b-2) psi(a+b)
    dH / da         = -(a-1) psi1(a) + (a+b-2) psi1(a+b)
    dH / db         = -(b-1) psi1(b) + (a+b-2) psi1(a+b)
    KL(p1 || p2)    = log B(a2,b2) - log B(a1,b1) + (a1-a2) psi(a1) + (b1-b2) psi(b1)
                      + (a2-a1+b2-b1) psi(a1+b1)

Support edges: ``log_prob`` clamps ``x`` to ``[EPS, 1 - EPS]`` (``EPS = 1e-6``)
before taking logarithms, and ``sample`` returns clamped samples, so the
action a robot executes is exactly the one whose log-probability PPO uses.
For the scaled action ``u`` the density picks up the log-Jacobian
``-log(high - low)`` per dimension (``log_prob_scaled``); it is a constant, so
it cancels in PPO's probability ratio but matters for reported log-likelihoods
and entropies in action units.
"""

from __future__ import annotations

import numpy as np
from scipy.special import betaln, digamma

EPS = 1e-6  # clamp of x to [EPS, 1 - EPS] inside log_prob and sample


def _f64(*arrays):
    return tuple(np.asarray(a, dtype=np.float64) for a in arrays)


def _check_shape_params(a, b):
    if not (np.all(a > 0) and np.all(b > 0)):
        raise ValueError(f"alpha and beta must be > 0 (got min alpha {np.min(a)}, min beta {np.min(b)})")


def clamp(x):
    """Clamp samples to the open support used everywhere: ``[EPS, 1 - EPS]``; same shape."""
    return np.clip(np.asarray(x, dtype=np.float64), EPS, 1.0 - EPS)


def sample(a, b, rng: np.random.Generator):
    """Draw ``x ~ Beta(a, b)`` elementwise, clamped to ``[EPS, 1-EPS]``.

    a, b: arrays (...,) > 0; rng: ``np.random.default_rng(...)``. Returns (...,) float64.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy Generator (np.random.default_rng), got {type(rng).__name__}")
    a, b = _f64(a, b)
    _check_shape_params(a, b)
    return clamp(rng.beta(a, b))


def mean(a, b):
    """Mean ``a / (a + b)`` in (0, 1): the deterministic action. Shape of the broadcast."""
    a, b = _f64(a, b)
    return a / (a + b)


def log_prob(x, a, b):
    """Log-density of Beta(a, b) at ``x`` (clamped to ``[EPS, 1-EPS]``), elementwise."""
    x, a, b = _f64(x, a, b)
    x = clamp(x)
    return (a - 1.0) * np.log(x) + (b - 1.0) * np.log1p(-x) - betaln(a, b)


def log_prob_grad(x, a, b):
    """Gradient of ``log_prob(x, a, b)`` w.r.t. ``(a, b)``: two arrays of the broadcast shape."""
    x, a, b = _f64(x, a, b)
    x = clamp(x)
    psi_ab = digamma(a + b)
    return np.log(x) - digamma(a) + psi_ab, np.log1p(-x) - digamma(b) + psi_ab


def entropy(a, b):
    """Differential entropy of Beta(a, b) on (0, 1), in nats, elementwise."""
    a, b = _f64(a, b)
    return (betaln(a, b) - (a - 1.0) * digamma(a) - (b - 1.0) * digamma(b)
            + (a + b - 2.0) * digamma(a + b))


def trigamma(x):
    """``psi1(x) = d^2 log Gamma(x) / dx^2 = sum_{k>=0} 1 / (x + k)^2`` for ``x > 0``, elementwise, float64.

    The recurrence ``psi1(x) = 1 / x^2 + psi1(x + 1)`` carries every ``x``
    to ``x + n >= 12`` (``n <= 12`` steps), where the asymptotic series
    ``1/x + 1/(2x^2) + sum_k B_2k / x^(2k+1)`` (Bernoulli numbers up to
    ``B_14``; the first omitted term is below 4e-18 relative there) is
    summed; then the recurrence's terms are added (NaN for
    ``x <= 0``). Agrees with
    ``scipy.special.polygamma(1, x)`` to a few ulps (tests/test_rl_beta.py)
    at a tenth of its cost: scipy's Hurwitz zeta took ~0.7 us per element
    here, a third of a PPO minibatch's loss.
    """
    x = np.asarray(x, dtype=np.float64)
    x = np.where(x > 0, x, np.nan)                      # NaN outside the domain (and for NaN)
    n = np.maximum(np.ceil(12.0 - x), 0.0)              # recurrence steps to reach x + n >= 12 (<= 12)
    y = x + n
    t = 1.0 / y
    t2 = t * t
    out = t + 0.5 * t2 + t * t2 * (1 / 6 - t2 * (1 / 30 - t2 * (1 / 42 - t2 * (1 / 30 - t2 * (
        5 / 66 - t2 * (691 / 2730 - t2 * (7 / 6)))))))
    k = _SHIFTS.reshape((12,) + (1,) * x.ndim)          # leading axis: k = 0..11
    terms = k + x
    terms *= terms
    np.divide(k < n, terms, out=terms)                  # 1 / (x + k)^2 for k < n, else 0
    return out + terms[::-1].sum(axis=0)                # smallest terms first


_SHIFTS = np.arange(12.0)


def entropy_grad(a, b):
    """Gradient of ``entropy(a, b)`` w.r.t. ``(a, b)`` (uses :func:`trigamma`)."""
    a, b = _f64(a, b)
    t_ab = (a + b - 2.0) * trigamma(a + b)
    return -(a - 1.0) * trigamma(a) + t_ab, -(b - 1.0) * trigamma(b) + t_ab


def loss_terms(x, a, b):
    """``log_prob``, ``log_prob_grad``, ``entropy`` and ``entropy_grad`` in one pass, sharing
    the special functions (one betaln, three digammas, three trigammas instead of
    twice as many); bit for bit the values of the four functions (tests/test_rl_beta.py).

    Returns ``(logp, (dlogp_da, dlogp_db), H, (dH_da, dH_db))``, all of the broadcast shape.
    """
    x, a, b = _f64(x, a, b)
    x = clamp(x)
    ab = a + b
    lnb = betaln(a, b)
    psi_a, psi_b, psi_ab = digamma(a), digamma(b), digamma(ab)
    log_x, log_1mx = np.log(x), np.log1p(-x)
    am1, bm1 = a - 1.0, b - 1.0
    logp = am1 * log_x + bm1 * log_1mx - lnb
    grad = (log_x - psi_a + psi_ab, log_1mx - psi_b + psi_ab)
    abm2 = ab - 2.0
    ent = lnb - am1 * psi_a - bm1 * psi_b + abm2 * psi_ab
    t_ab = abm2 * trigamma(ab)
    ent_grad = (-am1 * trigamma(a) + t_ab, -bm1 * trigamma(b) + t_ab)
    return logp, grad, ent, ent_grad


def kl(a1, b1, a2, b2):
    """KL divergence ``KL(Beta(a1, b1) || Beta(a2, b2))`` >= 0, elementwise, in nats."""
    a1, b1, a2, b2 = _f64(a1, b1, a2, b2)
    return (betaln(a2, b2) - betaln(a1, b1) + (a1 - a2) * digamma(a1) + (b1 - b2) * digamma(b1)
            + (a2 - a1 + b2 - b1) * digamma(a1 + b1))


# --- linear scaling to the action bounds --------------------------------------------------

def _check_bounds(low, high):
    low, high = _f64(low, high)
    if low.shape != high.shape or not np.all(high > low) or not np.all(np.isfinite(low) & np.isfinite(high)):
        raise ValueError(f"action bounds must be finite with high > low elementwise, got low={low}, high={high}")
    return low, high


def scale(x, low, high):
    """Map ``x`` in (0, 1) to ``u = low + (high - low) * x``; low, high (m,) broadcast on the last axis."""
    low, high = _check_bounds(low, high)
    return low + (high - low) * np.asarray(x, dtype=np.float64)


def unscale(u, low, high):
    """Inverse of ``scale``: ``x = (u - low) / (high - low)``."""
    low, high = _check_bounds(low, high)
    return (np.asarray(u, dtype=np.float64) - low) / (high - low)


def log_prob_scaled(u, a, b, low, high):
    """Log-density of the scaled action ``u`` per dimension: ``log_prob(x) - log(high - low)``."""
    low, high = _check_bounds(low, high)
    return log_prob(unscale(u, low, high), a, b) - np.log(high - low)


def entropy_scaled(a, b, low, high):
    """Entropy of the scaled action per dimension: ``entropy(a, b) + log(high - low)``."""
    low, high = _check_bounds(low, high)
    return entropy(a, b) + np.log(high - low)
