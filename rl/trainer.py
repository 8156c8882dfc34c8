"""The training loop around ``rl.ppo``: rollouts, logs, checkpoints, resume, policies.

``train(venv, out_dir, iterations)`` runs Beta-PPO on a batched environment
that follows the protocol of CONTRIBUTING.md ("The environment protocol":
agent slots, ``agent_mask``, auto-reset, ``info["final_obs"]``,
``info["episodes"]``). Per iteration it collects ``num_steps_per_env``
decisions from every environment, updates the policy, appends one row to
``<out_dir>/progress.csv`` and prints a progress line with an ETA. Every
``checkpoint_every`` iterations (and at the end) it writes
``<out_dir>/checkpoint.npz`` atomically: parameters, Adam state, learning
rate, RNG state, step counts, the current observation and -- when the
environment offers ``get_state()/set_state()`` -- the environment state, so
``train(..., resume=True)`` continues bit for bit as if never interrupted.
Environments that cannot save episodes in flight (pymunk: ``sim.VecEnv``)
offer ``progress_state()/restore_progress()`` instead: a resume then starts
fresh episodes that continue the saved episode stream and curriculum levels.
At the end it writes ``policy.npz`` (parameters + spec only) and
``learning_curves.png``.

Checkpoint files use gee's format (``gee/checkpoint.py``: ``.npz`` read with
``allow_pickle=False``, ``params/<name>``, the JSON spec in ``__spec__``); the
spec carries ``kind = "rl.train"``, the architecture, observation layout,
action bounds, PPO config, counts and versions; trainer state lives in the
groups ``adam/``, ``ppo/``, ``obs/``, ``env/``, ``window/``.
"""

from __future__ import annotations

import collections
import csv
import math
import os
import sys
import tempfile
import time
import warnings

import numpy as np

from . import beta
from .normalizer import ObsNormalizer, RewardScaler
from .ppo import PPO, PPOConfig, RolloutStorage, bootstrap_time_outs

KIND = "rl.train"        # spec["kind"] of the files written here
FORMAT_VERSION = 1       # spec["rl_format_version"]
# "episodes" is the number of episodes in the statistics window (at most
# ``stats_window``) that return_mean, success_rate and episode_length_mean
# average over, not a running total.
CSV_FIELDS = ["iteration", "agent_steps", "env_steps", "time_s", "agent_steps_per_s", "episodes",
              "return_mean", "success_rate", "episode_length_mean", "surrogate_loss", "value_loss",
              "entropy", "kl", "clip_fraction", "explained_variance", "learning_rate", "grad_norm",
              "goal_fraction_mean", "level_mean"]
# goal_fraction_mean: mean over the window of goals_reached / n_goals (tasks whose episodes
# report them, else empty); level_mean: mean curriculum level the episodes were played at.
# (After resuming a checkpoint written before these columns existed, they average only the
# episodes since the resume until the window refills.)


# ----------------------------------------------------------------------------
# Checkpoint files (gee's format: params + JSON spec + extra arrays)
# ----------------------------------------------------------------------------

def save_checkpoint(path, params: dict, spec: dict, extra: dict | None = None) -> None:
    """``gee.save_checkpoint`` (atomic .npz: ``params/...``, ``__spec__``, extra groups) tagged as ours."""
    from gee import save_checkpoint as _save
    _save(path, params, dict(spec, kind=KIND, rl_format_version=FORMAT_VERSION), extra)


def load_checkpoint(path):
    """Read a checkpoint -> (params, spec, extra); ValueError (gee.CheckpointError) naming the problem."""
    from gee import CheckpointError, load_checkpoint as _load
    params, spec, extra = _load(path)
    if spec.get("kind") != KIND:
        raise CheckpointError(f"{os.fspath(path)}: kind {spec.get('kind')!r}, expected {KIND!r} "
                              "(not written by rl.train)")
    if spec.get("rl_format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{os.fspath(path)}: rl_format_version {spec.get('rl_format_version')}, "
                              f"this code reads {FORMAT_VERSION}")
    for key in ("architecture", "action_low", "action_high", "config"):
        if key not in spec:
            raise CheckpointError(f"{os.fspath(path)}: the spec lacks {key!r}")
    return params, spec, extra


def _arch_in_order(spec: dict) -> dict:
    """The architecture with ``entity_dims`` in the order the network was built.

    The order of the categories fixes the layout of the policy's input
    features, but the JSON spec is written with sorted keys, so the trainer
    also stores the order as a list (``spec["entity_order"]``).
    """
    arch = dict(spec["architecture"])
    order = spec.get("entity_order")
    if order is not None:
        if sorted(order) != sorted(arch["entity_dims"]):
            from gee import CheckpointError
            raise CheckpointError(f"entity_order {order} does not list the categories {sorted(arch['entity_dims'])}")
        arch["entity_dims"] = {c: arch["entity_dims"][c] for c in order}
    return arch


def _build_ac(arch: dict, params: dict | None = None, where: str = "checkpoint"):
    from gee import ActorCritic, CheckpointError, assign_params
    try:
        ac = ActorCritic.from_spec(arch)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{where}: cannot build its architecture: {err}") from None
    if params is not None:
        assign_params(ac.params, params, where=where)
    return ac


# ----------------------------------------------------------------------------
# Deployable policy
# ----------------------------------------------------------------------------

class Policy:
    """A trained policy: ``act(obs)`` -> actions in the task's bounds.

    ac: the ActorCritic; action_low, action_high: (m,) bounds; spec: the
    checkpoint's spec (architecture, ``obs_layout``, config, task...);
    obs_norm: the ObsNormalizer the policy was trained behind (None: raw
    observations), applied by :meth:`act` and :meth:`network_input`.
    """

    def __init__(self, ac, action_low, action_high, spec: dict | None = None, obs_norm=None):
        self.ac = ac
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.spec = spec or {}
        self.obs_norm = obs_norm

    def network_input(self, obs):
        """The observation as the network sees it: normalised when the policy was trained so."""
        return obs if self.obs_norm is None else self.obs_norm.normalize(obs)

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None):
        """obs: dict with ``local`` (A, L) and each category ``c`` (A, K_c, d_c) + ``c_mask``.

        Returns (A, m) actions in ``[action_low, action_high]``: the Beta mean
        when deterministic, else a sample (needs ``rng``). Rows whose
        ``obs["agent_mask"]`` (if present) is False are zero.
        """
        for c, d in self.ac.config["entity_dims"].items():
            if c not in obs or c + "_mask" not in obs:
                raise ValueError(f"obs lacks category {c!r} (or {c + '_mask'!r}) that this policy was trained "
                                 f"with; policy categories: {list(self.ac.config['entity_dims'])}")
        out = self.ac.forward(self.network_input(obs))
        a, b = out["alpha"].astype(np.float64), out["beta"].astype(np.float64)
        if deterministic:
            x = beta.mean(a, b)
        else:
            if rng is None:
                raise ValueError("act(deterministic=False) needs rng=np.random.default_rng(seed)")
            x = beta.sample(a, b, rng)
        u = beta.scale(x, self.action_low, self.action_high)
        if "agent_mask" in obs:
            u[~np.asarray(obs["agent_mask"], bool)] = 0.0
        return u


def load_policy(path) -> Policy:
    """Load a policy from a trainer checkpoint or ``policy.npz``; ValueError on a bad/mismatched file."""
    from gee import CheckpointError
    params, spec, arrays = load_checkpoint(path)
    if "entity_order" not in spec:
        raise CheckpointError(f"{os.fspath(path)}: the spec lacks 'entity_order'")
    ac = _build_ac(_arch_in_order(spec), params, where=os.fspath(path))
    low, high = np.asarray(spec["action_low"], float), np.asarray(spec["action_high"], float)
    if low.shape != (ac.action_dim,) or high.shape != (ac.action_dim,) or not np.all(high > low):
        raise CheckpointError(f"{os.fspath(path)}: action bounds {low.tolist()}, {high.tolist()} do not fit "
                              f"action_dim {ac.action_dim}")
    obs_norm = None
    if spec["config"].get("normalize_observations"):
        try:
            obs_norm = ObsNormalizer.from_state_dict(arrays)
        except ValueError as err:
            raise CheckpointError(f"{os.fspath(path)}: {err}") from None
        want = {"local": ac.local_dim, **ac.config["entity_dims"]}
        if obs_norm.dims != want:
            raise CheckpointError(f"{os.fspath(path)}: observation statistics for {obs_norm.dims}, "
                                  f"the network takes {want}")
    return Policy(ac, low, high, spec, obs_norm)


def evaluate(policy, venv, deterministic: bool = True, seed: int = 0) -> dict:
    """Run ``policy`` (a Policy, or anything with ``act(obs, deterministic, rng)``) on ``venv``
    from a reset until the first episode of *every* environment has ended, and
    score those ``venv.n_envs`` episodes (counting only first episodes avoids
    the bias towards short ones). seed: for stochastic actions.

    Returns ``{"episodes", "success_rate", "return_mean", "length_mean"}``.
    """
    rng = np.random.default_rng(seed)
    obs, first = venv.reset(), {}
    while len(first) < venv.n_envs:
        obs, _, _, _, info = venv.step(policy.act(obs, deterministic=deterministic, rng=rng))
        for ep in info.get("episodes", ()):
            first.setdefault(ep["env"], ep)
    eps = list(first.values())
    return {"episodes": len(eps),
            "success_rate": float(np.mean([e["success"] for e in eps])),
            "return_mean": float(np.mean([e["return"] for e in eps])),
            "length_mean": float(np.mean([e["length"] for e in eps]))}


# ----------------------------------------------------------------------------
# The loop
# ----------------------------------------------------------------------------

def _check_venv(venv):
    for name in ("n_slots", "action_dim", "local_dim", "entity_dims", "action_low", "action_high", "reset", "step"):
        if not hasattr(venv, name):
            raise ValueError(f"venv lacks {name!r}: it must follow the batched environment protocol "
                             "(CONTRIBUTING.md)")
    m = int(venv.action_dim)
    low, high = np.asarray(venv.action_low, float), np.asarray(venv.action_high, float)
    if low.shape != (m,) or high.shape != (m,) or not np.all(high > low):
        raise ValueError(f"venv action bounds must be ({m},) with high > low, got {low} and {high}")
    return low, high


def _check_dims(arch: dict, venv, where: str):
    want = dict(local_dim=int(venv.local_dim), entity_dims={c: int(d) for c, d in venv.entity_dims.items()},
                action_dim=int(venv.action_dim))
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
    ``os.replace``: a crash never leaves a partial file. Missing keys are left empty."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp_", suffix=".csv")
    with os.fdopen(fd, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fieldnames)
        w.writeheader()
        w.writerows(rows)
    from gee.checkpoint import default_file_mode
    os.chmod(tmp, default_file_mode())
    os.replace(tmp, path)


def read_csv(path) -> list[dict]:
    """The rows of a ``progress.csv`` as dicts of floats."""
    with open(path, newline="") as f:
        return [{k: float(v) if v != "" else float("nan") for k, v in row.items()} for row in csv.DictReader(f)]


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


def train(venv, out_dir, iterations: int, config: PPOConfig | None = None, network: dict | None = None,
          seed: int = 0, resume=False, checkpoint_every: int = 10, stats_window: int = 100,
          verbose: bool = True, plot: bool = True, stop_after: int | None = None,
          extra_spec: dict | None = None, max_seconds: float | None = None, validate=None,
          validate_every: int = 0) -> dict:
    """Train a shared Beta-PPO policy on ``venv``; returns a summary dict.

    venv: batched environment (CONTRIBUTING.md protocol). out_dir: folder for
    ``progress.csv``, ``checkpoint.npz``, ``policy.npz``, ``learning_curves.png``.
    iterations: total PPO iterations (a resumed run counts the ones done).
    config: PPOConfig. network: ``gee.ActorCritic`` keyword arguments besides
    the dimensions (``encoder``, ``encoder_hidden``, ``policy_hidden``,
    ``dtype``...); dimensions given here must match the environment's.
    seed: seeds the network init and the trainer RNG (actions, minibatches).
    resume: False, True (``out_dir/checkpoint.npz``) or a checkpoint path;
    config and network then come from the checkpoint (passing different ones
    is an error). stop_after: end after this many iterations of this call
    (checkpointing first), to split a run in pieces. extra_spec: JSON-able
    facts (e.g. task options) stored in the checkpoint spec. max_seconds: a
    wall-time cap for this call: the run ends after the iteration that
    crosses it, checkpointing and writing ``policy.npz`` and the curves as if
    it had reached ``iterations`` (``summary["budget_hit"]`` says so).
    validate: a function ``Policy -> dict`` of numbers (e.g. success on fixed
    seeded episodes), called every ``validate_every`` iterations and at the
    end; its rows (with iteration, agent-steps, training minutes) go to
    ``<out_dir>/validation.csv`` and the policy of each call to
    ``<out_dir>/snapshots/it_<iteration>.npz``. It must not touch the
    trainer's RNG or environments, so training is the same with or without
    it; its wall time is left out of ``time_s`` and of ``max_seconds``.

    Summary: ``out_dir``, ``checkpoint``, ``policy``, ``csv``, ``png``,
    ``iteration``, ``agent_steps``, ``last`` (the last CSV row) and ``ac``.
    """
    # ---- validate everything before any work ----
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, (int, np.integer)) \
            or checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    if stop_after is not None and (not isinstance(stop_after, (int, np.integer)) or stop_after < 1):
        raise ValueError(f"stop_after must be None or an integer >= 1, got {stop_after!r}")
    if validate is not None and (isinstance(validate_every, bool) or not isinstance(validate_every, (int, np.integer))
                                 or validate_every < 1):
        raise ValueError(f"validate_every must be an integer >= 1 with validate, got {validate_every!r}")
    if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds > 0):
        raise ValueError(f"max_seconds must be None or a number > 0, got {max_seconds!r}")
    if config is not None and not isinstance(config, PPOConfig):
        raise TypeError(f"config must be a PPOConfig, got {type(config).__name__}")
    low, high = _check_venv(venv)
    out_dir = os.fspath(out_dir)
    ckpt_path = os.path.join(out_dir, "checkpoint.npz")
    csv_path = os.path.join(out_dir, "progress.csv")
    dims = dict(local_dim=int(venv.local_dim), entity_dims={c: int(d) for c, d in venv.entity_dims.items()},
                action_dim=int(venv.action_dim))

    state = None
    if resume:
        path = ckpt_path if resume is True else os.fspath(resume)
        params, spec, arrays = load_checkpoint(path)
        _check_dims(spec["architecture"], venv, f"checkpoint {path!r}")
        ck_cfg = PPOConfig.from_dict(spec["config"])
        if config is not None and config != ck_cfg:
            raise ValueError(f"config differs from the checkpoint's ({path!r}); pass config=None to resume")
        if network is not None:
            for k, v in network.items():
                have = spec["architecture"].get(k)
                if (list(v) if isinstance(v, (tuple, list)) else v) != have and not (
                        k == "dtype" and np.dtype(v).name == have):
                    raise ValueError(f"network[{k!r}]={v!r} differs from the checkpoint's {have!r}")
        config = ck_cfg
        arch = _arch_in_order(spec)
        state = (params, arrays, spec)
    else:
        config = config or PPOConfig()
        net = dict(network or {})
        for k, v in dims.items():
            if k in net and (dict(net[k]) if k == "entity_dims" else int(net[k])) != v:
                raise ValueError(f"network[{k!r}]={net[k]!r} does not match the environment's {v!r}")
            net[k] = v
        net.setdefault("seed", int(seed))
        arch = None
    config.validate()
    N, T = int(venv.n_slots), config.num_steps_per_env
    if config.num_mini_batches > N * T:
        raise ValueError(f"num_mini_batches={config.num_mini_batches} exceeds the {N * T} samples "
                         f"of a rollout ({N} slots x {T} steps)")
    if state is None:
        from gee import ActorCritic
        ac = ActorCritic(**net)
    else:
        ac = _build_ac(arch, state[0], where=path)
    arch = ac.spec()
    categories = list(dims["entity_dims"])
    ppo = PPO(ac, config)
    rng = np.random.default_rng(seed)
    norm = ObsNormalizer({"local": dims["local_dim"], **dims["entity_dims"]}) \
        if config.normalize_observations else None
    scaler = RewardScaler(N, config.gamma) if config.scale_rewards else None
    os.makedirs(out_dir, exist_ok=True)

    # ---- start or restore ----
    window = collections.deque(maxlen=int(stats_window))
    if state is None:
        start_it, agent_steps, env_steps, elapsed = 0, 0, 0, 0.0
        obs = venv.reset()
        rows = []
    else:
        _, arrays, spec = state
        ppo.load_state_dict(arrays)
        if norm is not None:
            norm = ObsNormalizer.from_state_dict(arrays)
        if scaler is not None:
            scaler.load_state_dict(arrays)
        rng.bit_generator.state = spec["rng_state"]
        start_it, agent_steps, env_steps = spec["iteration"], spec["agent_steps"], spec["env_steps"]
        elapsed = spec.get("elapsed_s", 0.0)
        n_win = len(arrays["window/return"])
        nan_col = np.full(n_win, np.nan)          # checkpoints from before these columns existed
        for r_, s_, l_, g_, lv_ in zip(arrays["window/return"], arrays["window/success"],
                                       arrays["window/length"], arrays.get("window/goal_fraction", nan_col),
                                       arrays.get("window/level", nan_col)):
            window.append((float(r_), bool(s_), float(l_), float(g_), float(lv_)))
        obs = {k[4:]: v for k, v in arrays.items() if k.startswith("obs/")}
        env_arrays = {k[4:]: v for k, v in arrays.items() if k.startswith("env/")}
        if "env_state" in spec and hasattr(venv, "set_state"):
            venv.set_state(env_arrays, spec["env_state"])
        elif "env_progress" in spec and hasattr(venv, "restore_progress"):
            venv.restore_progress(spec["env_progress"])
            warnings.warn("the environment cannot save its episodes in flight: resuming with fresh episodes "
                          "that continue the saved episode stream and curriculum, so the run will not be "
                          "bit-identical to an uninterrupted one")
            obs = venv.reset()
        else:
            warnings.warn("the environment has no get_state/set_state: resuming from fresh episodes, "
                          "so the run will not be bit-identical to an uninterrupted one")
            obs = venv.reset()
        rows = []
        if os.path.exists(csv_path):  # keep the rows up to the checkpoint, verbatim
            with open(csv_path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(float(r["iteration"])) <= start_it]
    if start_it >= iterations:
        raise ValueError(f"the checkpoint is already at iteration {start_it} >= iterations={iterations}")
    write_csv_atomic(csv_path, rows)
    val_path = os.path.join(out_dir, "validation.csv")
    val_rows = []
    if validate is not None and start_it > 0 and os.path.exists(val_path):
        val_rows = [r for r in read_csv(val_path) if r["iteration"] <= start_it]

    def make_spec(it):
        sp = {"architecture": arch, "entity_order": list(arch["entity_dims"]),
              "obs_layout": dims, "action_low": low.tolist(), "action_high": high.tolist(),
              "config": config.to_dict(), "seed": int(seed), "iteration": int(it),
              "agent_steps": int(agent_steps), "env_steps": int(env_steps), "elapsed_s": float(elapsed),
              "venv": type(venv).__name__}
        if extra_spec:
            sp["extra"] = extra_spec
        return sp

    def norm_arrays():
        return norm.state_dict() if norm is not None else {}

    def write_checkpoint(it):
        arrays = dict(ppo.state_dict(), **norm_arrays())
        if scaler is not None:
            arrays.update(scaler.state_dict())
        arrays.update({f"obs/{k}": v for k, v in obs.items()})
        w = list(window)
        arrays["window/return"] = np.array([x[0] for x in w], float)
        arrays["window/success"] = np.array([x[1] for x in w], bool)
        arrays["window/length"] = np.array([x[2] for x in w], float)
        arrays["window/goal_fraction"] = np.array([x[3] for x in w], float)
        arrays["window/level"] = np.array([x[4] for x in w], float)
        sp = make_spec(it)
        sp["rng_state"] = rng.bit_generator.state
        if hasattr(venv, "get_state"):
            env_arrays, env_meta = venv.get_state()
            arrays.update({f"env/{k}": v for k, v in env_arrays.items()})
            sp["env_state"] = env_meta
        elif hasattr(venv, "progress_state"):
            sp["env_progress"] = venv.progress_state()
        save_checkpoint(ckpt_path, ac.params, sp, arrays)

    storage = RolloutStorage(T, categories)
    it = start_it
    run_start = time.perf_counter()
    done_this_call = 0
    last = {}
    budget_hit = False
    while it < iterations:
        t0 = time.perf_counter()
        obs, steps_live = collect_rollout(venv, obs, ppo, storage, rng, norm, scaler, window)
        stats = ppo.update(storage, rng)
        it += 1
        done_this_call += 1
        agent_steps += steps_live
        env_steps += T * int(getattr(venv, "n_envs", 1))
        dt = time.perf_counter() - t0
        elapsed += dt
        w = list(window)
        row = {"iteration": it, "agent_steps": agent_steps, "env_steps": env_steps, "time_s": elapsed,
               "agent_steps_per_s": steps_live / dt, "episodes": len(w),
               "return_mean": np.mean([x[0] for x in w]) if w else float("nan"),
               "success_rate": np.mean([x[1] for x in w]) if w else float("nan"),
               "episode_length_mean": np.mean([x[2] for x in w]) if w else float("nan")}
        for key, col in (("goal_fraction_mean", 3), ("level_mean", 4)):
            vals = [x[col] for x in w if np.isfinite(x[col])]
            row[key] = float(np.mean(vals)) if vals else ""
        row.update({k: stats[k] for k in ("surrogate_loss", "value_loss", "entropy", "kl", "clip_fraction",
                                          "explained_variance", "learning_rate", "grad_norm")})
        rows.append(row)
        write_csv_atomic(csv_path, rows)       # whole file, atomically: a crash never leaves a partial row
        last = row
        run_s = time.perf_counter() - run_start
        budget_hit = max_seconds is not None and run_s >= max_seconds and it < iterations
        stop = (stop_after is not None and done_this_call >= stop_after) or budget_hit
        if it % checkpoint_every == 0 or it == iterations or stop:
            write_checkpoint(it)
        if verbose:
            eta = run_s / done_this_call * (iterations - it)
            if max_seconds is not None:
                eta = min(eta, max(0.0, max_seconds - run_s))
            print(f"[it {it:4d}/{iterations}] return {row['return_mean']:7.3f}  success {row['success_rate']:6.1%}  "
                  f"len {row['episode_length_mean']:5.1f}  "
                  + (f"goals {row['goal_fraction_mean']:6.1%}  " if row["goal_fraction_mean"] != "" else "")
                  + (f"level {row['level_mean']:.2f}  " if row["level_mean"] != "" else "")
                  + f"vloss {row['value_loss']:.4f}  kl {row['kl']:.4f}  "
                  f"lr {row['learning_rate']:.1e}  {row['agent_steps_per_s']:6.0f} agent-steps/s  "
                  f"ETA {_fmt_eta(eta)}", flush=True)
        if validate is not None and (it % validate_every == 0 or it == iterations or budget_hit):
            t_val = time.perf_counter()
            snap = os.path.join(out_dir, "snapshots", f"it_{it:06d}.npz")
            save_checkpoint(snap, ac.params, make_spec(it), norm_arrays())
            result = validate(load_policy(snap))
            val_rows.append({"iteration": it, "agent_steps": agent_steps, "time_s": elapsed,
                             **{k: float(v) for k, v in result.items()}})
            write_csv_atomic(val_path, val_rows, list(val_rows[-1]))
            val_s = time.perf_counter() - t_val
            run_start += val_s                  # validation does not count against the budget
            if verbose:
                print(f"[it {it:4d}] validation: " + "  ".join(f"{k} {v:.4g}" for k, v in result.items())
                      + f"  ({val_s:.0f} s)", flush=True)
        if stop:
            break

    summary = {"out_dir": out_dir, "checkpoint": ckpt_path, "csv": csv_path, "iteration": it,
               "validation": val_rows,
               "agent_steps": agent_steps, "last": last, "ac": ac, "policy": None, "png": None,
               "budget_hit": budget_hit}
    if it == iterations or budget_hit:
        pol_path = os.path.join(out_dir, "policy.npz")
        save_checkpoint(pol_path, ac.params, make_spec(it), norm_arrays())
        summary["policy"] = pol_path
        if plot:
            from .plotting import plot_learning_curves
            summary["png"] = plot_learning_curves(csv_path, os.path.join(out_dir, "learning_curves.png"))
    if verbose:
        print(f"outputs in {out_dir}", file=sys.stdout)
    return summary
