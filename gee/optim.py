"""Adam and global gradient-norm clipping, with PyTorch's semantics.

Both act on dicts of arrays keyed like ``ActorCritic.params``; updates are
in place, so the layers that own the arrays see them.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np


class Adam:
    """Adam (Kingma & Ba), bias-corrected, exactly as ``torch.optim.Adam``.

    ``m = b1 m + (1 - b1) g``;  ``v = b2 v + (1 - b2) g^2``;
    ``p -= lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)``.
    ``lr`` is a plain attribute so a schedule can change it between steps.
    """

    def __init__(self, params: Mapping[str, np.ndarray], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        if not lr > 0 or not 0 <= betas[0] < 1 or not 0 <= betas[1] < 1 or not eps > 0:
            raise ValueError(f"bad Adam hyperparameters lr={lr}, betas={betas}, eps={eps}")
        self.params = params
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        self.t = 0
        self.m = {k: np.zeros_like(v) for k, v in params.items()}
        self.v = {k: np.zeros_like(v) for k, v in params.items()}

    def step(self, grads: Mapping[str, np.ndarray]) -> None:
        if set(grads) != set(self.params):
            raise ValueError("grads and params have different keys: "
                             f"{sorted(set(grads) ^ set(self.params))[:5]}")
        b1, b2 = self.betas
        self.t += 1
        c1, c2 = 1 - b1 ** self.t, 1 - b2 ** self.t
        # The same operations in the same order as the expressions
        #   m = b1 m + (1 - b1) g;  v = b2 v + ((1 - b2) g) g;  p -= ((lr / c1) m) / (sqrt(v / c2) + eps)
        # (so bit for bit the same), with two scratch arrays per parameter instead of six temporaries.
        step = self.lr / c1
        for k, p in self.params.items():
            g = grads[k]
            m, v = self.m[k], self.v[k]
            if g.dtype != p.dtype:          # mixed precision: the plain expressions (their casts)
                m *= b1
                m += (1 - b1) * g
                v *= b2
                v += (1 - b2) * g * g
                p -= step * m / (np.sqrt(v / c2) + self.eps)
                continue
            t1, t2 = np.empty_like(p), np.empty_like(p)
            m *= b1
            np.multiply(1 - b1, g, out=t1)
            m += t1
            v *= b2
            np.multiply(1 - b2, g, out=t1)
            t1 *= g
            v += t1
            np.multiply(step, m, out=t1)
            np.divide(v, c2, out=t2)
            np.sqrt(t2, out=t2)
            t2 += self.eps
            t1 /= t2
            p -= t1

    def state_dict(self) -> dict[str, np.ndarray]:
        """Flat dict of arrays (for an ``.npz`` checkpoint)."""
        out = {"t": np.array(self.t), "lr": np.array(self.lr)}
        out.update({f"m/{k}": v for k, v in self.m.items()})
        out.update({f"v/{k}": v for k, v in self.v.items()})
        return out

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        self.t, self.lr = int(state["t"]), float(state["lr"])
        for k in self.params:
            np.copyto(self.m[k], state[f"m/{k}"])
            np.copyto(self.v[k], state[f"v/{k}"])


def _sum_of_squares(g: np.ndarray) -> float:
    """``sum(g.astype(float64) ** 2)``, squaring in place in the float64 copy."""
    g64 = g.astype(np.float64)
    return float(np.sum(np.square(g64, out=g64)))


def clip_grad_norm(grads: Mapping[str, np.ndarray], max_norm: float) -> float:
    """Scale all gradients in place so their global L2 norm is at most ``max_norm``.

    As ``torch.nn.utils.clip_grad_norm_``: ``coef = max_norm / (norm + 1e-6)``,
    applied only when ``coef < 1``. Returns the norm *before* clipping.
    """
    if not max_norm > 0:
        raise ValueError(f"max_norm must be > 0, got {max_norm}")
    total = float(np.sqrt(sum(_sum_of_squares(g) for g in grads.values())))
    coef = max_norm / (total + 1e-6)
    if coef < 1:
        for g in grads.values():
            g *= coef
    return total
