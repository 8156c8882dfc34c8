"""The soccer observation of either team, for a batch of envs (:mod:`sim.soccer` lists what each row holds).

One function, :func:`observe_batch`, builds the observation of the learning
team (``side="team"``) or of the opponents (``side="opponents"``) of several
:class:`sim.soccer.SoccerEnv` at once, in the slot layout of
:class:`sim.vec.VecEnv`. Both sides go through the same code with the roles
swapped -- "us" is the observing team, "them" the other -- so the opponents'
observation is the learning team's observation of the same situation seen
from the other end of the field (every entity is in the ego body frame, so
nothing is mirrored by hand: a robot of either team sees the goal it attacks
in ``attack goal`` and the ball where it is relative to itself).

Teammates are navigation's neighbour entities (:func:`sim.navigation_obs.neighbors_batch`
of the robots' shared states, :func:`sim.navigation_obs.robot_states`);
opponents are the same features of the other team's states
(:func:`sim.navigation_obs.neighbor_features`). Each row ends with the
paper's team flag (0 teammate, 1 opponent). A lone env's observation is the
case of one env, and every quantity is element-wise arithmetic on an env's
own numbers, so an env's rows do not depend on the batch or the padding.
"""

from __future__ import annotations

import numpy as np

from .frames import body_to_world, write_in_body_frames
from .navigation_obs import neighbor_features, neighbors_batch, robot_states
from .padding import padded

LOCAL_DIM = 15          # vel 2, yaw rate 1, command 3, ball pos 2, ball vel 2, attack goal 2, defend goal 2, time 1


def entity_dim(history_steps, ball_features=False):
    """Length of a teammate / opponent entity row: 9 + 2 * history_steps (+ 2 with ``ball_features``)."""
    return 9 + 2 * int(history_steps) + 2 * bool(ball_features)


def _local(pos, yaw, vel, omega, cmd, live, points, frac):
    """The ``local`` rows (E*M, 15): robots pos/vel (E, M, 2), yaw/omega (E, M), cmd (E, M, 3), live (E, M),
    world frame; ``points`` = [ball, ball velocity, attack goal, defend goal], each (E, 2); frac (E,)."""
    E, M = live.shape
    N = E * M
    c, s = np.cos(yaw).reshape(N), np.sin(yaw).reshape(N)
    p = pos.reshape(N, 2)
    ball, ball_v, attack, defend = (np.repeat(x, M, axis=0) for x in points)          # per env -> per slot
    local = np.zeros((N, LOCAL_DIM))
    write_in_body_frames(local[:, 0:2], vel.reshape(N, 2), c, s)
    local[:, 2] = omega.reshape(N)
    local[:, 3:6] = cmd.reshape(N, 3)
    write_in_body_frames(local[:, 6:8], ball - p, c, s)
    write_in_body_frames(local[:, 8:10], ball_v, c, s)
    write_in_body_frames(local[:, 10:12], attack - p, c, s)
    write_in_body_frames(local[:, 12:14], defend - p, c, s)
    local[:, 14] = np.repeat(frac, M)
    local[~live.reshape(N)] = 0.0
    return local


def _states(P, Y, V, Hs, C, H, stride):
    """Shared state vectors (n, 7 + 2H) of robots P (E, K, 2), Y (E, K), V (E, K, 2), history Hs (E, K, T, 2),
    commands C (E, K, 3); the short-goal slot carries where the last command leads in 1 s (as packing)."""
    n = P.shape[0] * P.shape[1]
    aim = P + body_to_world(C[..., :2], Y)
    return robot_states(P.reshape(n, 2), Y.reshape(n), V.reshape(n, 2),
                        Hs.reshape(n, Hs.shape[2], 2).transpose(1, 0, 2), aim.reshape(n, 2), H, stride)


def observe_batch(envs, slots, n_teammates, n_opponents, side="team"):
    """Observations of one side of several SoccerEnvs (same history options) in the slot layout.

    Env ``e`` owns rows ``e * slots ...``; each env's observing team has at most
    ``slots`` robots. Entity axes are padded to ``n_teammates`` and
    ``n_opponents``, each at least what any env shows (:meth:`SoccerEnv.entity_counts`).
    Returns ``local (E*slots, 15)``, ``agent_mask (E*slots,)``, ``teammates
    (E*slots, n_teammates, 9 + 2H)`` + ``teammates_mask``, ``opponents
    (E*slots, n_opponents, 9 + 2H)`` + ``opponents_mask`` (rows 2 longer with
    the envs' ``ball_features``: the ball minus that robot); body frames, zeros
    in every padded row and entity. A category the side does not observe
    (``observe_teammates`` / ``observe_opponents`` False) is all masked.
    """
    E, M, Kt, Ko = len(envs), int(slots), int(n_teammates), int(n_opponents)
    H, stride, with_ball = envs[0].H, envs[0].stride, envs[0].ball_features
    if any((env.H, env.stride, env.ball_features) != (H, stride, with_ball) for env in envs):
        raise ValueError("observe_batch: the envs differ in history_steps / history_stride / ball_features")
    T, N = H * stride + 1, E * M
    views = [env.view(side) for env in envs]
    us = [slice(v["us"][0], v["us"][1]) for v in views]
    them = [slice(v["them"][0], v["them"][1]) for v in views]
    n_us = np.array([s.stop - s.start for s in us])
    n_them = np.array([s.stop - s.start for s in them])
    see_t = np.array([v["observe_teammates"] for v in views])
    see_o = np.array([v["observe_opponents"] for v in views])
    if n_us.max(initial=0) > M or (see_t & (n_us - 1 > Kt)).any():
        raise ValueError(f"observe_batch: slots={M} / n_teammates={Kt} too few for {n_us.max()} robots of one env")
    live = np.arange(M) < n_us[:, None]                                                 # (E, M)
    K_them = max(int(n_them.max(initial=0)), Ko)
    them_live = np.arange(K_them) < n_them[:, None]                                     # (E, K_them)

    def gather(rows, mask, name):          # a world state array's rows of us / them, padded
        return padded(mask, [getattr(env.world, name)[r] for env, r in zip(envs, rows)])
    pos, yaw, vel, omega = (gather(us, live, k) for k in ("robot_pos", "robot_yaw", "robot_vel", "robot_omega"))
    opos, oyaw, ovel = (gather(them, them_live, k) for k in ("robot_pos", "robot_yaw", "robot_vel"))
    cmd = padded(live, [env.cmd[r] for env, r in zip(envs, us)])
    ocmd = padded(them_live, [env.cmd[r] for env, r in zip(envs, them)])
    hist = padded(live, [env.hist[-T:, r].transpose(1, 0, 2) for env, r in zip(envs, us)])          # (E, M, T, 2)
    ohist = padded(them_live, [env.hist[-T:, r].transpose(1, 0, 2) for env, r in zip(envs, them)])
    ball = np.stack([env.world.ball_pos for env in envs])                               # (E, 2) world
    ball_v = np.stack([env.world.ball_vel for env in envs])
    attack, defend = np.stack([v["attack_goal"] for v in views]), np.stack([v["defend_goal"] for v in views])
    frac = np.array([1.0 - env.steps / env.max_steps for env in envs])

    local = _local(pos, yaw, vel, omega, cmd, live, [ball, ball_v, attack, defend], frac)
    S = 7 + 2 * H                                                                       # shared state length
    st = _states(pos, yaw, vel, hist, cmd, H, stride).reshape(E, M, S)
    ost = _states(opos, oyaw, ovel, ohist, ocmd, H, stride).reshape(E, K_them, S)
    D, F = entity_dim(H, with_ball), entity_dim(H)          # row length; F - 1 = the flag's column
    nb, nb_mask = neighbors_batch(st, live, Kt, H)
    nb_mask &= np.repeat(see_t, M)[:, None]
    tm = np.zeros((N, Kt, D))
    tm[..., :F - 1] = np.where(nb_mask[..., None], nb, 0.0)                              # team flag 0
    others = np.broadcast_to(ost[:, None], (E, M, K_them, S)).reshape(N, K_them, S)
    op, _ = neighbor_features(st.reshape(N, S), others, H)
    op_mask = (live[:, :, None] & them_live[:, None, :] & see_o[:, None, None]).reshape(N, K_them)
    if op_mask[:, Ko:].any():
        raise ValueError(f"observe_batch: n_opponents={Ko} < the {int(n_them.max())} opponents one env shows")
    om = np.zeros((N, Ko, D))
    om[..., :F - 1] = op[:, :Ko]
    om[..., F - 1] = 1.0                                                                # team flag 1
    op_mask = op_mask[:, :Ko]
    if with_ball:                          # ball minus robot, observer's body frame: both are relative to the ego
        ball_body = local[:, None, 6:8]
        tm[..., F:] = np.where(nb_mask[..., None], ball_body - tm[..., 0:2], 0.0)
        om[..., F:] = ball_body - om[..., 0:2]
    om[~op_mask] = 0.0
    return {"local": local, "agent_mask": live.reshape(N), "teammates": tm, "teammates_mask": nb_mask,
            "opponents": om, "opponents_mask": op_mask}
