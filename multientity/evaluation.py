"""Seeded evaluation of navigation agents (policies and the scripted baseline).

Episode ``k`` of an evaluation is ``env.reset(seed=seed + k)``, so every agent
evaluated with the same ``seed`` faces exactly the same episodes (a paired
comparison). Success rates carry a Wilson 95 % interval.
"""

from __future__ import annotations

import math
import pathlib
import time

import numpy as np

import sim
from rl import load_policy
from sim.baseline import GreedyBaseline
from sim.navigation import NavigationEnv

# Episode counts per terrain when the caller does not say (cross_corridor: the
# paper's test, 4 robots from one corner, goals in the other three corners).
TERRAIN_DEFAULT_COUNTS = {"cross_corridor": (4, 3), "dead_end": (2, 1)}


def add_episode_arguments(parser, terrain: str, episodes: int | None, seed: int, out_help: str):
    """The options every navigation evaluation command shares (``--episodes`` unless None)."""
    parser.add_argument("--terrain", default=terrain,
                        help="open, obstacles, rooms, cross_corridor, dead_end, blocked_waypoints")
    parser.add_argument("--robots", type=int, default=None, help="default: 4 (cross_corridor 4, dead_end 2)")
    parser.add_argument("--goals", type=int, default=None, help="default: 4 (cross_corridor 3, dead_end 1)")
    if episodes is not None:
        parser.add_argument("--episodes", type=int, default=episodes)
        parser.add_argument("--difficulty", type=float, default=0.5)
        parser.add_argument("--gif", action="store_true", help="also write a GIF of the first episode")
    parser.add_argument("--seed", type=int, default=seed, help="episode k uses seed + k")
    parser.add_argument("--out", default=None, help=out_help)


def episode_env_kwargs(args, record: bool) -> dict:
    """``sim.make("navigation", ...)`` options from those arguments (counts default per terrain)."""
    if getattr(args, "episodes", 1) < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    R, G = TERRAIN_DEFAULT_COUNTS.get(args.terrain, (4, 4))
    kw = dict(n_robots=R if args.robots is None else args.robots, n_goals=G if args.goals is None else args.goals,
              terrain=args.terrain, record=record)
    if hasattr(args, "difficulty"):
        kw["difficulty"] = args.difficulty
    return kw


DEMO_GOALS = 5                      # the demo's setting (multientity demo): 3 robots, 5 goals, open terrain


def fits_demo_setting(policy) -> bool:
    """False for a concatenation policy built with fewer entity slots than the demo's 5 goals
    (its encoder refuses more entities than it was built for; the GEE takes any number)."""
    arch = policy.spec.get("architecture", {})
    return arch.get("encoder", "gee") != "concat" or int(arch.get("max_entities", 0)) >= DEMO_GOALS


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success probability."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def make_agent(name: str, env_kwargs: dict):
    """``name``: a policy checkpoint path, ``greedy`` or ``greedy-grid``.

    Returns ``(env, agent, label)`` with the environment built to the
    policy's stored observation layout (or the defaults for the baseline).
    """
    if name in ("greedy", "greedy-grid"):
        env = sim.make("navigation", **env_kwargs)
        return env, GreedyBaseline(env, planner="grid" if name == "greedy-grid" else "straight"), name
    policy = load_policy(name)
    extra = policy.spec.get("extra", {})
    if extra.get("task") != "navigation":
        raise ValueError(f"{name}: a policy for task {extra.get('task')!r}, not navigation")
    opts = dict(extra.get("env_options", {}))
    opts.setdefault("reward_form", "paper")     # policies trained before the option existed had the table's
    opts.update(env_kwargs)
    env = sim.make("navigation", **opts)
    want = dict(local_dim=env.local_dim, entity_dims=dict(env.entity_dims), action_dim=env.action_dim)
    have = policy.spec.get("obs_layout")
    if have is not None and (have["local_dim"], dict(have["entity_dims"]), have["action_dim"]) != (
            want["local_dim"], want["entity_dims"], want["action_dim"]):
        raise ValueError(f"{name}: trained on observation layout {have}, this environment gives {want}")
    return env, policy, f"{pathlib.Path(name).stem} ({extra.get('encoder', '?')})"


class SampledActions:
    """``policy`` acting with sampled actions (its own seeded stream) whatever the caller asks.

    Validation scores a policy both ways: the Beta mean (``deterministic=True``, what
    deployment runs) and sampled actions (the behaviour it was trained with); the two can
    differ by tens of points late in training (reports/navigation/learner.md, round 3)."""

    def __init__(self, policy, seed: int):
        self.policy, self.rng = policy, np.random.default_rng(seed)

    def act(self, obs, deterministic=True, rng=None):
        return self.policy.act(obs, deterministic=False, rng=self.rng)


def run_episodes(env, agent, episodes: int, seed: int = 0, progress: str | None = None,
                 gif_path=None) -> list[dict]:
    """Run ``episodes`` seeded episodes (episode k: ``env.reset(seed=seed + k)``).

    Returns one dict per episode: ``seed``, ``success`` (bool),
    ``completion_time_s`` (s, None unless success), ``goals_reached``,
    ``n_goals``, ``n_robots``, ``return`` (team return). ``gif_path``: write
    the first episode as a GIF (the env must record).
    """
    results, t0 = [], time.perf_counter()
    for k in range(episodes):
        obs = env.reset(seed=seed + k)
        ret = 0.0
        while True:
            obs, r, term, trunc, info = env.step(agent.act(obs, deterministic=True))
            ret += float(r[0])
            if term[0] or trunc[0]:
                break
        results.append({"seed": seed + k, "success": bool(info["success"]),
                        "completion_time_s": float(info["completion_time_s"]) if info["success"] else None,
                        "goals_reached": int(info.get("goals_reached", env.reached.sum())),
                        "n_goals": int(env.n_goals), "n_robots": int(env.n_agents), "return": ret})
        if k == 0 and gif_path is not None:
            env.render(path=str(gif_path))
        if progress and ((k + 1) % max(1, episodes // 10) == 0 or k + 1 == episodes):
            el = time.perf_counter() - t0
            print(f"  {progress}: {k + 1}/{episodes} episodes, success so far "
                  f"{np.mean([r['success'] for r in results]):.1%}, ETA {el / (k + 1) * (episodes - k - 1):.0f} s",
                  flush=True)
    return results


def run_episodes_batched(env_kwargs: dict, agent, episodes: int, seed: int = 0) -> list[dict]:
    """The episodes of :func:`run_episodes` (episode k: ``reset(seed=seed + k)``), all
    stepped together in one batch (``NavigationEnv.step_batch`` / ``observe_batch``).

    Faster for many short-lived evaluations (validation during training). A
    policy's actions for a batch can differ in the last bit from those for one
    episode (BLAS blocks rows by count), so an episode may end differently
    from its :func:`run_episodes` twin; the reported test numbers use that one.
    Returns the same per-episode dicts (``return`` omitted).
    """
    envs = [sim.make("navigation", **dict(env_kwargs, record=False)) for _ in range(int(episodes))]
    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
    slots = max(env.n_agents for env in envs)
    active, results = list(range(len(envs))), {}
    while active:
        batch = [envs[k] for k in active]
        counts = {c: max(env.entity_counts()[c] for env in batch) for c in ("neighbors", "goals")}
        obs = NavigationEnv.observe_batch(batch, slots, counts)
        act = agent.act(obs, deterministic=True)
        per_env = [act[i * slots:i * slots + env.n_agents] for i, env in enumerate(batch)]
        _, success, truncated, _ = NavigationEnv.step_batch(batch, per_env)
        still = []
        for i, k in enumerate(active):
            if success[i] or truncated[i]:
                env = envs[k]
                results[k] = {"seed": seed + k, "success": bool(success[i]),
                              "completion_time_s": float(env.completion_time_s) if success[i] else None,
                              "goals_reached": int(env.reached.sum()), "n_goals": int(env.n_goals),
                              "n_robots": int(env.n_agents)}
            else:
                still.append(k)
        active = still
    return [results[k] for k in range(len(envs))]


def summarize(results: list[dict]) -> dict:
    """Success count and rate with its Wilson 95 % interval, completion time
    (mean, std over successful episodes, s), mean fraction of goals reached."""
    n = len(results)
    wins = sum(r["success"] for r in results)
    times = [r["completion_time_s"] for r in results if r["success"]]
    lo, hi = wilson_interval(wins, n)
    return {"episodes": n, "successes": wins, "success_rate": wins / n if n else float("nan"),
            "success_ci95": [lo, hi],
            "completion_time_mean_s": float(np.mean(times)) if times else None,
            "completion_time_std_s": float(np.std(times)) if times else None,
            "goals_reached_fraction": float(np.mean([r["goals_reached"] / r["n_goals"] for r in results]))}


def format_summary(label: str, s: dict) -> str:
    ct = ("%.1f ± %.1f s" % (s["completion_time_mean_s"], s["completion_time_std_s"])
          if s["completion_time_mean_s"] is not None else "n/a")
    return (f"{label}: success {s['success_rate']:.1%} [{s['success_ci95'][0]:.1%}, {s['success_ci95'][1]:.1%}] "
            f"over {s['episodes']} episodes; completion {ct}; goals reached {s['goals_reached_fraction']:.1%}")
