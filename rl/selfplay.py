"""Self-play for soccer: the learning team plays earlier snapshots of itself.

The paper says only that "robots on the opponent team are equipped with
earlier policies used against the training team". Made concrete here:

- an **opponent pool** of at most ``pool_size`` snapshots of the learner
  (parameters and observation statistics, copied); it starts with the
  initial policy, and when it is full the oldest snapshot leaves (FIFO);
- **a snapshot joins** after an update when the learner's win rate over its
  last ``window`` matches against the pool reaches ``win_threshold`` and at
  least ``min_iterations`` iterations have passed since the last one joined
  (the window then starts afresh: the new snapshot is a new opponent);
- **per match** (each env's episode) the opponent is the newest snapshot
  with probability ``p_latest``, else one drawn uniformly from the pool;
- optionally, **scripted opponents in the mix**: a match is against the
  scripted bot (``"bot"``, :mod:`sim.soccer_bot`) with probability ``p_bot``, its
  strength drawn uniformly from ``[bot_strength_min, bot_strength_max]`` (a
  range below 1 keeps the full-strength bot, the yardstick, out of
  training), or against robots
  that stand still with probability ``p_still``, else against the pool as
  above. With ``bot_strength_step > 0`` the range's upper end is a
  **curriculum**: it starts at ``bot_strength_max`` and rises by the step (to
  at most 1, the yardstick's strength) each time the learner's win rate over
  its last ``window`` matches against the mixed-in bot reaches
  ``bot_win_threshold``; that window then starts afresh, at the new strength
  (the column ``mix_bot_strength_max`` logs the upper end). These matches
  are not pool matches: they are logged in their own
  columns (``mix_bot_*_rate``, ``mix_still_*_rate`` over their last
  ``window`` matches) and never count towards a snapshot joining. With both
  probabilities 0 (the default) the pool's RNG draws exactly what it drew
  before the option existed;
- opponents act **deterministically** (the Beta mean), and they live inside
  the environment (:meth:`sim.soccer.SoccerEnv.set_opponent`), so only the
  learning team's transitions reach PPO;
- the pool, its RNG, the window and each env's current opponent are part of
  the trainer's checkpoint and are restored bit for bit (episodes in flight
  restart on resume, as for every pymunk task; each env keeps its opponent).

:class:`SelfPlayVecEnv` wraps a soccer :class:`sim.vec.VecEnv` and speaks the
trainer's optional venv hooks (``rl/run.py``): ``attach_learner`` (the
network the pool snapshots), ``after_update`` (the snapshot rule; its dict
joins the iteration's row of progress.csv), ``trainer_state`` /
``load_trainer_state`` (the checkpoint). Everything else is the wrapped
VecEnv's.

Matches against zero opponents (the task trains on 0-3) are not counted as
matches against the pool.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass

import numpy as np

from gee.checkpoint import build_actor_critic
from .normalizer import ObsNormalizer
from .policy import Policy

OUTCOMES = ("win", "draw", "loss")
SCRIPTED = ("bot", "still")                     # opponents of the mix that are not pool snapshots


@dataclass
class SelfPlayConfig:
    """How the opponent pool grows and how opponents are drawn (module docstring)."""

    pool_size: int = 8             # snapshots kept at most (FIFO: the oldest leaves)
    p_latest: float = 0.5          # probability a match is against the newest snapshot (else uniform over the pool)
    win_threshold: float = 0.6     # win rate vs the pool over the window that lets a snapshot join
    min_iterations: int = 50       # iterations between two snapshots joining, at least
    window: int = 200              # matches (with >= 1 opponent) the win rate is measured over
    seed: int = 0                  # seed of the pool's RNG (opponent draws)
    p_bot: float = 0.0             # probability a match is against the scripted bot instead of the pool
    p_still: float = 0.0           # probability a match is against robots that stand still instead of the pool
    bot_strength_min: float = 1.0  # the mixed-in bot's strength is drawn uniformly from [min, max] ...
    bot_strength_max: float = 1.0  # ... (max < 1 keeps the full-strength bot, the yardstick, unseen)
    bot_strength_step: float = 0.0  # > 0: max rises by this (to <= 1) when the win rate vs the mixed bot ...
    bot_win_threshold: float = 0.6  # ... over its last `window` bot matches reaches this (step 0: max is fixed)

    def __post_init__(self):
        for name in ("pool_size", "min_iterations", "window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"SelfPlayConfig.{name} must be an integer >= 1, got {v!r}")
        for name in ("p_latest", "win_threshold", "p_bot", "p_still", "bot_strength_min", "bot_strength_max",
                     "bot_strength_step", "bot_win_threshold"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise ValueError(f"SelfPlayConfig.{name} must be in [0, 1], got {v!r}")
        if self.bot_strength_min > self.bot_strength_max:
            raise ValueError(f"SelfPlayConfig.bot_strength_min must be <= bot_strength_max, got "
                             f"{self.bot_strength_min} > {self.bot_strength_max}")
        if self.bot_strength_step > 0.0 and self.p_bot == 0.0:
            raise ValueError("SelfPlayConfig.bot_strength_step needs p_bot > 0 (a bot in the mix to raise)")
        if self.p_bot + self.p_still > 1.0:
            raise ValueError(f"SelfPlayConfig.p_bot + p_still must be <= 1, got {self.p_bot} + {self.p_still}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"SelfPlayConfig.seed must be an integer, got {self.seed!r}")


class SelfPlayVecEnv:
    """A soccer VecEnv whose opponents are drawn per match from a pool of the learner's snapshots."""

    def __init__(self, venv, config: SelfPlayConfig | None = None):
        if getattr(venv, "task", None) != "soccer":
            raise ValueError(f"self-play needs a soccer VecEnv, got task {getattr(venv, 'task', None)!r}")
        self.venv, self.cfg = venv, config or SelfPlayConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.pool = []                                    # dicts: id, iteration, params, norm, policy
        self.next_id = 0
        # what each env plays its current match against: a pool id (int), "still" or ["bot", strength]
        self.assigned = [None] * venv.n_envs
        self.window = collections.deque(maxlen=self.cfg.window)   # outcomes of the last matches vs the pool
        self.mixed = {k: collections.deque(maxlen=self.cfg.window) for k in SCRIPTED}   # ... vs scripted ones
        self.last_join = 0                                # iteration the newest snapshot joined
        self.bot_strength_now = self.cfg.bot_strength_max  # upper end of the mixed bot's strength (curriculum)
        self.totals = dict.fromkeys(OUTCOMES, 0)          # matches vs the pool since the start
        self._learner = None

    def __getattr__(self, name):                          # the VecEnv protocol: the wrapped batch's
        if name == "venv":
            raise AttributeError(name)
        return getattr(self.venv, name)

    # ---- the pool ----------------------------------------------------------------
    def attach_learner(self, ac, obs_norm, action_low, action_high):
        """The network whose snapshots join the pool (called by the trainer before reset)."""
        self._learner = (ac, obs_norm, np.asarray(action_low, float), np.asarray(action_high, float))

    def _entry(self, pid, iteration, params, norm_state):
        ac, _, low, high = self._learner
        copy = build_actor_critic(ac.spec(), params, where=f"self-play snapshot {pid}")
        norm = ObsNormalizer.from_state_dict(norm_state) if norm_state else None
        return {"id": pid, "iteration": int(iteration), "params": {k: v.copy() for k, v in params.items()},
                "norm": {k: np.array(v, copy=True) for k, v in norm_state.items()},
                "policy": Policy(copy, low, high, {}, norm)}

    def snapshot(self, iteration: int) -> int:
        """Copy the learner into the pool (the oldest leaves when full); returns the new snapshot's id."""
        if self._learner is None:
            raise RuntimeError("attach_learner(ac, obs_norm, low, high) must come before the first snapshot")
        ac, norm, _, _ = self._learner
        entry = self._entry(self.next_id, iteration, ac.params, norm.state_dict() if norm is not None else {})
        self.pool.append(entry)
        if len(self.pool) > self.cfg.pool_size:
            self.pool.pop(0)
        self.next_id += 1
        self.last_join = int(iteration)
        return entry["id"]

    def draw(self) -> dict:
        """A pool entry for one match: the newest with probability p_latest, else uniform."""
        if self.rng.random() < self.cfg.p_latest:
            return self.pool[-1]
        return self.pool[int(self.rng.integers(len(self.pool)))]

    def draw_match(self):
        """What one match is against: ``["bot", strength]`` with probability p_bot, ``"still"`` with
        probability p_still, else a pool id from :meth:`draw`. With both 0 no extra number is drawn."""
        cfg = self.cfg
        if cfg.p_bot + cfg.p_still > 0.0:
            u = self.rng.random()
            if u < cfg.p_bot:
                lo, hi = cfg.bot_strength_min, self.bot_strength_now
                return ["bot", float(lo) if lo == hi else float(lo + (hi - lo) * self.rng.random())]
            if u < cfg.p_bot + cfg.p_still:
                return "still"
        return self.draw()["id"]

    def _by_id(self, pid):
        for entry in self.pool:
            if entry["id"] == pid:
                return entry
        return None

    def _assign(self, e, choice):
        """Env ``e`` plays ``choice`` (a pool id, "still" or ["bot", strength]) from its next decision on."""
        self.assigned[e] = choice
        if choice == "still":
            self.venv.envs[e].set_opponent("still")
        elif isinstance(choice, list):
            self.venv.envs[e].set_opponent("bot", bot_strength=choice[1])
        else:
            self.venv.envs[e].set_opponent(self._by_id(choice)["policy"])

    @staticmethod
    def _kind(choice):
        return choice if choice == "still" else "bot" if isinstance(choice, list) else "pool"

    # ---- the VecEnv protocol ------------------------------------------------------
    def reset(self):
        """Every env gets an opponent (kept if it has one from a restored checkpoint), then the batch resets."""
        if not self.pool:
            self.snapshot(0)                              # the initial policy is the first opponent
        for e in range(self.venv.n_envs):
            kept = self.assigned[e]
            if kept is None or (self._kind(kept) == "pool" and self._by_id(kept) is None):
                kept = self.draw_match()
            self._assign(e, kept)
        return self.venv.reset()

    def step(self, actions):
        """The batch's step; each ended match is scored against its opponent, which is then redrawn."""
        obs, rew, term, trunc, info = self.venv.step(actions)
        for ep in info["episodes"]:
            choice = self.assigned[ep["env"]]
            if ep["n_opponents"] > 0:
                kind = self._kind(choice)
                if kind == "pool":
                    self.window.append(ep["outcome"])
                    self.totals[ep["outcome"]] += 1
                else:
                    self.mixed[kind].append(ep["outcome"])
            ep["opponent_id"] = choice
            self._assign(ep["env"], self.draw_match())    # from the next decision of its new match on
        return obs, rew, term, trunc, info

    def rates(self) -> dict:
        """Win / draw / loss rates over the pool's window (nan before any match against the pool), and
        over each scripted opponent's window (``mix_bot_*``, ``mix_still_*``) when the mix holds it."""
        def of(outcomes):
            n = len(outcomes)
            return [sum(x == o for x in outcomes) / n if n else float("nan") for o in OUTCOMES]
        out = dict(zip((f"pool_{o}_rate" for o in OUTCOMES), of(self.window)))
        for kind, p in (("bot", self.cfg.p_bot), ("still", self.cfg.p_still)):
            if p > 0.0:                                   # columns only for what the mix holds
                out.update(zip((f"mix_{kind}_{o}_rate" for o in OUTCOMES), of(self.mixed[kind])))
        if self.cfg.p_bot > 0.0:
            out["mix_bot_strength_max"] = self.bot_strength_now
        return out

    def after_update(self, iteration: int) -> dict:
        """The snapshot rule after iteration ``iteration``; returns the columns for progress.csv."""
        r = self.rates()
        joined = (len(self.window) == self.cfg.window and r["pool_win_rate"] >= self.cfg.win_threshold
                  and iteration - self.last_join >= self.cfg.min_iterations)
        if joined:
            self.snapshot(iteration)
            self.window.clear()
        bots = self.mixed["bot"]
        if (self.cfg.bot_strength_step > 0.0 and self.bot_strength_now < 1.0 and len(bots) == self.cfg.window
                and r["mix_bot_win_rate"] >= self.cfg.bot_win_threshold):
            # the bot curriculum: a harder bot from the next match on; its window measures the new strength
            self.bot_strength_now = min(1.0, round(self.bot_strength_now + self.cfg.bot_strength_step, 12))
            bots.clear()
        return dict(r, pool_size=len(self.pool), pool_newest_iteration=self.pool[-1]["iteration"],
                    snapshot_joined=int(joined))

    # ---- checkpoint ---------------------------------------------------------------
    def trainer_state(self):
        """(arrays, JSON-able dict) of everything above; :meth:`load_trainer_state` is its inverse."""
        arrays = {}
        for entry in self.pool:
            arrays.update({f"pool/{entry['id']}/params/{k}": v for k, v in entry["params"].items()})
            arrays.update({f"pool/{entry['id']}/norm/{k}": v for k, v in entry["norm"].items()})
        state = {"config": dataclasses.asdict(self.cfg), "rng": self.rng.bit_generator.state,
                 "pool": [[e["id"], e["iteration"]] for e in self.pool], "next_id": self.next_id,
                 "assigned": self.assigned, "window": list(self.window), "last_join": self.last_join,
                 "totals": self.totals, "mixed": {k: list(v) for k, v in self.mixed.items()},
                 "bot_strength_now": self.bot_strength_now}
        return arrays, state

    def load_trainer_state(self, arrays, state) -> None:
        if self._learner is None:
            raise RuntimeError("attach_learner(...) must come before load_trainer_state")
        # a checkpoint from before a config field existed holds that field's default
        saved = {**dataclasses.asdict(SelfPlayConfig()), **state["config"]}
        if saved != dataclasses.asdict(self.cfg):
            raise ValueError(f"the checkpoint's self-play config {state['config']} differs from this run's "
                             f"{dataclasses.asdict(self.cfg)}")
        if len(state["assigned"]) != self.venv.n_envs:
            raise ValueError(f"self-play state is for {len(state['assigned'])} envs, this batch has "
                             f"{self.venv.n_envs}")
        self.rng.bit_generator.state = state["rng"]
        self.pool = []
        for pid, iteration in state["pool"]:
            pre = f"pool/{pid}/"
            params = {k[len(pre + "params/"):]: v for k, v in arrays.items() if k.startswith(pre + "params/")}
            norm = {k[len(pre + "norm/"):]: v for k, v in arrays.items() if k.startswith(pre + "norm/")}
            self.pool.append(self._entry(pid, iteration, params, norm))
        self.next_id, self.last_join = int(state["next_id"]), int(state["last_join"])
        self.assigned = list(state["assigned"])
        self.window = collections.deque(state["window"], maxlen=self.cfg.window)
        self.mixed = {k: collections.deque(state.get("mixed", {}).get(k, []), maxlen=self.cfg.window)
                      for k in SCRIPTED}
        self.totals = dict(state["totals"])
        self.bot_strength_now = float(state.get("bot_strength_now", self.cfg.bot_strength_max))
