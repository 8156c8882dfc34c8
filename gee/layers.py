"""The building blocks of the network: a parameter container, affine and
activation layers, the MLP made of them, and the masked max-pool.

Every layer follows the CS231n pattern: ``forward`` keeps what ``backward``
needs in ``self.cache``; ``backward(dout)`` returns the gradient w.r.t. the
layer's input and *accumulates* parameter gradients into ``self.grads``.
Nothing here is automatic: each backward carries a comment with the equation
it implements (notebook 01 derives them). ``gee/network.py`` builds the
encoders and the actor-critic from these pieces.

Conventions
-----------
- ``N`` rows, ``B`` batch (agents), ``K`` entities of one category, ``H``
  channels. Parameters are named and shaped as in PyTorch: ``"<i>.weight"``
  is ``(out, in)``, ``"<i>.bias"`` is ``(out,)``, where ``i`` is the module's
  index in an ``nn.Sequential`` of alternating Linear / activation modules
  (so ``0, 2, 4, ...``). A port loads ``params`` into ``torch.nn.Linear``
  layers unchanged.
- Parameter arrays are owned by the layers; every ``params`` dict holds
  references to them (an optimizer updating ``params[k]`` in place updates the
  layer). ``grads`` has the same keys, shapes and order (:class:`Module`).
"""

from __future__ import annotations

import functools
import math

import numpy as np


class Module:
    """A container of named parameters and their gradients (micrograd's ``Module``).

    ``params`` and ``grads`` are flat dicts with the same keys, in the same
    order; each ``grads[k]`` has the shape and dtype of ``params[k]``. A
    module owns its own arrays (:meth:`register_parameter`) and lists its
    children's arrays under a dotted prefix (:meth:`register_child`), so the
    outermost module's dicts reference every array of the tree, named as in
    PyTorch's ``state_dict``.
    """

    def __init__(self):
        self.params: dict[str, np.ndarray] = {}
        self.grads: dict[str, np.ndarray] = {}

    def register_parameter(self, name: str, value: np.ndarray) -> np.ndarray:
        """Own ``value`` as ``params[name]``, with a zero gradient ``grads[name]``; returns ``value``."""
        self.params[name] = value
        self.grads[name] = np.zeros_like(value)
        return value

    def register_child(self, prefix: str, child: "Module") -> "Module":
        """List ``child``'s arrays (references, not copies) as ``"<prefix>.<name>"``, in its order."""
        for k, v in child.params.items():
            self.params[f"{prefix}.{k}"] = v
            self.grads[f"{prefix}.{k}"] = child.grads[k]
        return child

    def zero_grad(self) -> None:
        """Set every gradient array to zero, in place."""
        for g in self.grads.values():
            g.fill(0)

    def n_params(self) -> int:
        """The number of scalar parameters."""
        return int(sum(v.size for v in self.params.values()))


# ----------------------------------------------------------------------------
# Layers
# ----------------------------------------------------------------------------

class Linear(Module):
    """Affine map ``y = x W^T + b`` on the last axis.

    Shapes: ``x (N, in)`` -> ``y (N, out)``; ``weight (out, in)``, ``bias (out,)``.
    Initialisation is PyTorch's default: ``U(-1/sqrt(in), 1/sqrt(in))`` for
    both, times ``init_scale`` (small for output heads).
    """

    def __init__(self, in_dim: int, out_dim: int, rng: np.random.Generator,
                 dtype=np.float64, init_scale: float = 1.0):
        super().__init__()
        bound = init_scale / math.sqrt(in_dim)
        self.register_parameter("weight", rng.uniform(-bound, bound, size=(out_dim, in_dim)).astype(dtype))
        self.register_parameter("bias", rng.uniform(-bound, bound, size=(out_dim,)).astype(dtype))
        self.cache = None

    def forward(self, x: np.ndarray) -> np.ndarray:
        self.cache = x
        y = x @ self.params["weight"].T
        y += self.params["bias"]
        return y

    # y = x W^T + b  =>  dL/dx = dy W,  dL/dW = dy^T x,  dL/db = sum_n dy_n
    # input_grad=False skips dL/dx where nobody needs it (a first layer fed by data);
    # input_cols (a slice) returns only those columns of dL/dx (the actor-critic's heads
    # need dL/dfeatures only for the encoder features). They are cut from the full dy W,
    # not computed as dy W[:, cols]: a narrower matmul can round differently (it did on
    # this project's 2026-12-21 machine, by 1 ulp), and training's parameter gradients
    # must equal the full backward's bit for bit
    # (tests/test_gee_actor_critic.py::test_training_backward_without_input_gradients_...).
    # dL/db is computed as 1^T dy (a BLAS gemv): NumPy's dy.sum(axis=0) walks the rows
    # one by one and took ~5x as long on (1600, 16)-(4000, 64) float32 arrays here. It
    # rounds differently from the row-by-row sum, so training runs from before this
    # change replay to within float rounding, not bit for bit; the forward pass is unchanged.
    def backward(self, dout: np.ndarray, param_grads: bool = True, input_grad: bool = True,
                 input_cols: slice | None = None):
        x = self.cache
        if param_grads:
            self.grads["weight"] += dout.T @ x
            self.grads["bias"] += np.ones(dout.shape[0], dtype=dout.dtype) @ dout
        if not input_grad:
            return None
        w = self.params["weight"]
        if w.shape[0] == 1:             # one output (a value head): dy W is an outer product of
            dx = dout * w               # single products, the same numbers; BLAS took 3x as long here
        else:
            dx = dout @ w
        return dx if input_cols is None else dx[:, input_cols]


@functools.lru_cache(maxsize=64)
def _zeros_row(width: int, dtype) -> np.ndarray:
    """A read-only ``(width,)`` row of zeros: ``np.minimum(z, row)`` broadcasts it over
    the rows of ``z``. Same values as ``np.minimum(z, 0)`` (the minimum is exact), but
    NumPy 2.4 has no SIMD loop for a scalar operand of minimum/maximum: on this machine
    (float32, (704, 128)) the scalar form took ~0.12 ms against ~0.05 ms for the row."""
    row = np.zeros(width, dtype=dtype)
    row.setflags(write=False)
    return row


class ELU:
    """``elu(z) = z`` for ``z > 0``, ``exp(z) - 1`` otherwise (alpha = 1).

    Shapes: ``z (N, H)`` -> ``(N, H)``, same dtype.
    Written as ``max(z, exp(min(z, 0)) - 1)`` (equal because
    ``exp(z) - 1 >= z`` for all z), which leaves ``exp(min(z, 0))`` behind:
    that *is* the derivative, so backward is one multiply. The reason is
    bits, not speed: ``np.expm1`` is a SIMD ufunc as well, and on this
    machine (NumPy 2.4, AVX-512, one BLAS thread, a ``(2800, 64)`` array,
    best of 300) the same value-and-derivative pair built on ``expm1``
    (``out = expm1(min(z, 0))``, ``d = out + 1``, ``max(z, out)``) took
    ~510 us against ~570 us for this form in float32 (``expm1`` alone
    ~130 us, ``exp`` ~220 us) and ~1.3 ms against ~1.1 ms in float64. But
    it rounds differently (about a fifth of the float32 entries differ, by
    up to 1.2e-7; in float64 by up to 1.1e-16), and the conformance vectors
    and shipped training runs are reproduced bit for bit from this form.
    """

    def __init__(self):
        self.cache = None

    def forward(self, z: np.ndarray) -> np.ndarray:
        e = np.minimum(z, _zeros_row(z.shape[-1], z.dtype))   # = min(z, 0), see _zeros_row
        np.exp(e, out=e)                     # e = exp(min(z, 0)) = elu'(z)
        out = e - 1
        np.maximum(z, out, out=out)
        self.cache = e
        return out

    # elu'(z) = 1 for z > 0 and exp(z) for z <= 0, i.e. exp(min(z, 0)) = e.
    def backward(self, dout: np.ndarray, param_grads: bool = True) -> np.ndarray:
        return dout * self.cache


class Tanh:
    """``tanh(z)``. Shapes: ``z (N, H)`` -> ``(N, H)``."""

    def __init__(self):
        self.cache = None

    def forward(self, z: np.ndarray) -> np.ndarray:
        self.cache = np.tanh(z)
        return self.cache

    # d tanh(z)/dz = 1 - tanh(z)^2
    def backward(self, dout: np.ndarray, param_grads: bool = True) -> np.ndarray:
        return dout * (1 - self.cache ** 2)


class ReLU:
    """``max(z, 0)``; the derivative at exactly 0 is taken as 0 (as in PyTorch).

    Shapes: ``z (N, H)`` -> ``(N, H)``, same dtype.
    """

    def __init__(self):
        self.cache = None

    def forward(self, z: np.ndarray) -> np.ndarray:
        self.cache = z > 0
        return np.where(self.cache, z, 0).astype(z.dtype, copy=False)

    # relu'(z) = 1[z > 0]
    def backward(self, dout: np.ndarray, param_grads: bool = True) -> np.ndarray:
        return dout * self.cache


ACTIVATIONS = {"elu": ELU, "tanh": Tanh, "relu": ReLU}


def softplus(z: np.ndarray) -> np.ndarray:
    """``log(1 + exp(z))``, overflow-safe; elementwise, any shape."""
    return np.logaddexp(0, z)


class MLP(Module):
    """``Linear -> act -> Linear -> act -> ... -> Linear [-> act]``.

    Shapes: ``x (N, sizes[0])`` -> ``(N, sizes[-1])``. ``output_activation``
    says whether the last Linear is followed by the activation too. Parameter
    names are ``"<i>.weight"`` / ``"<i>.bias"`` with ``i`` the index in the
    equivalent ``torch.nn.Sequential``.
    """

    def __init__(self, sizes, activation: str, rng: np.random.Generator, dtype=np.float64,
                 output_activation: bool = False, last_init_scale: float = 1.0):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        sizes = [int(s) for s in sizes]
        if len(sizes) < 2 or min(sizes) < 1:
            raise ValueError(f"MLP sizes must be >= 1 and at least (in, out), got {sizes}")
        self.layers = []
        n_linear = len(sizes) - 1
        for j in range(n_linear):
            last = j == n_linear - 1
            lin = Linear(sizes[j], sizes[j + 1], rng, dtype,
                         init_scale=last_init_scale if last else 1.0)
            self.register_child(str(len(self.layers)), lin)
            self.layers.append(lin)
            if not last or output_activation:
                self.layers.append(ACTIVATIONS[activation]())

    def forward(self, x: np.ndarray) -> np.ndarray:
        for layer in self.layers:
            x = layer.forward(x)
        return x

    # Chain rule, last layer first. input_grad=False: the first layer skips dL/dx (returns None);
    # input_cols (a slice of the input features): only those columns of dL/dx.
    def backward(self, dout: np.ndarray, param_grads: bool = True, input_grad: bool = True,
                 input_cols: slice | None = None):
        for layer in reversed(self.layers[1:]):
            dout = layer.backward(dout, param_grads)
        return self.layers[0].backward(dout, param_grads, input_grad, input_cols)


# ----------------------------------------------------------------------------
# Masked max-pool over entities
# ----------------------------------------------------------------------------

class MaskedMaxPool:
    """``g[b, c] = max_{k : mask[b, k]} h[b, k, c]``.

    Shapes: ``h (B, K, H)``, ``mask (B, K)`` bool -> ``g (B, H)``.
    A row with no real entity (an empty category, e.g. a robot alone has no
    neighbours) pools to the zero vector and passes no gradient back.
    """

    def __init__(self):
        self.cache = None

    def forward(self, h: np.ndarray, mask: np.ndarray) -> np.ndarray:
        B, K, H = h.shape
        if K == 0:
            self.cache = (h, mask, None, None)
            return np.zeros((B, H), dtype=h.dtype)
        all_real = bool(mask.all())
        hm = h if all_real else np.where(mask[:, :, None], h, -np.inf)
        g = hm.max(axis=1)
        if not all_real:
            g[~mask.any(axis=1)] = 0
        self.cache = (h, mask, g, all_real)
        return g

    # The max passes its gradient to the entity that attains it:
    #   dL/dh[b,k,c] = dL/dg[b,c] * 1[h[b,k,c] = g[b,c], mask[b,k]] / n_ties[b,c]
    # Ties split the gradient evenly among the tied entities (like torch.amax),
    # which keeps the input gradient permutation-equivariant. Without ties this
    # is the usual arg-max routing. Masked entities never receive gradient.
    # Shapes: dg (B, H) -> dh (B, K, H).
    def backward(self, dg: np.ndarray, param_grads: bool = True) -> np.ndarray:
        h, mask, g, all_real = self.cache
        if g is None:
            return np.zeros_like(h)
        winners = h == g[:, None, :]
        if not all_real:
            winners &= mask[:, :, None]
        n_ties = winners.sum(axis=1)                      # (B, H), 0 for empty rows
        share = dg / np.maximum(n_ties, 1).astype(dg.dtype)
        return winners * share[:, None, :]
