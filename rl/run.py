"""A training run's state across iterations: what a checkpoint holds, the logs.

:class:`Run` is everything that lives from one iteration to the next -- the
network, PPO (with Adam), the RNG, the normalisers, the counters, the
statistics window, ``progress.csv`` and ``validation.csv`` rows -- built by
:meth:`Run.start` (a new run) or :meth:`Run.restore` (from a checkpoint).
:meth:`Run.save` writes exactly what :meth:`Run.restore` reads, atomically, so
a crash loses at most the iterations since the last checkpoint and a resumed
run continues bit for bit when the environment can save its state
(``get_state()/set_state()``). ``rl/trainer.py`` holds the loop itself.
"""

from __future__ import annotations

import collections
import csv
import math
import os
import time
import warnings

import numpy as np

from gee import ActorCritic, build_actor_critic
from gee.checkpoint import atomic_path

from .normalizer import ObsNormalizer, RewardScaler
from .policy import _arch_in_order, load_checkpoint, load_policy, save_checkpoint
from .ppo import PPO, PPOConfig, RolloutStorage

# "episodes" is the number of episodes in the statistics window (at most
# ``stats_window``) that return_mean, success_rate and episode_length_mean
# average over, not a running total. goal_fraction_mean: mean over the window
# of goals_reached / n_goals (tasks whose episodes report them, else empty);
# level_mean: mean curriculum level the episodes were played at; resumed: 1 on the
# first iteration after a resume from a checkpoint, else empty. return_unshaped_mean:
# the window's mean of return minus the episode's potential-based shaping, for tasks
# whose episodes report it as "shaping_return" (soccer's ball_approach), else empty.
# Undiscounted, a potential-based term adds (1 - gamma) |Phi| every step, so a team
# that keeps away from the ball raises return_mean; this column is free of that.
CSV_FIELDS = ["iteration", "agent_steps", "env_steps", "time_s", "agent_steps_per_s", "episodes",
              "return_mean", "success_rate", "episode_length_mean", "surrogate_loss", "value_loss",
              "entropy", "kl", "clip_fraction", "explained_variance", "learning_rate", "grad_norm",
              "goal_fraction_mean", "level_mean", "resumed", "return_unshaped_mean"]
# one ended episode; "shaping_return" is NaN for tasks without it (and in checkpoints written before it)
WINDOW_FIELDS = ("return", "success", "length", "goal_fraction", "level", "shaping_return")


# ----------------------------------------------------------------------------
# Checks of the protocol, CSV files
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


def _fmt_eta(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def write_csv_atomic(path, rows, fieldnames=None):
    """Write ``rows`` (dicts) to the CSV file ``path`` whole, via a temporary file and
    ``os.replace``: a crash never leaves a partial file (nor the temporary one).
    Missing keys are left empty. fieldnames None: :data:`CSV_FIELDS`, then any other key
    of the rows (e.g. a venv's ``after_update`` columns) in order of appearance."""
    if fieldnames is None:
        fieldnames = list(dict.fromkeys([*CSV_FIELDS, *(k for row in rows for k in row)]))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames)
        w.writeheader()
        w.writerows(rows)


def read_csv(path) -> list[dict]:
    """The rows of a ``progress.csv`` as dicts of floats."""
    with open(path, newline="") as f:
        return [{k: float(v) if v != "" else float("nan") for k, v in row.items()} for row in csv.DictReader(f)]


def init_parameters(ac, path, pad_entity_inputs=False) -> None:
    """Overwrite ``ac``'s parameters (policy and value heads, encoders) with those of the checkpoint at
    ``path``: fine-tuning a policy trained elsewhere (e.g. behaviour-cloned). The architecture must be
    the same apart from its init seed; a policy trained behind observation normalisation is refused
    (a new run starts its own statistics, which the parameters would not fit). ValueError naming the
    difference.

    ``pad_entity_inputs``: a GEE network whose entity rows are *longer* than the checkpoint's (new
    features appended at the end of a row, e.g. soccer's ``ball_features``) starts from it too: the
    first layer of each such encoder gets zero weights for the new inputs, so the network computes
    the checkpoint's function exactly, whatever the new inputs hold, until training moves them."""
    if not os.path.isfile(os.fspath(path)):
        raise ValueError(f"init policy {os.fspath(path)!r} is not a file")
    params, spec, _ = load_checkpoint(path)
    theirs_arch, ours_arch = _arch_in_order(spec), ac.spec()
    widened = []
    if pad_entity_inputs:
        t_dims, o_dims = dict(theirs_arch["entity_dims"]), dict(ours_arch["entity_dims"])
        if list(t_dims) != list(o_dims) or any(o_dims[k] < t_dims[k] for k in t_dims):
            raise ValueError(f"init policy {os.fspath(path)!r}: pad_entity_inputs needs the same categories "
                             f"with rows at least as long, got {t_dims} -> {o_dims}")
        if ours_arch["encoder"] != "gee":
            raise ValueError(f"init policy {os.fspath(path)!r}: pad_entity_inputs is for the GEE encoder, "
                             f"not {ours_arch['encoder']!r}")
        widened = [k for k in t_dims if o_dims[k] > t_dims[k]]
        theirs_arch = dict(theirs_arch, entity_dims=o_dims)

    def comparable(arch):       # the init seed may differ; the categories' order may not
        return dict(arch, seed=None, entity_dims=list(arch["entity_dims"].items()))
    theirs, ours = comparable(theirs_arch), comparable(ours_arch)
    if theirs != ours:
        diff = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
        raise ValueError(f"init policy {os.fspath(path)!r}: its architecture differs from this run's in {diff}")
    if spec["config"].get("normalize_observations"):
        raise ValueError(f"init policy {os.fspath(path)!r} was trained with observation normalisation; "
                         "its statistics are not carried into a new run")
    padded_layers = {f"encoders.{k}.mlp.0.weight" for k in widened}      # (out, in): zero columns appended
    for k, v in ac.params.items():
        if k in padded_layers:
            v[...] = 0
            v[:, :params[k].shape[1]] = params[k]
        else:
            v[...] = params[k]


# ----------------------------------------------------------------------------
# A run: what a checkpoint holds, and the loop
# ----------------------------------------------------------------------------

class Run:
    """Everything that lives across iterations: network, PPO, RNG, normalisers, counters, logs.

    Built by :meth:`start` (a new run) or :meth:`restore` (from a checkpoint);
    :meth:`save` writes exactly what :meth:`restore` reads.
    """

    def __init__(self, venv, out_dir, ac, config: PPOConfig, opts, extra_spec):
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
        self.storage = RolloutStorage(config.num_steps_per_env, list(self.dims["entity_dims"]), obs_dtype=ac.dtype)
        if hasattr(venv, "attach_learner"):     # e.g. self-play (rl/selfplay.py): its pool snapshots this network
            venv.attach_learner(ac, self.norm, self.low, self.high)
        self.window = collections.deque(maxlen=int(opts.stats_window))
        self.iteration = self.agent_steps = self.env_steps = 0
        self.elapsed = 0.0                      # training wall time (s), validation excluded
        self.rows, self.val_rows, self.obs = [], [], None
        self.just_resumed = False               # marks the next CSV row (the plot draws resumes)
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
        ac = ActorCritic(**net)
        if opts.init_policy is not None:
            init_parameters(ac, opts.init_policy, opts.init_pad_entity_inputs)
        run = cls(venv, out_dir, ac, config, opts, extra_spec)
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
        run = cls(venv, out_dir, build_actor_critic(_arch_in_order(spec), params, where=path), ck_cfg, opts, extra_spec)
        os.makedirs(run.out_dir, exist_ok=True)
        run.ppo.load_state_dict(arrays)
        if run.norm is not None:
            run.norm = ObsNormalizer.from_state_dict(arrays)
        if run.scaler is not None:
            run.scaler.load_state_dict(arrays)
        run.rng.bit_generator.state = spec["rng_state"]
        run.iteration, run.agent_steps, run.env_steps = spec["iteration"], spec["agent_steps"], spec["env_steps"]
        run.elapsed = spec.get("elapsed_s", 0.0)
        n_window = len(arrays["window/return"])
        for values in zip(*(arrays[f"window/{k}"] if f"window/{k}" in arrays else np.full(n_window, np.nan)
                            for k in WINDOW_FIELDS)):
            run.window.append((float(values[0]), bool(values[1]), float(values[2]), float(values[3]),
                               float(values[4]), float(values[5])))
        if hasattr(venv, "load_trainer_state"):
            venv.attach_learner(run.ac, run.norm, run.low, run.high)      # the restored normaliser
            if "venv_trainer_state" not in spec:
                raise ValueError(f"checkpoint {path!r} holds no state for {type(venv).__name__} "
                                 f"(it was trained without it)")
            venv.load_trainer_state({k[len("venv_trainer/"):]: v for k, v in arrays.items()
                                     if k.startswith("venv_trainer/")}, spec["venv_trainer_state"])
        run.obs = run._restore_env(spec, arrays)
        run.just_resumed = True
        if os.path.exists(run.csv_path):        # keep the rows up to the checkpoint, verbatim
            with open(run.csv_path, newline="") as f:
                run.rows = [r for r in csv.DictReader(f) if int(float(r["iteration"])) <= run.iteration]
        if os.path.exists(run.val_path):
            run.val_rows = [dict(r, iteration=int(r["iteration"]), agent_steps=int(r["agent_steps"]))
                            for r in read_csv(run.val_path) if r["iteration"] <= run.iteration]  # as written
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
        for j, (k, kind) in enumerate(zip(WINDOW_FIELDS, (float, bool, float, float, float, float))):
            arrays[f"window/{k}"] = np.array([x[j] for x in w], kind)
        sp = dict(self.spec(), rng_state=self.rng.bit_generator.state)
        if hasattr(self.venv, "trainer_state"):          # e.g. the self-play pool, its RNG and counters
            venv_arrays, sp["venv_trainer_state"] = self.venv.trainer_state()
            arrays.update({f"venv_trainer/{k}": v for k, v in venv_arrays.items()})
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
               "goal_fraction_mean": mean(3), "level_mean": mean(4), "resumed": 1 if self.just_resumed else ""}
        unshaped = [x[0] - x[5] for x in w if np.isfinite(x[5])]
        row["return_unshaped_mean"] = float(np.mean(unshaped)) if unshaped else ""
        self.just_resumed = False
        row.update({k: stats[k] for k in ("surrogate_loss", "value_loss", "entropy", "kl", "clip_fraction",
                                          "explained_variance", "learning_rate", "grad_norm")})
        extra = self.venv.after_update(self.iteration) if hasattr(self.venv, "after_update") else {}
        row.update(extra)                        # e.g. self-play: win rates vs the pool, pool size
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


