"""What moves the soccer opponents (:mod:`sim.soccer`): resolving ``opponent=`` and computing its commands.

An opponent is one of ``"still"`` (zero commands), ``"bot"`` or a
:class:`sim.soccer_bot.SoccerBot` (reads the opponents' world state,
:meth:`sim.soccer.SoccerEnv.world_state` with ``view="opponents"``), a policy
(anything with ``.act(obs, deterministic=True)``, e.g. ``rl.load_policy``'s
result: duck-typed, sim imports nothing of rl or gee) or a callable
``fn(obs) -> (n_opponents, 3)``. Policies and callables receive the
opponents' own observation dict (:func:`sim.soccer_obs.observe_batch`, side
``"opponents"``). Whatever they return must be finite with shape
``(n_opponents, 3)``, body-frame ``(vx, vy, yaw_rate)``; anything else is a
ValueError raised before any env of the batch moves.
"""

from __future__ import annotations

import numpy as np

from .soccer_bot import SoccerBot
from .soccer_obs import observe_batch

KINDS = ("still", "bot", "policy", "callable")


def resolve(opponent, bot_strength=1.0):
    """``opponent`` -> (kind, object): kind one of :data:`KINDS`, object None for still. ValueError if unusable."""
    if isinstance(opponent, str):
        if opponent not in ("still", "bot"):
            raise ValueError(f"opponent must be 'still', 'bot', a SoccerBot, a policy with .act(obs, "
                             f"deterministic=True) or a callable fn(obs) -> (n_opponents, 3), got {opponent!r}")
        return opponent, (SoccerBot(bot_strength) if opponent == "bot" else None)
    if isinstance(opponent, SoccerBot):        # an env's own copy: a bot's state is one team's, re-seeded per match
        return "bot", SoccerBot(opponent.strength)
    if callable(getattr(opponent, "act", None)):
        return "policy", opponent
    if callable(opponent):
        return "callable", opponent
    raise ValueError(f"opponent must be 'still', 'bot', a SoccerBot, a policy (.act) or a callable, got {opponent!r}")


def commands(env, obs=None):
    """The opponents' commands (O, 3) of one SoccerEnv now, from their observation ``obs`` (policy and
    callable opponents only), validated."""
    O, kind, who = env.n_opponents, env.opponent_kind, env.opponent
    if kind == "still" or O == 0:
        return np.zeros((O, 3))
    try:
        if kind == "bot":
            out = who(env.world_state(view="opponents"))
        elif kind == "policy":
            out = who.act(obs, deterministic=True)
        else:
            out = who(obs)
        a = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"opponent {who!r} failed or returned no array of numbers: {err}") from err
    if a.shape != (O, 3):
        raise ValueError(f"opponent {who!r} returned shape {a.shape}, expected ({O}, 3) "
                         f"(n_opponents, body-frame vx vy yaw_rate)")
    if not np.isfinite(a).all():
        raise ValueError(f"opponent {who!r} returned non-finite commands (NaN or inf): {a.tolist()}")
    return a


def opponent_commands(envs):
    """Every env's opponent commands (O_e, 3) for this decision, body frame, validated (ValueError).

    The opponents' observations of the envs whose opponent is a policy or a
    callable are built in one pass; each opponent then gets its env's rows,
    cut to its own entity counts -- bit for bit its env's
    :meth:`sim.soccer.SoccerEnv.opponent_observation`.
    """
    need = [env for env in envs if env.n_opponents and env.opponent_kind in ("policy", "callable")]
    obs = {}
    if need:
        counts = [env.entity_counts("opponents") for env in need]
        M = max(env.n_opponents for env in need)
        batch = observe_batch(need, M, max(k["teammates"] for k in counts), max(k["opponents"] for k in counts),
                              side="opponents")
        for j, (env, k) in enumerate(zip(need, counts)):
            rows = slice(j * M, j * M + env.n_opponents)
            o = {"local": batch["local"][rows]}
            for c in ("teammates", "opponents"):
                o[c], o[c + "_mask"] = batch[c][rows, :k[c]], batch[c + "_mask"][rows, :k[c]]
            obs[id(env)] = o
    return [commands(env, obs.get(id(env))) for env in envs]
