"""Benchmark: training throughput beside the simulation alone, same configuration, same run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_train.py                 # navigation, 16 envs, 3 rounds
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_train.py --iterations 4 --rounds 3 --profile 25

Per round it measures, on the environments ``multientity train navigation``
builds (16 envs, 1-4 robots and goals, terrain curriculum, geodesic shaping
towards the greedy matching):

- sim only: ``VecEnv.step`` with uniformly random actions, as many steps as
  one training iteration collects, in agent-decisions per second (live robots
  only, as the trainer counts them);
- training: ``rl.train`` iterations (rollout + PPO update) in agent-steps
  per second, the figure ``progress.csv`` logs.

Rounds alternate the two so that a change of machine load hits both alike;
the medians and their ratio are printed. Goal: training >= 0.6 x sim-only.
``--profile N`` adds the N most expensive functions of one training
iteration (cProfile, cumulative time). ``--breakdown`` adds where the CPU
time of a training run goes (simulation, the policy in the rollout, the PPO
update and, inside it, the Linear layers' matrix products with their
GFLOP/s beside a plain float32 matmul of the update's largest shape), and
what the 0.6 goal asks of the learner. ``--against REV`` also times the
training of another commit of this repository (checked out into a temporary
git worktree, run in a subprocess with the same settings) in the same rounds,
and prints this tree's training speed over that commit's. Timings on a shared machine are noisy:
compare ratios from one run, not figures from different runs.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import gee.layers as layers  # noqa: E402
import rl.ppo as ppo_mod  # noqa: E402
import sim  # noqa: E402
from rl import PPOConfig, train  # noqa: E402

ENV_OPTIONS = dict(n_robots=(1, 4), n_goals=(1, 4), terrain="curriculum", shaping_metric="geodesic",
                   shaping_target="matching")


def make_venv(n_envs, seed):
    return sim.make_vec("navigation", n_envs=n_envs, seed=seed, record=False, **ENV_OPTIONS)


def sim_only(n_envs, steps, seed):
    """Agent-decisions/s of ``steps`` batch steps with random actions (reset excluded)."""
    venv = make_venv(n_envs, seed)
    obs = venv.reset()
    rng = np.random.default_rng(seed)
    live = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        live += int(obs["agent_mask"].sum())
        a = rng.uniform(venv.action_low, venv.action_high, size=(venv.n_slots, venv.action_dim))
        obs, *_ = venv.step(a)
    return live / (time.perf_counter() - t0)


def training(n_envs, steps_per_env, iterations, seed, profile=None):
    """Agent-steps/s of ``iterations`` training iterations (env construction and reset excluded)."""
    cfg = PPOConfig(num_steps_per_env=steps_per_env)           # train's defaults
    venv = make_venv(n_envs, seed)
    with tempfile.TemporaryDirectory() as out:
        if profile is not None:
            profile.enable()
        s = train(venv, out, iterations=iterations, config=cfg, network={"encoder": "gee", "dtype": np.float32},
                  seed=seed, verbose=False, plot=False, checkpoint_every=10 ** 6)
        if profile is not None:
            profile.disable()
    return s["agent_steps"] / s["last"]["time_s"]


# Run in a subprocess on another source tree (PYTHONPATH first): the same measurement as training().
_OTHER = """
import os, sys, tempfile
os.environ["OPENBLAS_NUM_THREADS"] = "1"
import numpy as np, sim
from rl import PPOConfig, train
envs, steps, its, seed = map(int, sys.argv[1:5])
venv = sim.make_vec("navigation", n_envs=envs, seed=seed, record=False, n_robots=(1, 4), n_goals=(1, 4),
                    terrain="curriculum", shaping_metric="geodesic", shaping_target="matching")
with tempfile.TemporaryDirectory() as out:
    s = train(venv, out, iterations=its, config=PPOConfig(num_steps_per_env=steps),
              network={"encoder": "gee", "dtype": np.float32}, seed=seed, verbose=False, plot=False,
              checkpoint_every=10 ** 6)
print(s["agent_steps"] / s["last"]["time_s"])
"""


def training_other(src, n_envs, steps_per_env, iterations, seed):
    """Agent-steps/s of the same training run on the source tree ``src`` (a subprocess)."""
    env = dict(os.environ, PYTHONPATH=src, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", _OTHER, str(n_envs), str(steps_per_env), str(iterations), str(seed)],
                         env=env, cwd=src, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps-per-env", type=int, default=64)
    ap.add_argument("--iterations", type=int, default=3, help="training iterations per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", type=int, default=0, metavar="N", help="print the N top functions of training")
    ap.add_argument("--against", metavar="REV", help="also time the training of this git revision")
    ap.add_argument("--breakdown", action="store_true", help="print where a training run's CPU time goes")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        other = None
        if args.against:
            other = os.path.join(tmp, "src")
            repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
            subprocess.run(["git", "-C", repo, "worktree", "add", "--detach", "-q", other, args.against], check=True)
        try:
            sims, trains, others = _rounds(args, other)
        finally:
            if other:
                subprocess.run(["git", "-C", repo, "worktree", "remove", "--force", other], check=False)
    _summary(args, sims, trains, others)
    if args.breakdown:
        breakdown(args.envs, args.steps_per_env, args.iterations, args.seed)
    return 0


def breakdown(n_envs, steps_per_env, iterations, seed):
    """CPU time of one training run split by where it is spent; prints a table. The clock is
    ``time.thread_time`` (this thread only): with more than one BLAS thread the workers' time is
    left out, so the breakdown is meant for OPENBLAS_NUM_THREADS=1 (this script's default)."""
    clock = time.thread_time
    spent = {"sim": 0.0, "reset": 0.0, "policy": 0.0, "update": 0.0, "linear": 0.0}
    flops = [0.0]
    in_update = [False]
    widest = [(0, 0)]                        # (out, in) of the update's largest Linear weight
    originals = {}

    def timed(owner, name, key):
        fn = getattr(owner, name)
        originals[(owner, name)] = fn

        def wrapper(*a, **k):
            t = clock()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += clock() - t
        setattr(owner, name, wrapper)

    lin_fwd, lin_bwd = layers.Linear.forward, layers.Linear.backward

    def fwd(self, x):
        if not in_update[0]:
            return lin_fwd(self, x)
        t = clock()
        y = lin_fwd(self, x)
        spent["linear"] += clock() - t
        w = self.params["weight"]
        flops[0] += 2.0 * x.shape[0] * w.size
        if w.size > widest[0][0] * widest[0][1]:
            widest[0] = w.shape
        return y

    def bwd(self, dout, param_grads=True, input_grad=True, input_cols=None):
        if not in_update[0]:
            return lin_bwd(self, dout, param_grads, input_grad, input_cols)
        t = clock()
        dx = lin_bwd(self, dout, param_grads, input_grad, input_cols)
        spent["linear"] += clock() - t
        n, (out_dim, in_dim) = dout.shape[0], self.params["weight"].shape
        cols = in_dim if input_cols is None else len(range(in_dim)[input_cols])
        flops[0] += 2.0 * n * out_dim * ((in_dim if param_grads else 0) + (cols if input_grad else 0))
        return dx

    upd = ppo_mod.PPO.update

    def update(self, *a, **k):
        in_update[0] = True
        t = clock()
        try:
            return upd(self, *a, **k)
        finally:
            spent["update"] += clock() - t
            in_update[0] = False

    cfg = PPOConfig(num_steps_per_env=steps_per_env)
    venv = make_venv(n_envs, seed)
    try:
        timed(venv, "step", "sim")
        timed(venv, "reset", "reset")
        timed(ppo_mod.PPO, "act", "policy")
        timed(ppo_mod.PPO, "value", "policy")
        layers.Linear.forward, layers.Linear.backward, ppo_mod.PPO.update = fwd, bwd, update
        with tempfile.TemporaryDirectory() as out:
            t0 = clock()
            s = train(venv, out, iterations=iterations, config=cfg, network={"encoder": "gee", "dtype": np.float32},
                      seed=seed, verbose=False, plot=False, checkpoint_every=10 ** 6)
            total = clock() - t0
    finally:
        for (owner, name), fn in originals.items():
            if owner is not venv:
                setattr(owner, name, fn)
        layers.Linear.forward, layers.Linear.backward, ppo_mod.PPO.update = lin_fwd, lin_bwd, upd
    rows = max(1, s["agent_steps"] // (iterations * cfg.num_mini_batches))        # rows of one minibatch
    out_dim, in_dim = widest[0]
    a = np.random.default_rng(0).standard_normal((rows, in_dim)).astype(np.float32)
    b = np.random.default_rng(1).standard_normal((in_dim, out_dim)).astype(np.float32)
    reps, t = 50, clock()
    for _ in range(reps):
        a @ b
    mm = 2.0 * rows * in_dim * out_dim * reps / (clock() - t) / 1e9
    other = total - spent["sim"] - spent["reset"] - spent["policy"] - spent["update"]
    learner = total - spent["sim"] - spent["reset"]           # what training's agent-steps/s pays beside the sim
    print(f"where the CPU time of {iterations} training iterations goes (thread_time, one run, "
          f"{s['agent_steps']:,} agent-steps):")
    for label, v in (("simulation (VecEnv.step, incl. auto-resets)", spent["sim"]),
                     ("first reset (left out of training's agent-steps/s)", spent["reset"]),
                     ("policy in the rollout (act, value)", spent["policy"]),
                     ("PPO update", spent["update"]),
                     ("  of which Linear layers' matrix products", spent["linear"]),
                     ("trainer and the rest (storage, GAE, logs)", other)):
        print(f"  {label:<50s} {v:7.2f} s  {100 * v / total:5.1f} %")
    print(f"  Linear layers in the update: {flops[0] / 1e9:.2f} GFLOP at {flops[0] / max(spent['linear'], 1e-9) / 1e9:.1f} "
          f"GFLOP/s; a plain float32 ({rows} x {in_dim}) @ ({in_dim} x {out_dim}) matmul here: {mm:.1f} GFLOP/s")
    sim_s = max(spent["sim"], 1e-9)
    print(f"  learner (everything but the simulation and the first reset) / simulation: {learner / sim_s:.2f}; "
          f"training >= 0.6 x sim only needs <= {1 / 0.6 - 1:.2f}")
    # Ceilings of training / sim only = sim / (sim + learner), from this run's figures: the
    # update's Linear FLOPs cannot run faster than a plain matmul of its widest shape, and the
    # rollout must run the policy once per decision, whatever the code around them does.
    floor_update = flops[0] / 1e9 / max(mm, 1e-9)
    for label, extra in ((f"the policy in the rollout + the update's {flops[0] / 1e9:.1f} GFLOP at "
                          f"{mm:.0f} GFLOP/s ({floor_update:.2f} s), nothing else", spent["policy"] + floor_update),
                         ("the policy in the rollout alone (no update at all)", spent["policy"])):
        print(f"  ceiling of training / sim only if the learner cost only {label}: {sim_s / (sim_s + extra):.2f}")
    return spent


def _rounds(args, other):
    sims, trains, others = [], [], []
    for r in range(args.rounds):
        sims.append(sim_only(args.envs, args.steps_per_env * args.iterations, args.seed + r))
        trains.append(training(args.envs, args.steps_per_env, args.iterations, args.seed + r))
        line = (f"round {r + 1}: sim only {sims[-1]:,.0f} agent-decisions/s, training {trains[-1]:,.0f} "
                "agent-steps/s")
        if other:
            others.append(training_other(other, args.envs, args.steps_per_env, args.iterations, args.seed + r))
            line += f", training at {args.against} {others[-1]:,.0f} agent-steps/s"
        print(line, flush=True)
    return sims, trains, others


def _summary(args, sims, trains, others):
    s_med, t_med = float(np.median(sims)), float(np.median(trains))
    print(f"navigation, {args.envs} envs x 1-4 robots, curriculum, {args.steps_per_env} steps per env per "
          f"iteration: sim only {s_med:,.0f} agent-decisions/s, training {t_med:,.0f} agent-steps/s "
          f"(medians of {args.rounds} rounds)")
    ratio = t_med / s_med
    print(f"training / sim only: {ratio:.2f}; goal >= 0.6: {'met' if ratio >= 0.6 else 'NOT met'} "
          f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; a ratio from one run, rounds alternating)")
    if others:
        o_med = float(np.median(others))
        print(f"training at {args.against}: {o_med:,.0f} agent-steps/s; this tree / {args.against}: "
              f"{t_med / o_med:.2f} (medians of {args.rounds} rounds, same settings, same rounds)")
    if args.profile:
        prof = cProfile.Profile()
        training(args.envs, args.steps_per_env, 1, args.seed, profile=prof)
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(args.profile)
        lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
        start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
        print(f"cProfile of one training iteration (top {args.profile} by cumulative time):")
        print("\n".join(lines[start:start + args.profile + 1]))


if __name__ == "__main__":
    raise SystemExit(main())
