"""The training loop around ``rl.ppo``: rollouts, logs, checkpoints, resume.

``train(venv, out_dir, iterations)`` runs Beta-PPO on a batched environment
that follows the environment protocol (``docs/architecture.md``: agent
slots, ``agent_mask``, auto-reset, ``info["final_obs"]``,
``info["episodes"]``). One iteration reads top to bottom in :func:`train`:

1. :func:`collect_rollout` -- ``T`` decisions of every live slot;
2. ``PPO.update`` -- epochs x minibatches of the clipped loss (``rl/ppo.py``);
3. :meth:`_Run.log` -- one row of ``<out_dir>/progress.csv`` and a progress
   line with an ETA;
4. every ``checkpoint_every`` iterations (and at the end)
   :meth:`_Run.save` -- ``<out_dir>/checkpoint.npz``, atomically: parameters,
   Adam state, learning rate, RNG state, step counts, the current
   observation, normaliser statistics and -- when the environment offers
   ``get_state()/set_state()`` -- the environment state, so
   ``train(..., resume=True)`` continues bit for bit as if never interrupted.
   Environments that cannot save episodes in flight (pymunk: ``sim.VecEnv``)
   offer ``progress_state()/restore_progress()`` instead: a resume then
   starts fresh episodes that continue the saved episode stream and
   curriculum levels;
5. optionally a validation of a snapshot (``validate``).

At the end it writes ``policy.npz`` (parameters, spec, normaliser
statistics) and ``learning_curves.png``. The file format is ``rl/policy.py``'s.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np

from gee import ActorCritic
from gee.checkpoint import atomic_path

from . import beta
from .normalizer import ObsNormalizer, RewardScaler
from .policy import _arch_in_order, _build_ac, load_checkpoint, load_policy, save_checkpoint
from .ppo import PPO, PPOConfig, RolloutStorage, bootstrap_time_outs

# "episodes" is the number of episodes in the statistics window (at most
# ``stats_window``) that return_mean, success_rate and episode_length_mean
# average over, not a running total. goal_fraction_mean: mean over the window
# of goals_reached / n_goals (tasks whose episodes report them, else empty);
# level_mean: mean curriculum level the episodes were played at.
CSV_FIELDS = ["iteration", "agent_steps", "env_steps", "time_s", "agent_steps_per_s", "episodes",
              "return_mean", "success_rate", "episode_length_mean", "surrogate_loss", "value_loss",
              "entropy", "kl", "clip_fraction", "explained_variance", "learning_rate", "grad_norm",
              "goal_fraction_mean", "level_mean"]
WINDOW_FIELDS = ("return", "success", "length", "goal_fraction", "level")     # one ended episode


@dataclass
class TrainConfig:
    """How long and how a run goes (the algorithm's settings are ``PPOConfig``)."""

    iterations: int                        # total PPO iterations (a resumed run counts those done)
    seed: int = 0                          # seeds the network init and the trainer RNG (actions, minibatches)
    checkpoint_every: int = 10             # iterations between checkpoints (and one at the end)
    stats_window: int = 100                # ended episodes the logged means average over
    verbose: bool = True                   # print a progress line per iteration
    plot: bool = True                      # write learning_curves.png at the end
    stop_after: int | None = None          # end after this many iterations of this call (checkpointing)
    max_seconds: float | None = None       # wall-time cap of this call (validation excluded)
    validate_every: int = 0                # iterations between validations (with ``validate``)

    def validate(self, with_validation: bool) -> "TrainConfig":
        """Raise ValueError naming the first bad field; returns self."""
        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)
        for name in ("iterations", "checkpoint_every", "stats_window"):
            if not is_int(getattr(self, name)) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if self.stop_after is not None and (not is_int(self.stop_after) or self.stop_after < 1):
            raise ValueError(f"stop_after must be None or an integer >= 1, got {self.stop_after!r}")
        if with_validation and (not is_int(self.validate_every) or self.validate_every < 1):
            raise ValueError(f"validate_every must be an integer >= 1 with validate, got {self.validate_every!r}")
        if self.max_seconds is not None and (isinstance(self.max_seconds, bool) or not isinstance(
                self.max_seconds, (int, float)) or not self.max_seconds > 0):
            raise ValueError(f"max_seconds must be None or a number > 0, got {self.max_seconds!r}")
        return self


# ----------------------------------------------------------------------------
# Small helpers: the protocol, CSV files
# ----------------------------------------------------------------------------

def _check_venv(venv):
    for name in ("n_slots", "action_dim", "local_dim", "entity_dims", "action_low", "action_high", "reset", "step"):
        if not hasattr(venv, name):
            raise ValueError(f"venv lacks {name!r}: it must follow the batched environment protocol "
                             "(docs/architecture.md)")
    m = int(venv.action_dim)
    low, high = np.asarray(venv.action_low, float), np.asarray(venv.action_high, float)
    if low.shape != (m,) or high.shape != (m,) or not np.all(high > low):
        raise ValueError(f"venv action bounds must be ({m},) with high > low, got {low} and {high}")
    return low, high


def _venv_dims(venv) -> dict:
    return dict(local_dim=int(venv.local_dim), entity_dims={c: int(d) for c, d in venv.entity_dims.items()},
                action_dim=int(venv.action_dim))


def _check_dims(arch: dict, venv, where: str):
    want = _venv_dims(venv)
    have = dict(local_dim=arch["local_dim"], entity_dims=dict(arch["entity_dims"]), action_dim=arch["action_dim"])
    if want != have:
        raise ValueError(f"{where} dimensions {have} do not match the environment's {want}")


def _select(obs, rows):
    return {k: v[rows] for k, v in obs.items()}


def _policy_obs(obs, categories):
    return {k: obs[k] for k in ["local"] + [k for c in categories for k in (c, c + "_mask")]}


def _fmt_eta(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def write_csv_atomic(path, rows, fieldnames=CSV_FIELDS):
    """Write ``rows`` (dicts) to the CSV file ``path`` whole, via a temporary file and
    ``os.replace``: a crash never leaves a partial file (nor the temporary one).
    Missing keys are left empty."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames)
        w.writeheader()
        w.writerows(rows)


def read_csv(path) -> list[dict]:
    """The rows of a ``progress.csv`` as dicts of floats."""
    with open(path, newline="") as f:
        return [{k: float(v) if v != "" else float("nan") for k, v in row.items()} for row in csv.DictReader(f)]


# ----------------------------------------------------------------------------
# The rollout
# ----------------------------------------------------------------------------

def _scatter(rows, values, n, fill=0.0):
    """(n, ...) array holding ``values`` at the boolean ``rows`` and ``fill`` elsewhere."""
    out = np.full((n,) + values.shape[1:], fill, dtype=values.dtype)
    out[rows] = values
    return out


def collect_rollout(venv, obs, ppo, storage, rng, norm=None, scaler=None, window=None):
    """Fill ``storage`` with ``T = storage.num_steps`` decisions of every slot of ``venv``.

    The policy acts on the live slots only (``obs["agent_mask"]``); dead slots
    get a placeholder action the environment ignores and are never trained on.
    Per step: normalise the observation (``norm``, an ObsNormalizer frozen for
    the rollout), sample, step, mask the reward to live slots, scale it
    (``scaler``, a RewardScaler), and -- with ``cfg.bootstrap_time_outs`` --
    add ``gamma * V(final_obs)`` to the reward of time-outs (a time-out is
    then a cut of an endless task; without it the time limit is part of the
    task and a time-out is terminal like any other end). Ended episodes'
    metrics go to ``window`` (a deque). After the last step the normaliser
    takes in the rollout's raw observations and GAE is computed.

    Returns ``(obs, live_steps)``: the observation after the last step and
    the number of live agent-steps collected.
    """
    cfg, categories = ppo.cfg, storage.categories
    N, T = int(venv.n_slots), storage.num_steps
    low, high = np.asarray(venv.action_low, float), np.asarray(venv.action_high, float)
    prepare = (lambda o: norm.normalize(o)) if norm is not None else (lambda o: o)
    raw_seen = []
    storage.clear()
    steps_live = 0
    for _ in range(T):
        mask = np.asarray(obs["agent_mask"], bool)
        raw = _policy_obs(obs, categories)
        pobs = prepare(raw)
        a = ppo.act(_select(pobs, mask), rng)
        x = _scatter(mask, a["x"], N, 0.5)
        next_obs, reward, terminated, truncated, info = venv.step(beta.scale(x, low, high))
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        if np.any(mask & ~(terminated | truncated) & ~np.asarray(next_obs["agent_mask"], bool)):
            raise RuntimeError("environment protocol violated: a live slot went inactive without its "
                               "episode ending (slots may change only at auto-reset)")
        done = terminated | truncated
        reward = np.where(mask, reward, 0.0)
        if scaler is not None:
            reward = scaler.scale(reward, done, mask)
        if cfg.bootstrap_time_outs:
            time_out = truncated & ~terminated & mask
            final_v = np.zeros(N)
            if time_out.any():
                final_v[time_out] = ppo.value(_select(prepare(_policy_obs(info["final_obs"], categories)),
                                                      time_out))
            reward = bootstrap_time_outs(reward, truncated, terminated, final_v, cfg.gamma)
        storage.add(pobs, x, _scatter(mask, a["alpha"], N, 1.0), _scatter(mask, a["beta"], N, 1.0),
                    _scatter(mask, a["value"], N), _scatter(mask, a["log_prob"], N), reward, done, mask)
        if norm is not None:
            raw_seen.append(dict(raw, agent_mask=mask))
        for ep in info.get("episodes", ()) if window is not None else ():
            frac = ep["goals_reached"] / ep["n_goals"] if "goals_reached" in ep and "n_goals" in ep else np.nan
            window.append((float(ep["return"]), bool(ep["success"]), float(ep["length"]), float(frac),
                           float(ep.get("level", np.nan))))
        steps_live += int(mask.sum())
        obs = next_obs
    last_mask = np.asarray(obs["agent_mask"], bool)
    last_v = _scatter(last_mask, ppo.value(_select(prepare(_policy_obs(obs, categories)), last_mask)), N)
    storage.finish(last_v, cfg)
    for raw in raw_seen:                      # the statistics move only between rollouts
        norm.update(raw)
    if scaler is not None:
        scaler.commit()
    return obs, steps_live


# ----------------------------------------------------------------------------
# A run: what a checkpoint holds, and the loop
# ----------------------------------------------------------------------------

class _Run:
    """Everything that lives across iterations: network, PPO, RNG, normalisers, counters, logs.

    Built by :meth:`start` (a new run) or :meth:`restore` (from a checkpoint);
    :meth:`save` writes exactly what :meth:`restore` reads.
    """

    def __init__(self, venv, out_dir, ac, config: PPOConfig, opts: TrainConfig, extra_spec):
        self.venv, self.out_dir, self.ac, self.config, self.opts = venv, os.fspath(out_dir), ac, config, opts
        self.extra_spec = extra_spec
        self.low, self.high = _check_venv(venv)
        self.dims = _venv_dims(venv)
        self.arch = ac.spec()
        self.ppo = PPO(ac, config)
        self.rng = np.random.default_rng(opts.seed)
        self.norm = (ObsNormalizer({"local": self.dims["local_dim"], **self.dims["entity_dims"]})
                     if config.normalize_observations else None)
        self.scaler = RewardScaler(int(venv.n_slots), config.gamma) if config.scale_rewards else None
        self.storage = RolloutStorage(config.num_steps_per_env, list(self.dims["entity_dims"]))
        self.window = collections.deque(maxlen=int(opts.stats_window))
        self.iteration = self.agent_steps = self.env_steps = 0
        self.elapsed = 0.0                      # training wall time (s), validation excluded
        self.rows, self.val_rows, self.obs = [], [], None
        self.ckpt_path = os.path.join(self.out_dir, "checkpoint.npz")
        self.csv_path = os.path.join(self.out_dir, "progress.csv")
        self.val_path = os.path.join(self.out_dir, "validation.csv")

    # ---- building ------------------------------------------------------------
    @classmethod
    def start(cls, venv, out_dir, config, network, opts, extra_spec):
        config = (config or PPOConfig()).validate()
        dims = _venv_dims(venv)
        net = dict(network or {})
        for k, v in dims.items():
            if k in net and (dict(net[k]) if k == "entity_dims" else int(net[k])) != v:
                raise ValueError(f"network[{k!r}]={net[k]!r} does not match the environment's {v!r}")
            net[k] = v
        net.setdefault("seed", int(opts.seed))
        _check_batch(config, venv)
        run = cls(venv, out_dir, ActorCritic(**net), config, opts, extra_spec)
        os.makedirs(run.out_dir, exist_ok=True)
        run.obs = venv.reset()
        return run

    @classmethod
    def restore(cls, venv, out_dir, path, config, network, opts, extra_spec):
        params, spec, arrays = load_checkpoint(path)
        _check_dims(spec["architecture"], venv, f"checkpoint {path!r}")
        ck_cfg = PPOConfig.from_dict(spec["config"]).validate()
        if config is not None and config != ck_cfg:
            raise ValueError(f"config differs from the checkpoint's ({path!r}); pass config=None to resume")
        for k, v in (network or {}).items():
            have = spec["architecture"].get(k)
            if (list(v) if isinstance(v, (tuple, list)) else v) != have and not (
                    k == "dtype" and np.dtype(v).name == have):
                raise ValueError(f"network[{k!r}]={v!r} differs from the checkpoint's {have!r}")
        _check_batch(ck_cfg, venv)
        run = cls(venv, out_dir, _build_ac(_arch_in_order(spec), params, where=path), ck_cfg, opts, extra_spec)
        os.makedirs(run.out_dir, exist_ok=True)
        run.ppo.load_state_dict(arrays)
        if run.norm is not None:
            run.norm = ObsNormalizer.from_state_dict(arrays)
        if run.scaler is not None:
            run.scaler.load_state_dict(arrays)
        run.rng.bit_generator.state = spec["rng_state"]
        run.iteration, run.agent_steps, run.env_steps = spec["iteration"], spec["agent_steps"], spec["env_steps"]
        run.elapsed = spec.get("elapsed_s", 0.0)
        for values in zip(*(arrays[f"window/{k}"] for k in WINDOW_FIELDS)):
            run.window.append((float(values[0]), bool(values[1]), float(values[2]), float(values[3]),
                               float(values[4])))
        run.obs = run._restore_env(spec, arrays)
        if os.path.exists(run.csv_path):        # keep the rows up to the checkpoint, verbatim
            with open(run.csv_path, newline="") as f:
                run.rows = [r for r in csv.DictReader(f) if int(float(r["iteration"])) <= run.iteration]
        if os.path.exists(run.val_path):
            run.val_rows = [r for r in read_csv(run.val_path) if r["iteration"] <= run.iteration]
        return run

    def _restore_env(self, spec, arrays):
        venv = self.venv
        if "env_state" in spec and hasattr(venv, "set_state"):
            venv.set_state({k[4:]: v for k, v in arrays.items() if k.startswith("env/")}, spec["env_state"])
            return {k[4:]: v for k, v in arrays.items() if k.startswith("obs/")}
        if "env_progress" in spec and hasattr(venv, "restore_progress"):
            venv.restore_progress(spec["env_progress"])
            warnings.warn("the environment cannot save its episodes in flight: resuming with fresh episodes "
                          "that continue the saved episode stream and curriculum, so the run will not be "
                          "bit-identical to an uninterrupted one")
        else:
            warnings.warn("the environment has no get_state/set_state: resuming from fresh episodes, "
                          "so the run will not be bit-identical to an uninterrupted one")
        return venv.reset()

    # ---- files -----------------------------------------------------------------
    def spec(self) -> dict:
        sp = {"architecture": self.arch, "entity_order": list(self.arch["entity_dims"]),
              "obs_layout": self.dims, "action_low": self.low.tolist(), "action_high": self.high.tolist(),
              "config": self.config.to_dict(), "seed": int(self.opts.seed), "iteration": int(self.iteration),
              "agent_steps": int(self.agent_steps), "env_steps": int(self.env_steps),
              "elapsed_s": float(self.elapsed), "venv": type(self.venv).__name__}
        if self.extra_spec:
            sp["extra"] = self.extra_spec
        return sp

    def policy_arrays(self) -> dict:
        """What a deployed policy needs besides the parameters: the observation statistics."""
        return self.norm.state_dict() if self.norm is not None else {}

    def save(self):
        """The full trainer state to ``checkpoint.npz`` (atomic)."""
        arrays = dict(self.ppo.state_dict(), **self.policy_arrays())
        if self.scaler is not None:
            arrays.update(self.scaler.state_dict())
        arrays.update({f"obs/{k}": v for k, v in self.obs.items()})
        w = list(self.window)
        for j, (k, kind) in enumerate(zip(WINDOW_FIELDS, (float, bool, float, float, float))):
            arrays[f"window/{k}"] = np.array([x[j] for x in w], kind)
        sp = dict(self.spec(), rng_state=self.rng.bit_generator.state)
        if hasattr(self.venv, "get_state"):
            env_arrays, sp["env_state"] = self.venv.get_state()
            arrays.update({f"env/{k}": v for k, v in env_arrays.items()})
        elif hasattr(self.venv, "progress_state"):
            sp["env_progress"] = self.venv.progress_state()
        save_checkpoint(self.ckpt_path, self.ac.params, sp, arrays)

    def save_policy(self, path) -> str:
        save_checkpoint(path, self.ac.params, self.spec(), self.policy_arrays())
        return os.fspath(path)

    # ---- per iteration -------------------------------------------------------------
    def log(self, live_steps: int, stats: dict, seconds: float) -> dict:
        """Count the iteration, append its CSV row (file rewritten atomically) and return the row."""
        self.iteration += 1
        self.agent_steps += live_steps
        self.env_steps += self.config.num_steps_per_env * int(getattr(self.venv, "n_envs", 1))
        self.elapsed += seconds
        w = list(self.window)

        def mean(col):
            vals = [x[col] for x in w if np.isfinite(x[col])]
            return float(np.mean(vals)) if vals else ""
        row = {"iteration": self.iteration, "agent_steps": self.agent_steps, "env_steps": self.env_steps,
               "time_s": self.elapsed, "agent_steps_per_s": live_steps / seconds, "episodes": len(w),
               "return_mean": mean(0), "success_rate": mean(1), "episode_length_mean": mean(2),
               "goal_fraction_mean": mean(3), "level_mean": mean(4)}
        row.update({k: stats[k] for k in ("surrogate_loss", "value_loss", "entropy", "kl", "clip_fraction",
                                          "explained_variance", "learning_rate", "grad_norm")})
        self.rows.append(row)
        write_csv_atomic(self.csv_path, self.rows)
        return row

    def print_progress(self, row: dict, eta_s: float):
        def pct(k, name):
            return f"{name} {row[k]:6.1%}  " if row[k] != "" else ""
        print(f"[it {self.iteration:4d}/{self.opts.iterations}] "
              + (f"return {row['return_mean']:7.3f}  " if row["return_mean"] != "" else "(no episode ended yet)  ")
              + pct("success_rate", "success")
              + (f"len {row['episode_length_mean']:5.1f}  " if row["episode_length_mean"] != "" else "")
              + pct("goal_fraction_mean", "goals")
              + (f"level {row['level_mean']:.2f}  " if row["level_mean"] != "" else "")
              + f"vloss {row['value_loss']:.4f}  kl {row['kl']:.4f}  lr {row['learning_rate']:.1e}  "
              f"{row['agent_steps_per_s']:6.0f} agent-steps/s  ETA {_fmt_eta(eta_s)}", flush=True)

    def validate(self, validate) -> float:
        """Snapshot the policy, run ``validate`` on it, append a row to validation.csv; returns seconds."""
        t0 = time.perf_counter()
        snap = self.save_policy(os.path.join(self.out_dir, "snapshots", f"it_{self.iteration:06d}.npz"))
        result = validate(load_policy(snap))
        self.val_rows.append({"iteration": self.iteration, "agent_steps": self.agent_steps, "time_s": self.elapsed,
                              **{k: float(v) for k, v in result.items()}})
        write_csv_atomic(self.val_path, self.val_rows, list(self.val_rows[-1]))
        seconds = time.perf_counter() - t0
        if self.opts.verbose:
            print(f"[it {self.iteration:4d}] validation: " + "  ".join(f"{k} {v:.4g}" for k, v in result.items())
                  + f"  ({seconds:.0f} s)", flush=True)
        return seconds


def _check_batch(config: PPOConfig, venv):
    N, T = int(venv.n_slots), config.num_steps_per_env
    if config.num_mini_batches > N * T:
        raise ValueError(f"num_mini_batches={config.num_mini_batches} exceeds the {N * T} samples "
                         f"of a rollout ({N} slots x {T} steps)")


def train(venv, out_dir, iterations: int, config: PPOConfig | None = None, network: dict | None = None,
          resume=False, validate=None, extra_spec: dict | None = None, **options) -> dict:
    """Train a shared Beta-PPO policy on ``venv``; returns a summary dict.

    venv: batched environment (``docs/architecture.md``). out_dir: folder for
    ``progress.csv``, ``checkpoint.npz``, ``policy.npz``, ``learning_curves.png``.
    iterations and ``options``: the fields of :class:`TrainConfig` (``seed``,
    ``checkpoint_every``, ``stats_window``, ``verbose``, ``plot``,
    ``stop_after``, ``max_seconds``, ``validate_every``). config: PPOConfig.
    network: ``gee.ActorCritic`` keyword arguments besides the dimensions
    (``encoder``, ``encoder_hidden``, ``policy_hidden``, ``dtype``...);
    dimensions given here must match the environment's. resume: False, True
    (``out_dir/checkpoint.npz``) or a checkpoint path; config and network then
    come from the checkpoint (passing different ones is an error).
    extra_spec: JSON-able facts (e.g. task options) stored in the checkpoint
    spec. ``max_seconds`` ends the run after the iteration that crosses it,
    checkpointing and writing ``policy.npz`` and the curves as if it had
    reached ``iterations`` (``summary["budget_hit"]`` says so).
    validate: a function ``Policy -> dict`` of numbers (e.g. success on fixed
    seeded episodes), called every ``validate_every`` iterations and at the
    end; its rows (with iteration, agent-steps, training seconds) go to
    ``<out_dir>/validation.csv`` and the policy of each call to
    ``<out_dir>/snapshots/it_<iteration>.npz``. It must not touch the
    trainer's RNG or environments, so training is the same with or without
    it; its wall time is left out of ``time_s`` and of ``max_seconds``.

    Summary: ``out_dir``, ``checkpoint``, ``policy``, ``csv``, ``png``,
    ``iteration``, ``agent_steps``, ``last`` (the last CSV row),
    ``validation`` (its rows) and ``ac``.
    """
    # ---- check everything before any work ----
    opts = TrainConfig(iterations=iterations, **options).validate(validate is not None)
    if config is not None and not isinstance(config, PPOConfig):
        raise TypeError(f"config must be a PPOConfig, got {type(config).__name__}")
    _check_venv(venv)
    if resume:
        path = os.path.join(os.fspath(out_dir), "checkpoint.npz") if resume is True else os.fspath(resume)
        run = _Run.restore(venv, out_dir, path, config, network, opts, extra_spec)
        if run.iteration >= opts.iterations:
            raise ValueError(f"the checkpoint is already at iteration {run.iteration} >= "
                             f"iterations={opts.iterations}")
    else:
        run = _Run.start(venv, out_dir, config, network, opts, extra_spec)
    write_csv_atomic(run.csv_path, run.rows)

    # ---- the loop ----
    run_start, done_this_call, budget_hit, last = time.perf_counter(), 0, False, {}
    while run.iteration < opts.iterations:
        t0 = time.perf_counter()
        run.obs, live_steps = collect_rollout(venv, run.obs, run.ppo, run.storage, run.rng, run.norm,
                                              run.scaler, run.window)
        stats = run.ppo.update(run.storage, run.rng)
        last = run.log(live_steps, stats, time.perf_counter() - t0)
        done_this_call += 1
        run_s = time.perf_counter() - run_start
        budget_hit = opts.max_seconds is not None and run_s >= opts.max_seconds and run.iteration < opts.iterations
        stop = (opts.stop_after is not None and done_this_call >= opts.stop_after) or budget_hit
        if run.iteration % opts.checkpoint_every == 0 or run.iteration == opts.iterations or stop:
            run.save()
        if opts.verbose:
            eta = run_s / done_this_call * (opts.iterations - run.iteration)
            if opts.max_seconds is not None:
                eta = min(eta, max(0.0, opts.max_seconds - run_s))
            run.print_progress(last, eta)
        if validate is not None and (run.iteration % opts.validate_every == 0 or run.iteration == opts.iterations
                                     or budget_hit):
            run_start += run.validate(validate)         # validation does not count against the budget
        if stop:
            break

    # ---- the end ----
    summary = {"out_dir": run.out_dir, "checkpoint": run.ckpt_path, "csv": run.csv_path, "iteration": run.iteration,
               "agent_steps": run.agent_steps, "last": last, "ac": run.ac, "policy": None, "png": None,
               "budget_hit": budget_hit, "validation": run.val_rows}
    if run.iteration == opts.iterations or budget_hit:
        summary["policy"] = run.save_policy(os.path.join(run.out_dir, "policy.npz"))
        if opts.plot:
            from .plotting import plot_learning_curves
            summary["png"] = plot_learning_curves(run.csv_path, os.path.join(run.out_dir, "learning_curves.png"))
    if opts.verbose:
        print(f"outputs in {run.out_dir}", file=sys.stdout)
    return summary
