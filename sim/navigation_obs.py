"""The navigation observation: shared robot states, neighbour entities, and the batch builder.

Every name here is also importable from :mod:`sim.navigation`, whose
docstring lists what each row holds. A robot's ``neighbors`` rows are a pure
function of the robots' shared state vectors (:func:`robot_states`, layout
:func:`state_slices`) computed by :func:`neighbor_features`; the env and a
deployed robot process (``multientity/deploy_robot.py``) call the same function, so both
see bit-identical neighbour entities. :func:`observe_batch` builds the
observations of several envs at once; a lone env's observation is its
one-env case (``NavigationEnv._obs`` in :mod:`sim.navigation`).
"""

from __future__ import annotations

import functools

import numpy as np

from .frames import write_in_body_frames
from .padding import pad_entities, padded
from .world import local_maps


def state_dim(history_steps=3):
    """Length of one robot's shared state vector: 7 + 2 * history_steps."""
    return 7 + 2 * int(history_steps)


def state_slices(history_steps=3):
    """Field -> slice of a shared state vector (layout of :func:`robot_states`)."""
    H = int(history_steps)
    return {"pos": slice(0, 2), "yaw": slice(2, 3), "vel": slice(3, 5),
            "past_pos": slice(5, 5 + 2 * H), "short_goal": slice(5 + 2 * H, 7 + 2 * H)}


def robot_states(pos, yaw, vel, hist, short_goal_w, history_steps, history_stride):
    """The state vector each robot shares (what a deployed robot publishes to the hub).

    pos (R, 2) m, yaw (R,) rad, vel (R, 2) m/s, short_goal_w (R, 2) m, all world
    frame; hist (T, R, 2) m the position history of the robots, one row per
    decision, newest last, T >= H * stride + 1. Returns (R, 7 + 2H) float64:
    ``[x, y, yaw, vx, vy, past_1 (2), ..., past_H (2), goal_x, goal_y]`` with
    ``past_k`` the position ``k * history_stride`` decisions ago (see
    :func:`state_slices`). Values are copied, never recomputed, so a state
    carries exactly the env's numbers.
    """
    H, stride = int(history_steps), int(history_stride)
    pos = np.asarray(pos, dtype=np.float64)
    R = len(pos)
    out = np.empty((R, state_dim(H)))
    out[:, 0:2], out[:, 2], out[:, 3:5] = pos, yaw, vel
    if H:
        past = np.asarray(hist)[-1 - stride * np.arange(1, H + 1)]          # (H, R, 2)
        out[:, 5:5 + 2 * H] = past.transpose(1, 0, 2).reshape(R, 2 * H)
    out[:, 5 + 2 * H:7 + 2 * H] = short_goal_w
    return out


def neighbor_features(ego, others, history_steps, comm_radius=None):
    """Neighbour entities from shared states: the ``neighbors`` rows of the observation.

    ego (A, S) each ego robot's own state, others (A, K, S) the states of the
    K robots ego ``a`` sees (S = 7 + 2H, layout :func:`robot_states`, world
    frame). Returns ``features (A, K, 8 + 2H)`` in each ego's body frame --
    relative position (2, m), relative heading (cos, sin) (2), relative
    velocity ``R_a^T (v_j - v_a)`` (2, m/s), the neighbour's past positions
    relative to the ego's *current* pose (2H, m), the neighbour's short goal
    relative to the ego (2, m) -- and ``mask (A, K)`` bool: with
    ``comm_radius`` (m) set, neighbours farther away are False and their rows
    zero. Element-wise arithmetic only, so a row does not depend on the other
    rows (one robot computing its own row gets the env's numbers bit for bit).
    """
    H = int(history_steps)
    ego, others = np.asarray(ego, dtype=np.float64), np.asarray(others, dtype=np.float64)
    A, K = others.shape[0], others.shape[1]
    S = state_dim(H)
    if ego.shape != (A, S) or others.shape != (A, K, S):
        raise ValueError(f"neighbor_features: ego must be (A, {S}) and others (A, K, {S}) for "
                         f"history_steps={H}, got {ego.shape} and {others.shape}")
    p, yaw, v = ego[:, 0:2], ego[:, 2], ego[:, 3:5]
    c, s = np.cos(yaw), np.sin(yaw)

    def to_body(out, vec):
        write_in_body_frames(out, vec, c, s)

    nb = np.empty((A, K, 8 + 2 * H))
    mask = np.ones((A, K), dtype=bool)
    if K == 0:
        return nb, mask
    rel = others[..., 0:2] - p[:, None, :]
    to_body(nb[..., 0:2], rel)
    dyaw = others[..., 2] - yaw[:, None]
    nb[..., 2], nb[..., 3] = np.cos(dyaw), np.sin(dyaw)
    to_body(nb[..., 4:6], others[..., 3:5] - v[:, None, :])
    if H:        # positions k * stride decisions ago, relative to the ego's current pose
        rel_h = others[..., 5:5 + 2 * H].reshape(A, K, H, 2) - p[:, None, None, :]   # (A, K, H, 2)
        to_body(nb[..., 6:6 + 2 * H].reshape(A, K, H, 2), rel_h)
    to_body(nb[..., 6 + 2 * H:8 + 2 * H], others[..., 5 + 2 * H:7 + 2 * H] - p[:, None, :])
    if comm_radius is not None:
        mask = np.hypot(rel[..., 0], rel[..., 1]) <= comm_radius
        nb[~mask] = 0.0
    return nb, mask



@functools.lru_cache(maxsize=None)
def others_index(n):
    """(n, n - 1) int: row i lists the robots other than i, in index order (the neighbour order)."""
    out = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.intp).reshape(n, n - 1)
    out.flags.writeable = False                    # shared between calls
    return out


def neighbors_batch(states, live, n_neighbors, history_steps, comm_radius=None):
    """Every live slot's neighbour entities in a batch of envs, from the robots' shared states.

    ``states (E, M, S)`` (:func:`robot_states`, slot layout, padded slots
    anything), ``live (E, M)`` bool. Returns ``neighbors (E*M, n_neighbors,
    8 + 2H)`` and ``neighbors_mask (E*M, n_neighbors)``: slot ``m``'s others in
    index order (:func:`neighbor_features`), padded slots and padding zero.
    Navigation and packing observe their neighbours through it.
    """
    E, M, S = states.shape
    N = E * M
    nb, nb_mask = neighbor_features(states.reshape(N, S), states[:, others_index(M)].reshape(N, M - 1, S),
                                    history_steps, comm_radius)
    # neighbour k of a live ego is live iff k < (robots of its env) - 1: others are in index order
    real = (np.arange(M - 1)[None, None, :] < (live.sum(1) - 1)[:, None, None]) & live[:, :, None]
    nb_mask &= real.reshape(N, M - 1)
    nb[~nb_mask] = 0.0
    K = int(n_neighbors)
    return pad_entities(nb, K)[:, :K], pad_entities(nb_mask, K)[:, :K]


ENTITY_ORDERS = ("index", "distance")


def sort_by_distance(x, mask):
    """Entities of each row ordered nearest first, padding last: ``x (N, K, d)``, ``mask (N, K)`` -> both reordered.

    The distance is the norm of columns 0:2, the entity's body-frame position
    (m) in both navigation categories. Stable, so ties keep index order. Only
    the concatenation encoder sees the difference (a max-pool is invariant to
    the order): ``entity_order="distance"`` hands it the symmetry the GEE has
    built in.
    """
    key = np.where(mask, np.hypot(x[..., 0], x[..., 1]), np.inf)
    idx = np.argsort(key, axis=1, kind="stable")
    return np.take_along_axis(x, idx[..., None], 1), np.take_along_axis(mask, idx, 1)


def observe_batch(envs, slots, n_neighbors, n_goals):
    """The observations of several envs at once, in the slot layout of :class:`sim.vec.VecEnv`.

    ``envs`` NavigationEnvs with the same observation layout, each with at
    most ``slots`` robots; env ``e`` owns rows ``e * slots ...``. Entity axes
    are padded to ``n_neighbors`` (>= max robots - 1) and ``n_goals`` (>= max
    goals). Returns the batch dict (``local (E*slots, L)``, ``agent_mask``,
    ``neighbors (E*slots, n_neighbors, 8 + 2H)`` + mask, ``goals (E*slots,
    n_goals, 6)`` + mask), zeros in every padded row and entity.

    The one observation path: a lone env's observation (``NavigationEnv._obs``)
    is the case of one env. Every quantity is element-wise arithmetic on an env's own
    numbers, so an env's rows do not depend on the others in the batch or on
    the padding (``tests/test_sim_navigation.py`` checks them against the
    per-env code of ``tests/sim_reference.py``).
    """
    E, M = len(envs), int(slots)
    e0 = envs[0]
    H, stride, L = e0.H, e0.stride, e0.local_dim
    T = H * stride + 1
    worlds = [env.world for env in envs]
    live = np.arange(M) < np.array([env.n_agents for env in envs])[:, None]             # (E, M)
    goal_live = np.arange(n_goals) < np.array([env.n_goals for env in envs])[:, None]   # (E, n_goals)
    pos, yaw, vel, omega = (padded(live, [getattr(w, k) for w in worlds])
                            for k in ("robot_pos", "robot_yaw", "robot_vel", "robot_omega"))
    short = padded(live, [env.short_goal_w for env in envs])
    hist = padded(live, [env.hist[-T:].transpose(1, 0, 2) for env in envs]).transpose(2, 0, 1, 3)  # (T, E, M, 2)
    frac = padded(live, [np.full(env.n_agents, 1.0 - env.steps / env.max_steps) for env in envs])
    goals, reached = padded(goal_live, [env.goals for env in envs]), padded(goal_live, [env.reached for env in envs])
    local = np.zeros((E, M, L))
    if e0.n_map:
        local[live, 6:] = local_maps(worlds, e0.map_stride).reshape(-1, e0.n_map)
    N = E * M
    c, s = np.cos(yaw).reshape(N), np.sin(yaw).reshape(N)
    local = local.reshape(N, L)
    write_in_body_frames(local[:, 0:2], vel.reshape(N, 2), c, s)
    local[:, 2] = omega.reshape(N)
    write_in_body_frames(local[:, 3:5], (short - pos).reshape(N, 2), c, s)
    local[:, 5] = frac.reshape(N)
    states = robot_states(pos.reshape(N, 2), yaw.reshape(N), vel.reshape(N, 2), hist.reshape(T, N, 2),
                          short.reshape(N, 2), H, stride).reshape(E, M, -1)
    nb, nb_mask = neighbors_batch(states, live, n_neighbors, H, e0.comm_radius)
    gl = np.empty((E, M, n_goals, 6))
    gl_flat = gl.reshape(N, n_goals, 6)
    write_in_body_frames(gl_flat[..., 0:2], (goals[:, None, :, :] - pos[:, :, None, :]).reshape(N, n_goals, 2), c, s)
    dist = np.hypot(gl[..., 0], gl[..., 1])
    gl[..., 2] = dist
    gl[..., 3:5] = gl[..., 0:2] / np.maximum(dist, 1e-9)[..., None]
    gl[..., 5] = reached[:, None, :]
    gl_mask = (live[:, :, None] & goal_live[:, None, :]).reshape(N, n_goals)
    gl_flat[~gl_mask] = 0.0
    local[~live.reshape(N)] = 0.0
    if e0.entity_order == "distance":
        nb, nb_mask = sort_by_distance(nb, nb_mask)
        gl_flat, gl_mask = sort_by_distance(gl_flat, gl_mask)
    return {"local": local, "agent_mask": live.reshape(N), "neighbors": nb, "neighbors_mask": nb_mask,
            "goals": gl_flat, "goals_mask": gl_mask}
