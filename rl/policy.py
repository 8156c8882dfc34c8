"""Trained policies on disk and at work: checkpoint files, ``Policy``, ``load_policy``, ``evaluate``.

A checkpoint is gee's format (``gee/checkpoint.py``: an ``.npz`` read with
``allow_pickle=False``, parameters under ``params/<name>``, a JSON spec in
``__spec__``) tagged ``kind = "rl.train"``. Its spec carries the
architecture (with ``entity_order``, the order of the input categories),
the observation layout, the action bounds, the PPO config, counts and
versions. A policy trained behind observation normalisation also carries
the statistics (``obs_norm/...``, see ``rl/normalizer.py``); ``load_policy``
applies them, so a deployed policy sees its inputs exactly as in training.
"""

from __future__ import annotations

import os

import numpy as np

from gee import CheckpointError
from gee import build_actor_critic
from gee import load_checkpoint as _gee_load
from gee import save_checkpoint as _gee_save

from . import beta
from .normalizer import ObsNormalizer

KIND = "rl.train"        # spec["kind"] of the files written here
FORMAT_VERSION = 1       # spec["rl_format_version"]


# ----------------------------------------------------------------------------
# Checkpoint files (gee's format: params + JSON spec + extra arrays)
# ----------------------------------------------------------------------------

def save_checkpoint(path, params: dict, spec: dict, extra: dict | None = None) -> None:
    """``gee.save_checkpoint`` (atomic .npz: ``params/...``, ``__spec__``, extra groups) tagged as ours."""
    _gee_save(path, params, dict(spec, kind=KIND, rl_format_version=FORMAT_VERSION), extra)


def load_checkpoint(path):
    """Read a checkpoint -> (params, spec, extra); ValueError (gee.CheckpointError) naming the problem."""
    params, spec, extra = _gee_load(path)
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
    features; the spec stores it as a list (``spec["entity_order"]``) so that
    it never depends on how a JSON reader orders an object's keys.
    """
    arch = dict(spec["architecture"])
    order = spec.get("entity_order")
    if order is not None:
        if sorted(order) != sorted(arch["entity_dims"]):
            raise CheckpointError(f"entity_order {order} does not list the categories {sorted(arch['entity_dims'])}")
        arch["entity_dims"] = {c: arch["entity_dims"][c] for c in order}
    return arch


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
    params, spec, arrays = load_checkpoint(path)
    if "entity_order" not in spec:
        raise CheckpointError(f"{os.fspath(path)}: the spec lacks 'entity_order'")
    ac = build_actor_critic(_arch_in_order(spec), params, where=os.fspath(path))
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

    Returns ``{"episodes", "success_rate", "return_mean", "length_mean", "first_episodes"}``,
    the last a list, by env index, of those episodes' metric dicts (``info["episodes"]``
    entries: the task's own metrics, e.g. packing's ``boxes_in_site``).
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
            "length_mean": float(np.mean([e["length"] for e in eps])),
            "first_episodes": [first[k] for k in sorted(first)]}
