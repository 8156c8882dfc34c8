"""Scripted navigation baseline: greedy nearest-unreached-goal assignment.

The heuristic the paper argues against, kept for side-by-side comparison.
Each decision, robots and unreached goals are matched greedily: repeatedly
take the closest (robot, goal) pair among unassigned robots and goals;
robots left over (more robots than unreached goals) head to their nearest
unreached goal. The action is the assigned goal (or a waypoint towards it)
in the robot's base frame, shortened to 2 m, tracked by the task's own
position controller -- the same action interface as a policy.

*Privileged*: it reads the true world state from the env (robot poses,
goals, reached flags, and with ``planner="grid"`` the wall raster), not the
observation dict; so it is built on an env and ``act`` ignores ``obs``
except for its shape.

``planner="straight"`` (default) steers in a straight line (Euclidean
distances) and gets stuck behind walls; ``planner="grid"`` uses geodesic
distances on a 0.5 m occupancy grid (walls inflated by 0.45 m) from
``scipy.sparse.csgraph`` Dijkstra (``sim/geodesic.py``), for both the assignment and a waypoint
2 m down the shortest path.
"""

from __future__ import annotations

import numpy as np

from .frames import world_to_body
from .geodesic import CELL, INFLATE, GeodesicField, nearest_free_cell


class GreedyBaseline:
    """``act(obs, deterministic=True) -> (A, 2)`` base-frame targets (m) for ``env``'s robots."""

    def __init__(self, env, planner="straight"):
        if planner not in ("straight", "grid"):
            raise ValueError(f"planner must be 'straight' or 'grid', got {planner!r}")
        self.env, self.planner = env, planner
        self._world = None            # the World the grid plan was made for

    # ---- geodesic distance fields (grid planner, sim/geodesic.py) --------------------
    def _plan(self):
        w, env = self.env.world, self.env
        field = GeodesicField(w, env.goals, CELL, INFLATE)
        nx, ny = field.shape
        self._grid = (nx, ny, w.bounds[0], w.bounds[1], field.free)
        self._dist = field.dist

    def _cell(self, p, free_only=True):
        nx, ny, x0, y0, free = self._grid
        i = int(np.clip((p[0] - x0) // CELL, 0, nx - 1))
        j = int(np.clip((p[1] - y0) // CELL, 0, ny - 1))
        if free_only:                              # snap to the nearest free cell
            i, j = nearest_free_cell(free, i, j)
        return i * ny + j

    def _geo(self, p, g):
        ny = self._grid[1]
        c = self._cell(p)
        return self._dist[g, c // ny, c % ny]

    def _waypoint(self, p, g, lookahead=2.0):
        nx, ny, x0, y0, free = self._grid
        d = self._dist[g]
        c = self._cell(p)
        i, j = c // ny, c % ny
        if not np.isfinite(d[i, j]):
            return self.env.goals[g]
        for _ in range(int(lookahead / CELL)):
            best = (d[i, j], i, j)
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if 0 <= a < nx and 0 <= b < ny and d[a, b] < best[0]:
                        best = (d[a, b], a, b)
            _, i, j = best
        if d[i, j] < CELL:
            return self.env.goals[g]
        return np.array([x0 + (i + 0.5) * CELL, y0 + (j + 0.5) * CELL])

    # ---- policy interface -------------------------------------------------------------
    def assign(self):
        """Goal index per robot (R,) int, -1 if every goal is reached."""
        env, w = self.env, self.env.world
        open_goals = np.flatnonzero(~env.reached)
        R = env.n_agents
        out = np.full(R, -1, dtype=np.intp)
        if len(open_goals) == 0:
            return out
        if self.planner == "grid":
            D = np.array([[self._geo(p, g) for g in open_goals] for p in w.robot_pos])
            Dfinite = np.where(np.isfinite(D), D, 1e6 + np.hypot(*(env.goals[open_goals][None] -
                                                                    w.robot_pos[:, None]).transpose(2, 0, 1)))
            D = Dfinite
        else:
            D = np.hypot(*(env.goals[open_goals][None, :, :] - w.robot_pos[:, None, :]).transpose(2, 0, 1))
        Dm = D.copy()
        for _ in range(min(R, len(open_goals))):
            r, k = np.unravel_index(np.argmin(Dm), Dm.shape)
            out[r] = open_goals[k]
            Dm[r, :], Dm[:, k] = np.inf, np.inf
        for r in np.flatnonzero(out < 0):
            out[r] = open_goals[np.argmin(D[r])]
        return out

    def act(self, obs=None, deterministic=True):
        """(A, 2) base-frame target positions (m), each at most 2 m away."""
        env, w = self.env, self.env.world
        if self.planner == "grid" and self._world is not w:     # a new episode: plan on its map
            self._plan()
            self._world = w
        goal_of = self.assign()
        target = w.robot_pos.copy()
        for r, g in enumerate(goal_of):
            if g >= 0:
                target[r] = self._waypoint(w.robot_pos[r], g) if self.planner == "grid" else env.goals[g]
        a = world_to_body(target - w.robot_pos, w.robot_yaw)
        n = np.hypot(a[:, 0], a[:, 1])
        return a * np.minimum(1.0, 2.0 / np.maximum(n, 1e-12))[:, None]


def run_episode(env, agent, seed=None):
    """Roll one episode with ``agent.act``; returns the final info dict plus ``return``."""
    obs = env.reset(seed=seed)
    total = 0.0
    while True:
        obs, r, term, trunc, info = env.step(agent.act(obs, deterministic=True))
        total += float(r[0])
        if term[0] or trunc[0]:
            return dict(info, **{"return": total})
