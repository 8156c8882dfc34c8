"""Geodesic (shortest-path) distance fields on a world's wall raster.

Used by the grid planner of the scripted baseline (``sim/baseline.py``) and
by the optional geodesic progress shaping of the navigation task
(``shaping_metric="geodesic"`` in ``sim/navigation.py``). Both are
*privileged*: they read the whole wall map, which no policy observes.

Grid: cells of ``cell`` m (0.5 by default) over the world bounds, a cell is
blocked when any 0.05 m raster cell in it is a wall, then blocked cells are
dilated by ``inflate`` m (about the robot's half diagonal) so the free space
is where a robot centre can go. Distances: Dijkstra on the 8-connected free
cells (``scipy.sparse.csgraph``), edge lengths ``cell`` and ``cell * sqrt 2``.

World frame throughout; cell ``[i, j]`` has its centre at
``(x0 + (i + 0.5) cell, y0 + (j + 0.5) cell)``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

CELL = 0.5          # planning grid cell (m)
INFLATE = 0.45      # wall inflation (m): about the robot's half diagonal


def free_grid(world, cell=CELL, inflate=INFLATE):
    """Free cells ``(nx, ny)`` bool of ``world`` (finalized), see the module docstring."""
    f = int(round(cell / 0.05))
    nx, ny = world.raster.shape[0] // f, world.raster.shape[1] // f
    # any() over the f x f raster cells of each grid cell, one axis at a time: the same booleans
    # as .reshape(nx, f, ny, f).any(axis=(1, 3)), which NumPy reduces ~6x slower (two strided axes)
    occ = world.raster[:nx * f, :ny * f].reshape(nx, f, ny * f).any(axis=1).reshape(nx, ny, f).any(axis=2)
    r = int(np.ceil(inflate / cell))
    if r == 0:                  # binary_dilation(iterations=0) would dilate until nothing changes
        return ~occ
    return ~ndimage.binary_dilation(occ, iterations=r)


def grid_graph(free, cell=CELL):
    """Sparse (nx*ny, nx*ny) CSR graph of the 8-connected free cells, each edge once."""
    nx, ny = free.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, wts = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        j0, j1 = max(0, -dj), ny - max(0, dj)
        a_idx, b_idx = idx[0:nx - di, j0:j1], idx[di:nx, j0 + dj:j1 + dj]
        ok = free.ravel()[a_idx] & free.ravel()[b_idx]
        rows.append(a_idx[ok])
        cols.append(b_idx[ok])
        wts.append(np.full(ok.sum(), cell * np.hypot(di, dj)))
    rows, cols, wts = map(np.concatenate, (rows, cols, wts))
    return coo_matrix((wts, (rows, cols)), shape=(nx * ny, nx * ny)).tocsr()


def nearest_free_cell(free, i, j, reach=3):
    """(i, j) itself when free, else the nearest free cell within ``reach`` cells (or itself)."""
    if free[i, j]:
        return i, j
    i0, j0 = max(0, i - reach), max(0, j - reach)
    ii, jj = np.nonzero(free[i0:i + reach + 1, j0:j + reach + 1])
    if not len(ii):
        return i, j
    k = np.argmin((ii + i0 - i) ** 2 + (jj + j0 - j) ** 2)
    return ii[k] + i0, jj[k] + j0


class GeodesicField:
    """Shortest-path distance (m) from any point to each of ``targets (P, 2)`` m.

    ``dist (P, nx, ny)`` is the Dijkstra distance from each target's (nearest
    free) cell, ``inf`` where unreachable. :meth:`distance` interpolates it
    bilinearly between cell centres, after filling blocked cells with their
    nearest free cell's value plus the gap, so the value is finite and smooth
    next to walls; corners a target cannot be reached from are left out of
    the blend (weights renormalised). Points with no reachable corner fall
    back to ``1e3`` m plus the Euclidean distance, so a reward built on it
    stays finite -- but it jumps where a robot crosses into a target's
    region, so the field must connect every passage a robot fits through
    (``inflate``; the navigation shaping uses 0: a cell is blocked when a
    wall lies within its own 0.5 m square, about the robot's 0.25 m
    half-width from its centre, so the 1.4 m doors of the hardest rooms stay
    open). Only a walled-in goal (``blocked_waypoints``) is unreachable.
    """

    def __init__(self, world, targets, cell=CELL, inflate=INFLATE):
        self.cell = float(cell)
        self.x0, self.y0 = float(world.bounds[0]), float(world.bounds[1])
        self.free = free_grid(world, cell, inflate)
        nx, ny = self.shape = self.free.shape
        self.targets = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        src = [int(np.dot(nearest_free_cell(self.free, *self.cell_of(t)), (ny, 1))) for t in self.targets]
        self.dist = dijkstra(grid_graph(self.free, cell), directed=False, indices=src).reshape(len(src), nx, ny)
        gap, (ii, jj) = ndimage.distance_transform_edt(~self.free, return_indices=True)
        filled = self.dist[:, ii, jj] + self.cell * gap[None]
        self._filled = np.where(np.isfinite(filled), filled, np.nan)
        self._any_unreachable = bool(np.isnan(self._filled).any())

    def cell_of(self, p):
        """Grid cell (i, j) containing point p (2,) m, clipped to the grid."""
        nx, ny = self.shape
        return (int(np.clip((p[0] - self.x0) // self.cell, 0, nx - 1)),
                int(np.clip((p[1] - self.y0) // self.cell, 0, ny - 1)))

    def distance(self, points):
        """Geodesic distance (m) from points (N, 2) to every target: (N, P)."""
        return distances([self], [points])[0]


def distances(fields, points):
    """:meth:`GeodesicField.distance` of several fields at once: one (N_k, P_k) array (m) per field.

    ``points[k] (N_k, 2)`` m are looked up in ``fields[k]``. Bit for bit the
    fields' own results: the same element-wise arithmetic, laid out over
    every (point, target) pair of every field at once.
    """
    pts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in points]
    n_pt, n_tg = [len(p) for p in pts], [len(f.targets) for f in fields]
    n_pair = [n * p for n, p in zip(n_pt, n_tg)]
    if not sum(n_pair):
        return [np.zeros((n, p)) for n, p in zip(n_pt, n_tg)]

    def per_pair(values):                # one value per field -> one per (point, target) pair
        return np.repeat(values, n_pair)
    # pairs field by field, (point, target) in C order: pair q is point pt[q], target tg[q]
    pt = np.repeat(np.concatenate(pts), np.repeat(n_tg, n_pt), axis=0)                 # (Q, 2)
    q0 = np.repeat(np.cumsum([0] + n_pair[:-1]), n_pair)                              # each field's first pair
    tg = (np.arange(len(pt)) - q0) % per_pair(n_tg)                                   # target index
    nx, ny = per_pair([f.shape[0] for f in fields]), per_pair([f.shape[1] for f in fields])
    x0, y0, cell = (per_pair([getattr(f, k) for f in fields]) for k in ("x0", "y0", "cell"))
    u = np.clip((pt[:, 0] - x0) / cell - 0.5, 0.0, nx - 1.0)
    v = np.clip((pt[:, 1] - y0) / cell - 0.5, 0.0, ny - 1.0)
    i0 = np.where(nx > 1, np.minimum(u.astype(np.intp), nx - 2), 0)
    j0 = np.where(ny > 1, np.minimum(v.astype(np.intp), ny - 2), 0)
    fu, fv = u - i0, v - j0
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    ci, cj = np.stack([i0, i1, i0, i1]), np.stack([j0, j0, j1, j1])                # (4, Q) corner cells
    lo = np.cumsum([0] + n_pair)
    F = np.concatenate([fl._filled[tg[a:b], ci[:, a:b], cj[:, a:b]] for fl, a, b in zip(fields, lo, lo[1:])], 1)
    corners = ((F[0], (1 - fu) * (1 - fv)), (F[1], fu * (1 - fv)), (F[2], (1 - fu) * fv), (F[3], fu * fv))
    d = sum(w * f for f, w in corners)
    if any(fl._any_unreachable for fl in fields):   # blend the reachable corners only, weights renormalised
        num = sum(np.where(np.isnan(f), 0.0, w * f) for f, w in corners)
        den = sum(np.where(np.isnan(f), 0.0, w + 0.0 * f) for f, w in corners)
        with np.errstate(invalid="ignore", divide="ignore"):
            blend = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
        d = np.where(per_pair([fl._any_unreachable for fl in fields]), blend, d)
    if np.isnan(d).any():                     # unreachable: large but finite, still decreasing with distance
        t = np.concatenate([fl.targets for fl in fields])[tg + per_pair(np.cumsum([0] + n_tg[:-1]))]
        d = np.where(np.isnan(d), 1e3 + np.hypot(pt[:, 0] - t[:, 0], pt[:, 1] - t[:, 1]), d)
    return [d[a:b].reshape(n, p) for a, b, n, p in zip(lo, lo[1:], n_pt, n_tg)]
