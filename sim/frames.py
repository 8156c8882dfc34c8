"""Rotations between the world frame and robots' body frames (the convention of :mod:`sim.world`).

World frame: x east, y north. Body frame of a robot with yaw ``th``: x
forward, y left, origin at its centre. A world vector ``v_w`` is
``v_b = R(th)^T v_w`` in the body frame, ``R(th) = [[cos, -sin], [sin, cos]]``.
Also importable from :mod:`sim.world`.
"""

from __future__ import annotations

import numpy as np


def world_to_body(vec_w, yaw):
    """Express world-frame vectors in a body frame: vec_w (..., 2), yaw (...) -> (..., 2).

    ``v_b = R(yaw)^T v_w``, i.e. ``x_b = c x + s y``, ``y_b = -s x + c y``.
    """
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    x, y = vec_w[..., 0:1], vec_w[..., 1:2]
    return np.concatenate([c * x + s * y, -s * x + c * y], -1)


def write_in_body_frames(out, vec, c, s):
    """Write world vectors ``vec (A, ..., 2)`` into ``out (A, ..., 2)``, each row in
    its own robot's body frame; ``c, s (A,)`` are that robot's cos/sin of yaw.

    The same ``R(yaw)^T`` as :func:`world_to_body`, in place and broadcast over
    the middle axes (e.g. every neighbour of every ego at once).
    """
    sh = (len(c),) + (1,) * (vec.ndim - 2)
    cc, ss = c.reshape(sh), s.reshape(sh)
    x, y = vec[..., 0], vec[..., 1]
    out[..., 0] = cc * x + ss * y
    out[..., 1] = cc * y - ss * x


def body_to_world(vec_b, yaw):
    """Inverse of :func:`world_to_body`: ``v_w = R(yaw) v_b``; (..., 2) -> (..., 2)."""
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    x, y = vec_b[..., 0:1], vec_b[..., 1:2]
    return np.concatenate([c * x - s * y, s * x + c * y], -1)
