"""Zero-padding of per-env arrays into one batch: the helper every batched path in ``sim`` uses.

A batch lays several envs' rows into one array whose axes are as long as the
largest env's (agent slots, entities); what an env does not fill is zero
(False for masks). The observation protocol needs the padding to be exactly
zero (docs/architecture.md, "The observation dict").
"""

from __future__ import annotations

import numpy as np


def padded(mask, rows):
    """Per-env arrays ``rows[e] (n_e, ...)`` zero-padded into one ``(E, K, ...)`` array.

    ``mask (E, K)`` bool (or ``(E, K, K2)`` for rows raveled from ``(n_e, n2_e)``)
    is True at the entries env ``e`` fills, in C order; ``sum n_e`` must equal
    the number of True entries. The result has the rows' dtype.
    """
    cat = np.concatenate(rows)
    if len(cat) == mask.size:                   # no padding: the stacked rows are the array
        return cat.reshape(mask.shape + cat.shape[1:])
    out = np.zeros(mask.shape + cat.shape[1:], dtype=cat.dtype)
    out[mask] = cat
    return out


def pad_entities(x, k):
    """``x (N, K0, ...)`` zero-padded along the entity axis 1 to ``(N, k, ...)``; ``x`` itself when ``k <= K0``."""
    n, k0 = x.shape[:2]
    if k <= k0:
        return x
    fill = np.broadcast_to(np.arange(k) < k0, (n, k))
    return padded(fill, [x.reshape((n * k0,) + x.shape[2:])])
