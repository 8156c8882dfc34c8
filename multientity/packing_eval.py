"""Seeded, batched evaluation of packing policies, and the per-decision contact features the
packing report searches for behaviours with (a robot pushing with its side, two robots squeezing
a box).

Episode ``k`` of an evaluation is ``PackingEnv.reset(seed=seed + k)``, so two policies evaluated
with the same ``seed`` face the same episodes. All the episodes of one evaluation are stepped
together (``PackingEnv.step_batch`` / ``observe_batch``, one pass over all envs). A policy's
actions for a batch can differ in the last bit from those for one episode (BLAS blocks rows by
count), so an episode may end differently from its single-env twin; every packing number of the
report comes from this batched runner.
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

import sim
from rl import load_policy
from sim.packing import BOX_SIZE, DISTANCE_MAX, PackingEnv
from sim.world import ROBOT_SIZE

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT_CHECKPOINT = ROOT / "checkpoints" / "packing_gee.npz"
FULL_RANGE = {"robot_distance": (2.0, DISTANCE_MAX), "box_distance": (1.5, DISTANCE_MAX)}
# options of a training run that an evaluation sets itself
_EPISODE_OPTIONS = ("n_robots", "n_boxes", "curriculum", "curriculum_level", "robot_distance", "box_distance",
                    "time_limit_s", "record", "seed")


def load_packing_policy(path, option: str = "--checkpoint"):
    """The packing policy at ``path``; ValueError naming the problem (missing file, bad file,
    a policy of another task)."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f"{option}: no packing checkpoint at {p} (the shipped one is "
                         f"checkpoints/packing_gee.npz; train one with `multientity train packing` "
                         f"and pass its policy.npz with {option})")
    policy = load_policy(p)
    task = policy.spec.get("extra", {}).get("task")
    if task != "packing":
        raise ValueError(f"{p}: a policy for task {task!r}, not packing")
    return policy


def packing_env_kwargs(policy, n_robots: int, n_boxes: int, time_limit_s: float) -> dict:
    """``sim.make("packing", ...)`` options for evaluating ``policy``: the observation options it was
    trained with, the full spawn range (robots 2-10 m, boxes 1.5-10 m), no curriculum, fixed counts.
    ValueError when the policy's stored observation layout differs from what the env gives."""
    opts = {k: v for k, v in dict(policy.spec.get("extra", {}).get("env_options", {})).items()
            if k not in _EPISODE_OPTIONS}
    opts.update(FULL_RANGE, n_robots=int(n_robots), n_boxes=int(n_boxes), curriculum=False,
                time_limit_s=float(time_limit_s))
    env = sim.make("packing", record=False, **opts)
    want = dict(local_dim=env.local_dim, entity_dims=dict(env.entity_dims), action_dim=env.action_dim)
    have = policy.spec.get("obs_layout")
    if have is not None and (have["local_dim"], dict(have["entity_dims"]), have["action_dim"]) != (
            want["local_dim"], want["entity_dims"], want["action_dim"]):
        raise ValueError(f"the packing policy was trained on observation layout {have}, this environment "
                         f"gives {want}")
    return opts


def run_packing_batched(env_kwargs: dict, agent, episodes: int, seed: int = 0, record: bool = False,
                        before=None, after=None, progress: str | None = None):
    """Run ``episodes`` seeded packing episodes (episode k: ``reset(seed=seed + k)``) in one batch.

    ``agent.act(obs, deterministic=True)`` acts for all live envs at once. Optional hooks, each
    called once per decision with ``ks`` (the episode indices still running) and ``batch`` (their
    envs): ``before(ks, batch, obs)`` with the batch observation the actions are computed from,
    ``after(ks, batch)`` once the decision has been simulated (contact flags of that decision in
    ``env.world.contact_*``). Returns ``(results, envs)``: one dict per episode (``seed``,
    ``success``, ``completion_time_s`` (None unless success), ``boxes_in_site``, ``n_boxes``,
    ``n_robots``, ``time_s``) and the envs (``record=True`` keeps their snapshots for GIFs).
    ``progress``: a label; prints the decisions done with an ETA (at most the time limit's decisions).
    """
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    envs = [sim.make("packing", **dict(env_kwargs, record=record)) for _ in range(int(episodes))]
    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
    active, results, t0, step = list(range(len(envs))), {}, time.perf_counter(), 0
    max_steps = envs[0].max_steps
    while active:
        step += 1
        if progress and (step % max(1, max_steps // 5) == 0):
            el = time.perf_counter() - t0
            print(f"  {progress}: decision {step}/{max_steps}, {len(active)} of {len(envs)} episodes running, "
                  f"ETA <= {el / step * (max_steps - step):.0f} s", flush=True)
        batch = [envs[k] for k in active]
        slots = max(env.n_agents for env in batch)
        counts = {"neighbors": max(env.n_agents for env in batch) - 1,
                  "boxes": max(env.n_boxes for env in batch)}
        obs = PackingEnv.observe_batch(batch, slots, counts)
        if before is not None:
            before(active, batch, obs)
        act = agent.act(obs, deterministic=True)
        _, success, truncated, _ = PackingEnv.step_batch(
            batch, [act[i * slots:i * slots + env.n_agents] for i, env in enumerate(batch)])
        if after is not None:
            after(active, batch)
        still = []
        for i, k in enumerate(active):
            if success[i] or truncated[i]:
                env = envs[k]
                results[k] = {"seed": seed + k, "success": bool(success[i]),
                              "completion_time_s": float(env.completion_time_s) if success[i] else None,
                              "boxes_in_site": int(env.in_site.sum()), "n_boxes": int(env.n_boxes),
                              "n_robots": int(env.n_agents), "time_s": env.steps * env.dt}
            else:
                still.append(k)
        active = still
    return [results[k] for k in range(len(envs))], envs


# ---- contact features -----------------------------------------------------------------------
# Where a touching box sits relative to the robot: the robot is a 0.8 m (x, forward) by 0.5 m
# (y, left) rectangle, the box a 0.5 m square. The box's centre in the robot's body frame,
# divided by the half-extents of their Minkowski sum, tells which face it touches: |y| / 0.5 >
# |x| / 0.65 is a long side (left or right), otherwise the front or back.
HALF_X, HALF_Y = (ROBOT_SIZE[0] + BOX_SIZE) / 2, (ROBOT_SIZE[1] + BOX_SIZE) / 2
PUSH_SPEED = 0.3          # m/s: a box slower than this is not being transported


def contact_faces(env) -> np.ndarray:
    """(R, B) int for the decision just simulated: 0 no contact, 1 the box at the robot's front or
    back, 2 at its left or right side (:data:`HALF_X`, :data:`HALF_Y`)."""
    w = env.world
    d = w.box_pos[None, :, :] - w.robot_pos[:, None, :]                                  # (R, B, 2)
    c, s = np.cos(w.robot_yaw)[:, None], np.sin(w.robot_yaw)[:, None]
    bx, by = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]               # body frame
    side = np.abs(by) / HALF_Y > np.abs(bx) / HALF_X
    return np.where(w.contact_robot_box, np.where(side, 2, 1), 0)


def box_towards_site(env) -> np.ndarray:
    """(B,) bool: the box moves towards the site's centre faster than :data:`PUSH_SPEED` (m/s)."""
    w = env.world
    d = np.maximum(np.hypot(w.box_pos[:, 0], w.box_pos[:, 1]), 1e-9)
    return -(w.box_vel * w.box_pos).sum(1) / d > PUSH_SPEED


def longest_run(flags) -> tuple[int, int]:
    """(length, start index) of the longest run of True in a 1-D sequence ((0, 0) if none)."""
    best, start, run = (0, 0), 0, 0
    for i, f in enumerate(flags):
        run = run + 1 if f else 0
        if run == 1:
            start = i
        if run > best[0]:
            best = (run, start)
    return best


class ContactLog:
    """An ``after`` hook of :func:`run_packing_batched`: per episode, per decision, the contact
    faces (R, B), which boxes move towards the site (B,) and the boxes in the site (B,), plus the
    robots' and boxes' positions (R, 2), (B, 2) m and the robots' headings (R,) rad, world frame."""

    def __init__(self):
        self.faces, self.moving, self.inside, self.robot_pos, self.robot_yaw, self.box_pos = {}, {}, {}, {}, {}, {}

    def __call__(self, ks, batch):
        for k, env in zip(ks, batch):
            w = env.world
            for store, value in ((self.faces, contact_faces(env)), (self.moving, box_towards_site(env)),
                                 (self.inside, env.in_site.copy()), (self.robot_pos, w.robot_pos.copy()),
                                 (self.robot_yaw, w.robot_yaw.copy()), (self.box_pos, w.box_pos.copy())):
                store.setdefault(k, []).append(value)

    def side_push(self, k) -> np.ndarray:
        """(T,) bool per decision of episode k: some robot touches a box outside the site with its
        side while that box moves towards the site."""
        f, m, i = (np.array(x) for x in (self.faces[k], self.moving[k], self.inside[k]))
        return ((f == 2) & (m & ~i)[:, None, :]).any(axis=(1, 2))

    def front_push(self, k) -> np.ndarray:
        """(T,) bool: the same with the box at a robot's front or back (and at no robot's side)."""
        f, m, i = (np.array(x) for x in (self.faces[k], self.moving[k], self.inside[k]))
        return ((f == 1) & (m & ~i)[:, None, :]).any(axis=(1, 2)) & ~self.side_push(k)

    def squeeze(self, k) -> np.ndarray:
        """(T,) bool: some box outside the site is touched by two or more robots at once."""
        f, i = np.array(self.faces[k]), np.array(self.inside[k])
        return (((f > 0).sum(axis=1) >= 2) & ~i).any(axis=1)

    def opposite_sides(self, k, t) -> bool:
        """At decision t of episode k: two robots touching one box stand on opposite sides of it
        (the vectors from the box to them at more than 90 degrees)."""
        f, rp, bp = np.array(self.faces[k][t]), self.robot_pos[k][t], self.box_pos[k][t]
        for b in range(f.shape[1]):
            r = np.flatnonzero(f[:, b] > 0)
            for i in range(len(r)):
                for j in range(i + 1, len(r)):
                    if np.dot(rp[r[i]] - bp[b], rp[r[j]] - bp[b]) < 0:
                        return True
        return False

    def side_of(self, k, ts) -> str:
        """Which side robot 0 holds the box with over the decisions ``ts`` of episode k: "left",
        "right" or "both" (the box's body-frame y > 0 is left)."""
        ys = []
        for t in ts:
            d = self.box_pos[k][t][0] - self.robot_pos[k][t][0]
            th = self.robot_yaw[k][t][0]
            ys.append(-np.sin(th) * d[0] + np.cos(th) * d[1])
        left = np.mean(np.array(ys) > 0)
        return "left" if left > 0.9 else "right" if left < 0.1 else "both"
