"""The network: Global Entity Encoder, the concatenation baseline, and the
actor-critic that puts them together, on the layers of ``gee/layers.py``.

Every module follows the CS231n pattern of the layers: ``forward`` keeps what
``backward`` needs; ``backward(dout)`` returns the gradient w.r.t. the input
and *accumulates* parameter gradients into ``self.grads``. Nothing here is
automatic: each backward carries a comment with the equation it implements
(notebook 01 derives them). The layers are re-exported here
(``from gee.network import Linear`` works).

Conventions
-----------
- ``B`` batch (agents), ``K`` entities of one category, ``d`` entity feature
  size, ``H`` channels. Parameters are named and shaped as in PyTorch
  (``"<prefix>.<i>.weight"`` is ``(out, in)``, ``"<prefix>.<i>.bias"`` is
  ``(out,)``, ``i`` the index in an ``nn.Sequential``); every module's
  ``params`` and ``grads`` reference the arrays owned by its layers
  (:class:`gee.layers.Module`).
- Entity features are whatever the task puts in them (body frame of the ego
  robot, SI units); this file is agnostic.

Permutation invariance and bit-exactness
----------------------------------------
The per-entity MLP runs as one matmul over the rows of the real entities:
all ``B*K`` rows when every slot is real, otherwise only the masked-in ones
(gathered entity-major; padding rows are never computed and get exactly zero
gradient; ``tests/test_gee_live_rows.py`` checks this against the dense
computation on every slot). Whether permuting entities changes nothing bit
for bit depends on the BLAS: the max itself is exact, so outputs and input
gradients are bit-identical exactly when a matmul row's result does not
depend on the row's position among the rows. That is a property of the
BLAS kernel, which OpenBLAS picks per CPU: earlier machines of this project
kept it for the 4,096 rows of ``tests/test_gee_invariance.py``; the machine
of 2026-12-21 kept it there in float64 only, and not for every small row
count in either precision (3-39 rows of 9 features: rows at some positions go
through another kernel and round differently; notebook 04 saw a 2.7e-7
change of a float32 action with 12 rows). The invariance test checks bit
equality where the premise holds and rounding-level equality everywhere.
Below that rounding the GEE is invariant; the concatenation encoder's change
is of order 0.1.
Parameter gradients agree only to rounding (a few ulps, tested at 1e-12
relative): they sum over entities in a different order.
Masked padding added to a batch leaves the rows that are computed unchanged.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from scipy.special import expit

from gee.layers import ACTIVATIONS, ELU, MLP, Linear, MaskedMaxPool, Module, ReLU, Tanh, softplus

__all__ = ["GlobalEntityEncoder", "ConcatEncoder", "ActorCritic",
           # re-exported from gee.layers
           "Module", "Linear", "ELU", "Tanh", "ReLU", "ACTIVATIONS", "MLP", "MaskedMaxPool", "softplus"]

_DTYPES = (np.float32, np.float64)


# ----------------------------------------------------------------------------
# Input checks shared by the encoders
# ----------------------------------------------------------------------------

def _check_entities(x, mask, in_dim: int, dtype, name: str = "x"):
    """Validate ``x (B, K, d)`` and ``mask (B, K)`` bool; return them as arrays of ``dtype``."""
    x = np.asarray(x)
    if x.ndim != 3 or x.shape[2] != in_dim:
        raise ValueError(f"{name} must have shape (B, K, {in_dim}), got {x.shape}")
    if not np.issubdtype(x.dtype, np.floating) and not np.issubdtype(x.dtype, np.integer):
        raise ValueError(f"{name} must be a float array, got dtype {x.dtype}")
    x = x.astype(dtype, copy=False)
    if not np.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf (padding rows must be finite too, e.g. zeros)")
    if mask is None:
        mask = np.ones(x.shape[:2], dtype=bool)
    mask = np.asarray(mask)
    if mask.dtype != np.bool_:
        raise ValueError(f"{name} mask must be a bool array (True = real entity), got dtype {mask.dtype}")
    if mask.shape != x.shape[:2]:
        raise ValueError(f"{name} mask must have shape {x.shape[:2]} (B, K), got {mask.shape}")
    return x, mask


def _check_dtype(dtype):
    dtype = np.dtype(dtype).type
    if dtype not in _DTYPES:
        raise ValueError(f"dtype must be float32 or float64, got {np.dtype(dtype).name}")
    return dtype


# ----------------------------------------------------------------------------
# Global Entity Encoder (the paper's GEE) and the concatenation ablation
# ----------------------------------------------------------------------------

class GlobalEntityEncoder(Module):
    """PointNet-style encoder of one entity category.

    ``g = max_k phi(x_k)`` over the real entities ``k``, with ``phi`` a shared
    MLP ``in_dim -> hidden... -> out_dim`` (activation after every layer,
    including the last, so each entity's feature is an activation output).

    forward: ``x (B, K, in_dim)``, ``mask (B, K)`` bool -> ``g (B, out_dim)``.
    backward: ``dg (B, out_dim)`` -> ``dx (B, K, in_dim)``; fills ``grads``.
    Parameters: ``"mlp.<i>.weight"``, ``"mlp.<i>.bias"``.
    """

    def __init__(self, in_dim: int, hidden=(64, 32), out_dim: int = 16, activation: str = "elu",
                 seed: int | np.random.Generator = 0, dtype=np.float64):
        super().__init__()
        self.dtype = _check_dtype(dtype)
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.mlp = MLP([in_dim, *hidden, out_dim], activation, rng, self.dtype, output_activation=True)
        self.pool = MaskedMaxPool()
        self.register_child("mlp", self.mlp)
        self._shape = None
        self._rows = None            # (live, src, h, g) of the live-rows path, None for the dense one

    def forward(self, x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        x, mask = _check_entities(x, mask, self.in_dim, self.dtype)
        B, K, d = x.shape
        self._shape = (B, K, d)
        if K == 0 or mask.all():
            self._rows = None
            h = self.mlp.forward(x.reshape(B * K, d)).reshape(B, K, self.out_dim)
            return self.pool.forward(h, mask)
        # Live rows only: phi runs on the R real entities, gathered entity-major
        # (k, then b), and its outputs are scattered into a (K, B, H) layout whose
        # padding is -inf, which the max never picks; a row with no real entity
        # pools to 0. Entity-major makes every slice h[k] a contiguous (B, H)
        # block, so the max and the tie counts are reductions over the leading axis.
        live = np.flatnonzero(mask.T)                     # k * B + b of the real entities
        src = (live % B) * K + live // B                  # the same entities in x's b * K + k rows
        h = np.full((K * B, self.out_dim), -np.inf, dtype=self.dtype)
        h[live] = self.mlp.forward(x.reshape(B * K, d)[src])
        h = h.reshape(K, B, self.out_dim)
        g = h.max(axis=0)
        g[~mask.any(axis=1)] = 0
        self._rows = (live, src, h, g)
        return g

    # g = maxpool(phi(x)):  dx = phi'^T (maxpool'^T dg), entity by entity.
    # input_grad=False: parameter gradients only, returns None (training needs no dx).
    # Live rows: the pool's gradient (MaskedMaxPool's rule: the entities attaining
    # the max share dg; padding, at -inf, never does) is gathered at the real
    # entities, carried back through phi, and dx is scattered back (0 at padding).
    def backward(self, dg: np.ndarray, param_grads: bool = True, input_grad: bool = True):
        B, K, d = self._shape
        dg = np.asarray(dg, dtype=self.dtype)
        if dg.shape != (B, self.out_dim):
            raise ValueError(f"dg must have shape {(B, self.out_dim)}, got {dg.shape}")
        if self._rows is None:
            dh = self.pool.backward(dg)
            dx = self.mlp.backward(dh.reshape(B * K, self.out_dim), param_grads, input_grad)
            return None if dx is None else dx.reshape(B, K, d)
        live, src, h, g = self._rows
        winners = h == g                                  # (K, B, H)
        n_ties = winners.sum(axis=0)                      # (B, H), 0 for empty rows
        share = dg / np.maximum(n_ties, 1).astype(dg.dtype)
        dh = (winners * share).reshape(K * B, self.out_dim)[live]
        dx_live = self.mlp.backward(dh, param_grads, input_grad)
        if dx_live is None:
            return None
        dx = np.zeros((B * K, d), dtype=self.dtype)
        dx[src] = dx_live
        return dx.reshape(B, K, d)


class ConcatEncoder(Module):
    """The paper's ablation: concatenate entities in input order, zero-pad.

    Each slot ``k < max_entities`` contributes its features and a 1/0 flag
    (real / padding), so a real entity at the origin differs from padding:
    ``z = [x_0, m_0, x_1, m_1, ...]`` of size ``max_entities * (in_dim + 1)``,
    then an MLP ``-> hidden... -> out_dim`` (activation after every layer).
    The order of entities matters, by design; more than ``max_entities``
    entities is refused.

    forward: ``x (B, K, in_dim)``, ``mask (B, K)``, ``K <= max_entities`` -> ``(B, out_dim)``.
    backward: ``dg (B, out_dim)`` -> ``dx (B, K, in_dim)``.
    """

    def __init__(self, in_dim: int, max_entities: int = 4, hidden=(64, 32), out_dim: int = 16,
                 activation: str = "elu", seed: int | np.random.Generator = 0, dtype=np.float64):
        super().__init__()
        self.dtype = _check_dtype(dtype)
        if int(max_entities) < 1:
            raise ValueError(f"max_entities must be >= 1, got {max_entities}")
        self.in_dim, self.out_dim, self.max_entities = int(in_dim), int(out_dim), int(max_entities)
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.mlp = MLP([self.max_entities * (in_dim + 1), *hidden, out_dim], activation, rng,
                       self.dtype, output_activation=True)
        self.register_child("mlp", self.mlp)
        self._cache = None

    def forward(self, x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        x, mask = _check_entities(x, mask, self.in_dim, self.dtype)
        B, K, d = x.shape
        if K > self.max_entities:
            raise ValueError(f"ConcatEncoder takes at most max_entities={self.max_entities} "
                             f"entities, got K={K}; the GEE has no such limit")
        slots = np.zeros((B, self.max_entities, d + 1), dtype=self.dtype)
        slots[:, :K, :d] = np.where(mask[:, :, None], x, 0)
        slots[:, :K, d] = mask
        self._cache = (B, K, d, mask)
        return self.mlp.forward(slots.reshape(B, -1))

    # z = [mask_k * x_k, mask_k]_k  =>  dx_k = mask_k * dz_k (flags get no gradient).
    def backward(self, dg: np.ndarray, param_grads: bool = True, input_grad: bool = True):
        B, K, d, mask = self._cache
        dg = np.asarray(dg, dtype=self.dtype)
        if dg.shape != (B, self.out_dim):
            raise ValueError(f"dg must have shape {(B, self.out_dim)}, got {dg.shape}")
        dz = self.mlp.backward(dg, param_grads, input_grad)
        if dz is None:
            return None
        dz = dz.reshape(B, self.max_entities, d + 1)
        return np.where(mask[:, :, None], dz[:, :K, :d], 0)


# ----------------------------------------------------------------------------
# Actor-critic
# ----------------------------------------------------------------------------

class ActorCritic(Module):
    """One encoder per entity category, a policy head and a value head.

    ``features = [local, enc_1(x_1, m_1), ..., enc_E(x_E, m_E)]`` (B, L + sum H);
    policy MLP ``features -> policy_hidden -> 2m`` gives ``(z_alpha, z_beta)``,
    ``alpha = softplus(z_alpha) + 1``, ``beta = softplus(z_beta) + 1``
    (both > 1: unimodal Beta); value MLP ``features -> value_hidden -> 1``.
    The encoders are shared by the two heads.

    forward(obs): ``obs["local"] (B, L)``; for each category ``c``:
    ``obs[c] (B, K_c, d_c)``, ``obs[c + "_mask"] (B, K_c)`` bool. Other keys
    are ignored. Returns ``{"alpha": (B, m), "beta": (B, m), "value": (B,)}``.

    backward(douts): ``{"alpha": (B, m), "beta": (B, m), "value": (B,)}``
    (missing keys count as zero); accumulates into ``grads`` and returns the
    gradients w.r.t. the inputs: ``{"local": (B, L), c: (B, K_c, d_c)}``.

    Parameter names: ``"encoders.<c>.mlp.<i>.*"``, ``"policy.<i>.*"``,
    ``"value.<i>.*"``.
    """

    def __init__(self, local_dim: int, entity_dims: Mapping[str, int], action_dim: int,
                 encoder: str = "gee", encoder_hidden=(64, 32), encoder_out: int = 16,
                 policy_hidden=(128, 128, 128), value_hidden=(128, 128, 128),
                 activation: str = "elu", max_entities: int = 4, seed: int = 0, dtype=np.float64):
        super().__init__()
        self.dtype = _check_dtype(dtype)
        if encoder not in ("gee", "concat"):
            raise ValueError(f"encoder must be 'gee' or 'concat', got {encoder!r}")
        if int(local_dim) < 0 or int(action_dim) < 1:
            raise ValueError(f"need local_dim >= 0 and action_dim >= 1, got {local_dim}, {action_dim}")
        for c, d in entity_dims.items():
            if c == "local" or c.endswith("_mask") or int(d) < 1:
                raise ValueError(f"bad entity category {c!r} with dim {d}")
        self.config = dict(local_dim=int(local_dim), entity_dims={c: int(d) for c, d in entity_dims.items()},
                           action_dim=int(action_dim), encoder=encoder,
                           encoder_hidden=[int(h) for h in encoder_hidden], encoder_out=int(encoder_out),
                           policy_hidden=[int(h) for h in policy_hidden],
                           value_hidden=[int(h) for h in value_hidden], activation=activation,
                           max_entities=int(max_entities), seed=int(seed),
                           dtype=np.dtype(self.dtype).name)
        self.local_dim, self.action_dim = int(local_dim), int(action_dim)
        self.categories = list(self.config["entity_dims"])
        rng = np.random.default_rng(seed)
        self.encoders = {}
        for c, d in self.config["entity_dims"].items():
            if encoder == "gee":
                self.encoders[c] = GlobalEntityEncoder(d, encoder_hidden, encoder_out, activation, rng, self.dtype)
            else:
                self.encoders[c] = ConcatEncoder(d, max_entities, encoder_hidden, encoder_out, activation,
                                                 rng, self.dtype)
        feat = self.local_dim + encoder_out * len(self.encoders)
        # Small last layers: the initial policy is near alpha = beta = 1 + log 2
        # for every input, the initial value near 0.
        self.policy = MLP([feat, *policy_hidden, 2 * self.action_dim], activation, rng, self.dtype,
                          last_init_scale=0.01)
        self.value = MLP([feat, *value_hidden, 1], activation, rng, self.dtype, last_init_scale=0.01)
        for c, enc in self.encoders.items():
            self.register_child(f"encoders.{c}", enc)
        self.register_child("policy", self.policy)
        self.register_child("value", self.value)
        self._cache = None

    # -- forward / backward ----------------------------------------------------

    def forward(self, obs: Mapping[str, np.ndarray], with_value: bool = True) -> dict:
        """See the class docstring; ``with_value=False`` skips the value head
        (acting needs only alpha and beta), and the result has no "value"."""
        if "local" not in obs:
            raise ValueError("obs has no 'local' array")
        local = np.asarray(obs["local"])
        if local.ndim != 2 or local.shape[1] != self.local_dim:
            raise ValueError(f"obs['local'] must have shape (B, {self.local_dim}), got {local.shape}")
        local = local.astype(self.dtype, copy=False)
        if not np.isfinite(local).all():
            raise ValueError("obs['local'] contains NaN or inf")
        B = local.shape[0]
        parts = [local]
        for c, enc in self.encoders.items():
            if c not in obs or c + "_mask" not in obs:
                raise ValueError(f"obs is missing category {c!r} or its mask {c + '_mask'!r} "
                                 f"(the policy expects {self.categories})")
            x = np.asarray(obs[c])
            if x.ndim != 3 or x.shape[0] != B:
                raise ValueError(f"obs[{c!r}] must have shape ({B}, K, {enc.in_dim}), got {x.shape}")
            try:
                parts.append(enc.forward(x, obs[c + "_mask"]))
            except ValueError as err:
                raise ValueError(f"obs[{c!r}]: {err}") from None
        features = np.concatenate(parts, axis=1)
        z = self.policy.forward(features)
        m = self.action_dim
        z_alpha, z_beta = z[:, :m], z[:, m:]
        out = {"alpha": softplus(z_alpha) + 1, "beta": softplus(z_beta) + 1}
        if with_value:
            out["value"] = self.value.forward(features)[:, 0]
        self._cache = (B, [p.shape[1] for p in parts], z_alpha, z_beta, with_value)
        return out

    # alpha = softplus(z_alpha) + 1  =>  dz_alpha = dalpha * sigmoid(z_alpha) (same for beta);
    # features feed both heads  =>  dfeatures = policy'^T dz + value'^T dvalue;
    # then split dfeatures into local and per-category parts, each through its encoder.
    def backward(self, douts: Mapping[str, np.ndarray], param_grads: bool = True,
                 input_grads: bool = True) -> dict | None:
        """See the class docstring; ``input_grads=False`` (training) skips the
        gradients w.r.t. the observation and returns None."""
        if self._cache is None:
            raise RuntimeError("backward called before forward")
        B, widths, z_alpha, z_beta, with_value = self._cache
        m = self.action_dim
        if douts.get("value") is not None and not with_value:
            raise ValueError("a value gradient was given, but forward ran with with_value=False")

        def grad_of(key, shape):
            g = douts.get(key)
            if g is None:
                return np.zeros(shape, dtype=self.dtype)
            g = np.asarray(g, dtype=self.dtype)
            if g.shape != shape:
                raise ValueError(f"gradient {key!r} must have shape {shape}, got {g.shape}")
            return g

        dz = np.concatenate([grad_of("alpha", (B, m)) * expit(z_alpha),
                             grad_of("beta", (B, m)) * expit(z_beta)], axis=1)
        # Without input gradients nobody needs dL/dlocal: the heads' first layers
        # then compute only the encoder features' columns of dfeatures.
        offsets = np.cumsum([0] + widths)
        start = 0 if input_grads else int(offsets[1])
        cols = None if input_grads else slice(start, None)
        dfeat = self.policy.backward(dz, param_grads, input_cols=cols)
        if with_value:
            dfeat += self.value.backward(grad_of("value", (B,))[:, None], param_grads, input_cols=cols)
        dinputs = {"local": dfeat[:, :offsets[1]]} if input_grads else {}
        for j, (c, enc) in enumerate(self.encoders.items(), start=1):
            dinputs[c] = enc.backward(dfeat[:, offsets[j] - start:offsets[j + 1] - start], param_grads, input_grads)
        return dinputs if input_grads else None

    # -- sensitivity analysis --------------------------------------------------

    def saliency(self, obs: Mapping[str, np.ndarray], category: str) -> np.ndarray:
        """Per-entity sensitivity of one category's encoder output.

        ``S[b, k] = || d enc_c(x_b, m_b) / d x_{b,k} ||_F`` (Frobenius norm of
        the ``(H, d_c)`` Jacobian), computed by one backward pass per output
        channel; padding entities get 0. Returns ``(B, K_c)``. Parameter
        gradients are left untouched.
        """
        if category not in self.encoders:
            raise ValueError(f"unknown category {category!r}; this policy has {self.categories}")
        enc = self.encoders[category]
        self.forward(obs)
        B = np.asarray(obs["local"]).shape[0]
        sq = np.zeros(np.asarray(obs[category]).shape[:2], dtype=self.dtype)
        for ch in range(enc.out_dim):
            dg = np.zeros((B, enc.out_dim), dtype=self.dtype)
            dg[:, ch] = 1
            dx = enc.backward(dg, param_grads=False)
            sq += (dx ** 2).sum(axis=2)
        return np.sqrt(sq)

    # -- architecture spec -----------------------------------------------------

    def spec(self) -> dict:
        """The JSON-able architecture: ``ActorCritic.from_spec(ac.spec())`` rebuilds it."""
        return dict(self.config)

    @classmethod
    def from_spec(cls, spec: Mapping) -> "ActorCritic":
        """``ActorCritic(**spec)``, freshly initialised; ``gee.build_actor_critic``
        adds the parameters of a checkpoint and names the file on errors."""
        return cls(**dict(spec))
