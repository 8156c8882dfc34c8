"""The training loop around ``rl.ppo``: rollouts, logs, checkpoints, resume.

``train(venv, out_dir, iterations)`` runs Beta-PPO on a batched environment
that follows the environment protocol (``docs/architecture.md``: agent
slots, ``agent_mask``, auto-reset, ``info["final_obs"]``,
``info["episodes"]``). One iteration reads top to bottom in :func:`train`:

1. :func:`collect_rollout` -- ``T`` decisions of every live slot;
2. ``PPO.update`` -- epochs x minibatches of the clipped loss (``rl/ppo.py``);
3. :meth:`rl.run.Run.log` -- one row of ``<out_dir>/progress.csv`` and a progress
   line with an ETA;
4. every ``checkpoint_every`` iterations (and at the end)
   :meth:`rl.run.Run.save` -- ``<out_dir>/checkpoint.npz``, atomically: parameters,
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
statistics) and ``learning_curves.png``. The file format is ``rl/policy.py``'s;
what a run keeps between iterations, and how it is saved and restored, is
``rl/run.py``'s.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from . import beta
from .plotting import plot_learning_curves
from .ppo import PPOConfig, bootstrap_time_outs
from .run import CSV_FIELDS, Run, _check_venv, read_csv, write_csv_atomic  # noqa: F401  (re-exported)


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
    init_policy: str | None = None         # a checkpoint whose parameters start a new run (ignored on resume)
    init_pad_entity_inputs: bool = False   # init_policy may have shorter entity rows: new inputs start at weight 0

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
# The rollout
# ----------------------------------------------------------------------------

def _select(obs, rows):
    return {k: v[rows] for k, v in obs.items()}


def _policy_obs(obs, categories):
    return {k: obs[k] for k in ["local"] + [k for c in categories for k in (c, c + "_mask")]}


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
                           float(ep.get("level", np.nan)), float(ep.get("shaping_return", np.nan))))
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
        run = Run.restore(venv, out_dir, path, config, network, opts, extra_spec)
        if run.iteration >= opts.iterations:
            raise ValueError(f"the checkpoint is already at iteration {run.iteration} >= "
                             f"iterations={opts.iterations}")
    else:
        run = Run.start(venv, out_dir, config, network, opts, extra_spec)
    write_csv_atomic(run.csv_path, run.rows)

    # ---- the loop ----
    run_start, done_this_call, budget_hit, last = time.perf_counter(), 0, False, {}
    while run.iteration < opts.iterations:
        t0 = time.perf_counter()
        run.obs, live_steps = collect_rollout(venv, run.obs, run.ppo, run.storage, run.rng, run.norm,
                                              run.scaler, run.window)
        # progress drives the "linear" lr schedule: a resume with another --iterations re-times it
        stats = run.ppo.update(run.storage, run.rng, progress=run.iteration / opts.iterations)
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

    return _finish(run, opts, last, budget_hit)


def _finish(run: Run, opts: TrainConfig, last: dict, budget_hit: bool) -> dict:
    """Write ``policy.npz`` and the curves if the run is complete (or out of budget); the summary."""
    summary = {"out_dir": run.out_dir, "checkpoint": run.ckpt_path, "csv": run.csv_path, "iteration": run.iteration,
               "agent_steps": run.agent_steps, "last": last, "ac": run.ac, "policy": None, "png": None,
               "budget_hit": budget_hit, "validation": run.val_rows}
    if run.iteration == opts.iterations or budget_hit:
        summary["policy"] = run.save_policy(os.path.join(run.out_dir, "policy.npz"))
        if opts.plot:
            summary["png"] = plot_learning_curves(run.csv_path, os.path.join(run.out_dir, "learning_curves.png"))
    if opts.verbose:
        print(f"outputs in {run.out_dir}", file=sys.stdout)
    return summary
