"""sim: the pymunk world (``sim.world``) and the multi-entity tasks.

    import sim
    env = sim.make("navigation", n_robots=3, n_goals=4, terrain="open", seed=0)
    obs = env.reset()
    obs, reward, terminated, truncated, info = env.step(actions)      # actions (A, 2)
    venv = sim.make_vec("navigation", n_envs=16, seed=0)                # flattened agent slots

Tasks: ``"navigation"``, ``"centroid"``, ``"packing"`` and ``"soccer"``.

    env = sim.make("centroid", n_robots=4, seed=0)                     # actions (A, 3) body velocity
    env = sim.make("packing", n_robots=(1, 4), n_boxes=(1, 4), seed=0)  # actions (A, 3) body velocity
    env = sim.make("soccer", n_robots=3, n_opponents=3, seed=0, opponent="bot")   # actions (A, 3) body velocity
"""

from __future__ import annotations

import inspect

from .centroid import CentroidEnv
from .navigation import TERRAINS, NavigationEnv
from .packing import PackingEnv
from .soccer import SoccerEnv
from .vec import VecEnv
from .world import World

TASKS = {"navigation": NavigationEnv, "packing": PackingEnv, "soccer": SoccerEnv, "centroid": CentroidEnv}

__all__ = ["make", "make_vec", "TASKS", "TERRAINS", "CentroidEnv", "NavigationEnv", "PackingEnv", "SoccerEnv",
           "VecEnv", "World"]


def _task_class(task):
    if not isinstance(task, str) or task not in TASKS:
        raise ValueError(f"unknown task {task!r}; tasks: {list(TASKS)}")
    cls = TASKS[task]
    if cls is None:
        raise ValueError(f"{task}: not implemented yet (implemented: "
                         f"{[t for t, c in TASKS.items() if c is not None]})")
    return cls


def _check_options(task, cls, options, extra=()):
    valid = [n for n in inspect.signature(cls).parameters if n != "seed"] + list(extra)
    bad = sorted(set(options) - set(valid))
    if bad:
        raise ValueError(f"unknown option(s) {bad} for task {task!r}; valid options: {valid}")


def make(task, seed=None, **options):
    """One environment of ``task`` (see the task class for its options). Bad task/option -> ValueError."""
    cls = _task_class(task)
    _check_options(task, cls, options)
    return cls(seed=seed, **options)


def make_vec(task, n_envs, seed=None, fixed_entity_pad=False, **options):
    """``n_envs`` environments as one batch of agent slots (:class:`sim.vec.VecEnv`).

    Env ``e`` draws its episodes from ``np.random.SeedSequence([seed, e])``.
    ``record`` defaults to False here (no snapshots kept for rendering).
    """
    cls = _task_class(task)
    _check_options(task, cls, options)
    options.setdefault("record", False)
    return VecEnv(cls, n_envs, seed=seed, fixed_entity_pad=fixed_entity_pad, **options)
