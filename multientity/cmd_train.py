"""``multientity train TASK``: train a shared Beta-PPO policy with the GEE (or
the concatenation ablation) on a batch of simulated environments.

    # a short run (the defaults: the capped reward form, bootstrapped time-outs, no normalisation)
    multientity train navigation --encoder gee --iterations 400 --seed 0 --out runs/navigation_gee
    multientity train navigation --encoder gee --validate-every 200 --seed 1 --out runs/nav_s1   # with validation
    multientity train centroid --encoder gee --iterations 1000 --seed 0 --schedule linear --learning-rate 3e-4 \
        --reward-scale collision=-50 --time-limit 15 --collision-margin 0.4 --collision-shape ramp \
        --out runs/centroid_gee                                                 # the shipped centroid policy
    multientity train navigation --out runs/navigation_gee --resume --iterations 3000   # continue a run
    # the shipped GEE navigation recipe, two stages in one command (multientity/two_stage.py;
    # reports/navigation/seed_runs_capped/README.md):
    multientity train navigation --encoder gee --terrain curriculum --shaping-metric geodesic \
        --shaping-target matching --envs 64 --num-mini-batches 16 --iterations 2000 --schedule linear \
        --learning-rate 3e-4 --curriculum-replay --validate-every 50 --stage2-iterations 75 \
        --stage2-reward-form potential --stage2-gamma 0.995 --stage2-learning-rate 1e-4 --seed 0 \
        --out runs/navigation_two_stage

Checkpoints trained before the trainer sampled actions for live agent slots
only (git history: up to commit 01de6db; e.g. the run in
reports/navigation/snapshot_400/) came from another random stream, so
today the same command trains a different run of the same recipe (every run
is still reproducible from its seed at its commit).

The run folder gets ``run.json`` (the command's settings), ``progress.csv``
(one row per iteration), ``learning_curves.png``, ``checkpoint.npz`` (the
full trainer state, written atomically every ``--checkpoint-every``
iterations) and ``policy.npz`` (what ``eval``, ``render`` and ``demo`` load).
The environment options are stored in the checkpoint, so evaluation rebuilds
exactly the observation layout the policy was trained on.

``--minutes`` is a wall-time cap: the run ends after the iteration that
crosses it, even if fewer than ``--iterations`` are done, with a current
checkpoint (``--resume`` continues from there), ``policy.npz`` and the
curves. Compare encoders at equal ``--iterations``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import shutil

import numpy as np

import sim
from gee.checkpoint import write_json_atomic
from multientity.evaluation import DEMO_GOALS, SampledActions, fits_demo_setting, run_episodes_batched, summarize
from rl import PPOConfig, evaluate, train
from rl.policy import load_checkpoint
from rl.selfplay import SelfPlayConfig, SelfPlayVecEnv
from sim.centroid import COLLISION_CREDITS, COLLISION_SHAPES
from sim.navigation import ENTITY_ORDERS, REWARD_FORMS, SHAPING_CREDITS, SHAPING_METRICS, SHAPING_TARGETS
from sim.soccer import FIELD_EDGES, SHAPING_POINTS

from multientity import two_stage

HELP = "train a shared GEE (or concatenation) Beta-PPO policy on a task"


def parse_range(text: str):
    """'3' -> 3, '1-4' -> (1, 4)."""
    if "-" in text:
        a, b = text.split("-", 1)
        return (int(a), int(b))
    return int(text)


def add_arguments(parser):
    parser.add_argument("task", choices=[t for t, cls in sim.TASKS.items() if cls is not None],
                        help="the task to train on")
    parser.add_argument("--encoder", choices=("gee", "concat"), default="gee")
    parser.add_argument("--out", default=None, help="run folder (default runs/<task>_<encoder>)")
    parser.add_argument("--iterations", type=int, default=2000,
                        help="PPO iterations at most (default %(default)s: about 5 M agent-steps in navigation "
                             "with 16 envs x 64 steps)")
    parser.add_argument("--minutes", type=float, default=None, help="wall-time budget in minutes")
    parser.add_argument("--envs", type=int, default=16, help="parallel environments")
    parser.add_argument("--steps-per-env", type=int, default=64, help="decisions per env per iteration")
    parser.add_argument("--robots", default=None,
                        help="robots per episode: N or MIN-MAX (default: navigation 1-4, centroid 1-6)")
    parser.add_argument("--goals", default="1-4", help="goals per episode (navigation): N or MIN-MAX")
    parser.add_argument("--boxes", default="1-4", help="boxes per episode (packing): N or MIN-MAX")
    parser.add_argument("--opponents", default="0-3", help="soccer: opponents per match: N or MIN-MAX")
    parser.add_argument("--opponent", choices=("self-play", "bot", "still"), default="self-play",
                        help="soccer: who the opponents are in training: snapshots of the learner (rl/selfplay.py), "
                             "the scripted bot, or robots that stand still (default %(default)s)")
    parser.add_argument("--ball-shaping", type=float, default=0.0, metavar="PER_M",
                        help="soccer: scale of the potential-based robot-to-ball shaping (sim/soccer.py; "
                             "0: the paper's terms only, the default)")
    parser.add_argument("--ball-shaping-point", choices=SHAPING_POINTS, default=None,
                        help="soccer, with --ball-shaping: the shaping measures the nearest robot's distance to "
                             "the ball (the default) or to the point behind it as seen from the attacked goal")
    parser.add_argument("--unaware", action="store_true",
                        help="soccer: the neighbour-unaware ablation (no teammates or opponents observed)")
    parser.add_argument("--ball-features", action="store_true",
                        help="soccer, not in the paper: each teammate / opponent row also holds the ball's position "
                             "relative to that robot (sim/soccer.py)")
    parser.add_argument("--field-edge", choices=FIELD_EDGES, default=None,
                        help="soccer: what keeps the ball in: walls (the default) or, beyond the walls that stop "
                             "the robots, a 2 m slope that rolls it back (the paper's slopes; sim/soccer.py)")
    parser.add_argument("--kick-restitution", type=float, default=None, metavar="E",
                        help="soccer, not in the paper: restitution in [0, 1] of robot-ball contacts (default 0: "
                             "a robot pushes the ball and cannot kick it; sim/soccer.py)")
    parser.add_argument("--pool-size", type=int, default=SelfPlayConfig.pool_size,
                        help="self-play: snapshots kept in the opponent pool (FIFO)")
    parser.add_argument("--win-threshold", type=float, default=SelfPlayConfig.win_threshold,
                        help="self-play: win rate vs the pool that lets a new snapshot join")
    parser.add_argument("--snapshot-min-iterations", type=int, default=SelfPlayConfig.min_iterations,
                        help="self-play: iterations between two snapshots joining, at least")
    parser.add_argument("--match-window", type=int, default=SelfPlayConfig.window,
                        help="self-play: matches the win rate vs the pool is measured over")
    parser.add_argument("--mix-bot", type=float, default=SelfPlayConfig.p_bot, metavar="P",
                        help="self-play: probability a match is against the scripted bot instead of the pool "
                             "(its matches never count towards a snapshot joining; default %(default)s)")
    parser.add_argument("--mix-still", type=float, default=SelfPlayConfig.p_still, metavar="P",
                        help="self-play: probability a match is against robots that stand still instead of the "
                             "pool (default %(default)s)")
    parser.add_argument("--mix-bot-strength-min", type=float, default=SelfPlayConfig.bot_strength_min,
                        metavar="S", help="self-play, with --mix-bot: the bot's strength per match is uniform "
                                          "in [S, --mix-bot-strength-max] (default %(default)s)")
    parser.add_argument("--mix-bot-strength-max", type=float, default=SelfPlayConfig.bot_strength_max,
                        metavar="S", help="self-play, with --mix-bot: the top of that range; below 1 the "
                                          "full-strength bot, the yardstick, is never trained against "
                                          "(default %(default)s)")
    parser.add_argument("--mix-bot-strength-step", type=float, default=SelfPlayConfig.bot_strength_step,
                        metavar="D", help="self-play, with --mix-bot: a bot-strength curriculum: the top of the "
                                          "range starts at --mix-bot-strength-max and rises by D (to at most 1) "
                                          "each time the win rate vs the mixed bot over the last --match-window "
                                          "bot matches reaches --mix-bot-win-threshold (default %(default)s: "
                                          "fixed)")
    parser.add_argument("--mix-bot-win-threshold", type=float, default=SelfPlayConfig.bot_win_threshold,
                        metavar="W", help="self-play, with --mix-bot-strength-step: that win rate "
                                          "(default %(default)s)")
    parser.add_argument("--init-policy", default=None, metavar="NPZ",
                        help="start from this policy's parameters (policy.npz or checkpoint.npz of the same "
                             "architecture, e.g. a behaviour-cloned one) instead of a fresh init; a new run only")
    parser.add_argument("--init-pad-entity-inputs", action="store_true",
                        help="with --init-policy: its entity rows may be shorter than this run's (e.g. a policy "
                             "trained without --ball-features); the new inputs start with zero weights")
    parser.add_argument("--terrain", default="curriculum", help="navigation terrain or 'curriculum'")
    parser.add_argument("--shaping-metric", choices=SHAPING_METRICS, default="geodesic",
                        help="navigation progress shaping: straight-line or shortest-path distance to the goals "
                             "(default %(default)s, as the shipped policies)")
    parser.add_argument("--shaping-target", choices=SHAPING_TARGETS, default="matching",
                        help="navigation progress shaping towards: each goal's nearest robot, each robot's "
                             "nearest goal, the greedy robot-goal matching (default %(default)s, as the "
                             "shipped policies), or that matching held until a robot's goal is reached")
    parser.add_argument("--shaping-credit", choices=SHAPING_CREDITS, default=None,
                        help="navigation: 'team' (every robot gets the team's mean progress shaping, the default) or "
                             "'own' (each robot gets its own progress towards its target; the reward is then one "
                             "value per robot)")
    parser.add_argument("--reward-scale", action="append", default=[], metavar="TERM=SCALE",
                        help="navigation or centroid reward term scale, e.g. termination=100 (repeatable; "
                             "sim.navigation.DEFAULT_SCALES, sim.centroid.DEFAULT_SCALES list the terms)")
    parser.add_argument("--terminate-on-collision", action="store_true", default=None,
                        help="centroid: a decision with a pair of robots closer than 1.6 m ends the episode "
                             "as a failure (training only: compare-mpc runs every trial to its time limit)")
    parser.add_argument("--collision-margin", type=float, default=None, metavar="M",
                        help="centroid: the collision penalty starts M m beyond the 1.6 m constraint (default 0; "
                             "success is still judged at 1.6 m; training only, like --terminate-on-collision)")
    parser.add_argument("--time-limit", type=float, default=None, metavar="S",
                        help="centroid: training episodes of S s (default 45; compare-mpc's trials are 15 s; "
                             "training only)")
    parser.add_argument("--collision-credit", choices=COLLISION_CREDITS, default=None,
                        help="centroid: 'team' (the collision cost shared by every robot, the default) or 'own' "
                             "(each robot pays for the decisions in which it came too close; the team total is "
                             "the same; training only)")
    parser.add_argument("--collision-shape", choices=COLLISION_SHAPES, default=None,
                        help="centroid: 'step' (a robot within 1.6 m + --collision-margin pays the full collision "
                             "cost, the default) or 'ramp' (its cost grows linearly from 0 at 1.6 m + the margin "
                             "to the full cost at 1.6 m; needs --collision-margin > 0; training only)")
    parser.add_argument("--comm-radius", type=float, default=None, metavar="M",
                        help="centroid, navigation, packing: each robot sees only the neighbours within M m "
                             "(the others are masked); stored in the policy, so eval and compare-mpc use it too")
    parser.add_argument("--reward-form", choices=REWARD_FORMS, default=None,
                        help="navigation or packing reward: 'paper' (the table's terms, with their pay for lingering near a "
                             "goal); 'potential', "
                             "'offset' or 'complete' (the same terms without the reward for lingering near "
                             "unreached goals: as potential differences, minus their maximum, or with success "
                             "paying the discounted rest of their maximum; sim/navigation_reward.py); navigation "
                             "also 'capped' (the table's wage, at most --distance-cap-s seconds' worth per goal, "
                             "the rest paid on touching it; navigation's default; packing's is 'potential')")
    parser.add_argument("--distance-cap-s", type=float, default=None, metavar="S",
                        help="navigation, --reward-form capped: each goal's budget of distance pay, in seconds "
                             "at the goal (default 1.0)")
    parser.add_argument("--curriculum-replay", action="store_true", default=None,
                        help="navigation terrain curriculum: a success at the top level sends the env to a "
                             "uniformly drawn level, so the open terrains stay in the mix (without it a policy "
                             "that masters the top level trains on it alone)")
    parser.add_argument("--entity-order", choices=ENTITY_ORDERS, default=None,
                        help="navigation: entities in index order (the default) or nearest first per robot "
                             "(only the concatenation encoder can tell the difference)")
    parser.add_argument("--validate-every", type=int, default=0, metavar="N",
                        help="every N iterations, save a snapshot and evaluate it on --validate-episodes "
                             "episodes into validation.csv (0: never): navigation on the cross-corridor test "
                             "layout (seeds --validate-seed + k), packing with 4 robots x 4 boxes over the "
                             "full spawn range, soccer 3 vs the scripted bot's 3 (both: one episode per env "
                             "of a VecEnv seeded --validate-seed)")
    parser.add_argument("--validate-episodes", type=int, default=50)
    parser.add_argument("--validate-seed", type=int, default=5000)
    group = parser.add_argument_group("PPO (rl.PPOConfig; unset flags keep its defaults)")
    for f in dataclasses.fields(PPOConfig):
        if f.name == "num_steps_per_env":
            continue                                   # --steps-per-env above
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                               help=f"PPOConfig.{f.name} (default {f.default})")
        else:
            kind = {"int": int, "float": float, "str": str}.get(f.type if isinstance(f.type, str)
                                                               else f.type.__name__, str)
            group.add_argument(flag, type=kind, default=None, help=f"PPOConfig.{f.name} (default {f.default})")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint-every", type=int, default=10)
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out (its run.json supplies every option not given here)")
    parser.add_argument("--overwrite", action="store_true", help="start afresh even if --out holds a run")
    two_stage.add_arguments(parser)


def _reward_scales(items) -> dict:
    """``["term=2.5", ...]`` (--reward-scale) -> ``{"term": 2.5}``; a malformed item is a ValueError."""
    scales = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            scales[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--reward-scale: expected TERM=NUMBER, got {item!r}") from None
        if not sep:
            raise ValueError(f"--reward-scale: expected TERM=NUMBER, got {item!r}")
    return scales


def env_options_from_args(args) -> dict:
    robots = args.robots or {"centroid": "1-6", "soccer": "1-3"}.get(args.task, "1-4")
    opts = {"n_robots": parse_range(robots)}
    if args.task == "soccer":
        opts["n_opponents"] = parse_range(args.opponents)
        if args.ball_shaping:
            opts.update(ball_shaping=args.ball_shaping,
                        reward_gamma=args.gamma if args.gamma is not None else PPOConfig.gamma)
            if getattr(args, "ball_shaping_point", None):
                opts["ball_shaping_point"] = args.ball_shaping_point
        if args.unaware:
            opts.update(observe_teammates=False, observe_opponents=False)
        if getattr(args, "ball_features", False):
            opts["ball_features"] = True
        if getattr(args, "field_edge", None):
            opts["field_edge"] = args.field_edge
        if getattr(args, "kick_restitution", None) is not None:
            opts["kick_restitution"] = args.kick_restitution
    if args.task == "centroid" and getattr(args, "terminate_on_collision", None):
        opts["terminate_on_collision"] = True
    if args.task == "centroid" and getattr(args, "collision_margin", None) is not None:
        opts["collision_margin"] = float(args.collision_margin)
    if args.task == "centroid" and getattr(args, "collision_credit", None):
        opts["collision_credit"] = args.collision_credit
    if args.task == "centroid" and getattr(args, "collision_shape", None):
        opts["collision_shape"] = args.collision_shape
    if args.task == "centroid" and getattr(args, "time_limit", None) is not None:
        opts["time_limit_s"] = float(args.time_limit)
    if args.task in ("navigation", "centroid", "packing") and getattr(args, "comm_radius", None) is not None:
        opts["comm_radius"] = float(args.comm_radius)     # the env checks it (a finite number > 0)
    if args.task in ("navigation", "centroid"):
        scales = _reward_scales(getattr(args, "reward_scale", None))
        if scales:
            opts["reward_scales"] = scales
    if args.task == "navigation":
        opts.update(n_goals=parse_range(args.goals), terrain=args.terrain)
        if getattr(args, "shaping_metric", None):
            opts["shaping_metric"] = args.shaping_metric
        if getattr(args, "shaping_target", None):
            opts["shaping_target"] = args.shaping_target
        if getattr(args, "shaping_credit", None):
            opts["shaping_credit"] = args.shaping_credit
        if getattr(args, "reward_form", None):
            opts["reward_form"] = args.reward_form
        if getattr(args, "distance_cap_s", None) is not None and opts.get("reward_form") == "capped":
            opts["distance_cap_s"] = float(args.distance_cap_s)     # (a stage 2 in another form drops it)
        if getattr(args, "entity_order", None):
            opts["entity_order"] = args.entity_order
        if getattr(args, "curriculum_replay", None):
            opts["curriculum_replay"] = True
    if args.task == "packing":     # trained on the distance curriculum (sim/packing.py)
        opts.update(n_boxes=parse_range(args.boxes), curriculum=True)
        if getattr(args, "reward_form", None):
            opts["reward_form"] = args.reward_form
    return opts


def packing_validation(env_options: dict, episodes: int, seed: int):
    """Policy -> {success_rate, boxes_in_site_fraction, completion_time_mean_s} on 4 robots x 4 boxes
    over the full spawn range (no curriculum): the first episode of each env of a VecEnv of
    ``episodes`` envs seeded ``seed`` (:func:`rl.evaluate`), Beta-mean actions."""
    if episodes < 1:
        raise ValueError(f"--validate-episodes must be >= 1, got {episodes}")
    kw = {k: v for k, v in env_options.items() if k not in ("n_robots", "n_boxes", "curriculum", "curriculum_level")}
    kw.update(n_robots=4, n_boxes=4, curriculum=False)

    def validate(policy):
        row = {}
        for suffix, deterministic in (("", True), ("_sampled", False)):
            venv = sim.make_vec("packing", n_envs=episodes, seed=seed, record=False, **kw)
            eps = evaluate(policy, venv, deterministic=deterministic, seed=seed)["first_episodes"]
            done = [e["completion_time_s"] for e in eps if e["success"]]
            row.update({f"success_rate{suffix}": float(np.mean([e["success"] for e in eps])),
                        f"boxes_in_site_fraction{suffix}": float(np.mean([e["boxes_in_site"] / e["n_boxes"]
                                                                          for e in eps])),
                        f"completion_time_mean_s{suffix}": float(np.mean(done)) if done else float("nan")})
        return row
    return validate


def soccer_validation(env_options: dict, episodes: int, seed: int):
    """Policy -> win / draw / loss rates of 3 robots against the scripted bot's 3 (the fixed
    yardstick of self-play; ``success_rate`` is that win rate) and against 3 still robots
    (``..._rate_still``: training's own success mixes team sizes, so it can hide a policy that
    wins only with fewer robots), the first match of each env of a VecEnv of ``episodes`` envs
    seeded ``seed``, Beta-mean actions."""
    if episodes < 1:
        raise ValueError(f"--validate-episodes must be >= 1, got {episodes}")
    kw = {k: v for k, v in env_options.items() if k not in ("n_robots", "n_opponents", "opponent")}
    kw.update(n_robots=3, n_opponents=3)

    def validate(policy):
        rates = {}
        for opponent in ("bot", "still"):
            venv = sim.make_vec("soccer", n_envs=episodes, seed=seed, record=False, opponent=opponent, **kw)
            eps = evaluate(policy, venv)["first_episodes"]
            rates.update({f"{o}_rate_{opponent}": float(np.mean([e["outcome"] == o for e in eps]))
                          for o in ("win", "draw", "loss")})
        return dict(success_rate=rates["win_rate_bot"], **rates)
    return validate


def cross_corridor_validation(env_options: dict, episodes: int, seed: int):
    """Policy -> {success_rate, goals_reached_fraction, completion_time_mean_s} on the paper's
    test layout (4 robots in one corner room, goals in the other three), episodes
    ``seed + k``, batched; the training options fix the observation layout. Scored with
    Beta-mean actions and again with sampled ones (columns ``..._sampled``, stream seeded ``seed``),
    and with Beta-mean actions in the demo's setting (3 robots, 5 goals, open terrain; columns
    ``demo_...``; not for a concatenation policy, which cannot take 5 goals): the cross-corridor
    layout alone cannot see a policy forget the open terrains."""

    if episodes < 1:
        raise ValueError(f"--validate-episodes must be >= 1, got {episodes}")
    kw = {k: v for k, v in env_options.items() if k not in ("n_robots", "n_goals", "terrain", "curriculum_replay")}
    cross = dict(kw, n_robots=4, n_goals=3, terrain="cross_corridor", shaping=False)
    demo = dict(kw, n_robots=3, n_goals=DEMO_GOALS, terrain="open", shaping=False)

    def validate(policy):
        row = {}
        settings = [("", cross, (("", policy), ("_sampled", SampledActions(policy, seed))))]
        if fits_demo_setting(policy):
            settings.append(("demo_", demo, (("", policy),)))
        for prefix, setting, agents in settings:
            for suffix, agent in agents:
                s = summarize(run_episodes_batched(setting, agent, episodes, seed))
                ct = s["completion_time_mean_s"]
                row.update({f"{prefix}success_rate{suffix}": s["success_rate"],
                            f"{prefix}goals_reached_fraction{suffix}": s["goals_reached_fraction"],
                            f"{prefix}completion_time_mean_s{suffix}": float("nan") if ct is None else ct})
        return row
    return validate


# The default reward of `multientity train navigation`: the table's distance wage, at most 1 s of it per goal, the
# rest paid at the touch (sim/navigation_reward.py). The table's own form ("paper") pays for hovering near a goal and
# a long run learns to (reports/navigation/learner.md, rounds 18-20); it stays one flag away, --reward-form paper.
NAVIGATION_REWARD_FORM = "capped"

# Options that define a run: on --resume they come from its run.json, and giving a
# different value is an error (everything else -- iterations, minutes, checkpointing,
# validation -- may change between the pieces of a run).
RUN_DEFINING = ("task", "encoder", "envs", "steps_per_env", "robots", "goals", "boxes", "terrain",
                "shaping_metric", "shaping_target", "shaping_credit", "reward_scale", "reward_form", "distance_cap_s",
                "entity_order",
                "curriculum_replay", "terminate_on_collision", "collision_margin", "collision_credit",
                "collision_shape", "time_limit", "comm_radius", "dtype", "seed", "opponents", "opponent", "unaware",
                "ball_shaping", "ball_shaping_point", "ball_features", "field_edge", "kick_restitution", "pool_size",
                "win_threshold", "snapshot_min_iterations", "match_window", "mix_bot", "mix_still",
                "mix_bot_strength_min", "mix_bot_strength_max", "mix_bot_strength_step", "mix_bot_win_threshold",
                "init_policy", "init_pad_entity_inputs") + tuple(
    f.name for f in dataclasses.fields(PPOConfig) if f.name != "num_steps_per_env")
VALIDATION = ("validate_every", "validate_episodes", "validate_seed")
RUN_FILES = ("run.json", "progress.csv", "validation.csv", "checkpoint.npz", "policy.npz", "learning_curves.png")


def _defaults(task):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return vars(parser.parse_args([task]))


def take_stored_settings(args, stored: dict, defining, where: str, keep=VALIDATION) -> None:
    """Resume's rule for options: each option in ``defining`` comes from ``stored`` (a run.json's
    settings) and a given value that contradicts it is a ValueError naming ``where``; each in
    ``keep`` may change between the pieces of a run, but comes from ``stored`` when not given."""
    defaults = _defaults(args.task)
    # an option the run.json lacks (a run from before the option existed) ran at its default
    clash = [f"--{k.replace('_', '-')} {getattr(args, k)!r} (the run has {stored.get(k, defaults.get(k))!r})"
             for k in defining if getattr(args, k, None) != defaults.get(k)
             and getattr(args, k, None) != stored.get(k, defaults.get(k))]
    if clash:
        raise ValueError(f"--resume: these options contradict the {where}: " + "; ".join(clash))
    for k in defining:
        if k in stored:
            setattr(args, k, stored[k])
    for k in keep:
        if k in stored and getattr(args, k, None) == defaults.get(k):
            setattr(args, k, stored[k])


def settle_resume(args, out: pathlib.Path) -> int:
    """On --resume: take the run's options from its run.json, refuse contradicting ones, and
    return the iteration of its checkpoint (whose later CSV rows are replayed)."""
    if not (out / "checkpoint.npz").is_file() or not (out / "run.json").is_file():
        raise ValueError(f"--resume: {out} holds no run to continue (checkpoint.npz and run.json)")
    take_stored_settings(args, json.loads((out / "run.json").read_text())["settings"], RUN_DEFINING,
                         f"run in {out}")
    _, spec, _ = load_checkpoint(out / "checkpoint.npz")
    return int(spec["iteration"])


def prepare_folder(args, out: pathlib.Path) -> None:
    """Refuse to write a new run over an existing one unless --overwrite (then remove its files)."""
    if args.resume or not out.exists() or not any(out.iterdir()):
        return
    if not args.overwrite:
        raise ValueError(f"{out} already holds files; continue it with --resume, start afresh with "
                         f"--overwrite, or choose another --out")
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / "snapshots", ignore_errors=True)


def interrupted(args) -> str:
    """What Ctrl-C leaves behind (printed by the CLI)."""
    out = pathlib.Path(args.out or f"runs/{args.task}_{args.encoder}")
    if args.stage2_iterations or two_stage.is_two_stage(out):
        return two_stage.interrupted(args)
    try:
        _, spec, _ = load_checkpoint(out / "checkpoint.npz")
    except ValueError:
        return f"no checkpoint in {out} yet"
    return (f"the checkpoint in {out} is at iteration {spec['iteration']}; continue with "
            f"`multientity train {args.task} --out {out} --resume --iterations {args.iterations}`")


def run(args) -> int:
    out = pathlib.Path(args.out or f"runs/{args.task}_{args.encoder}")
    if args.task == "navigation" and args.reward_form is None and not args.resume:
        # written into run.json's settings, so a run says which form it trained with; a resumed run keeps its
        # own (one whose settings name none dates from when the table's form, "paper", was the default)
        args.reward_form = NAVIGATION_REWARD_FORM
    if args.distance_cap_s is not None and "capped" not in (args.reward_form, args.stage2_reward_form):
        raise ValueError("--distance-cap-s: only with --reward-form capped (or --stage2-reward-form capped)")
    if args.distance_cap_s is not None and not args.distance_cap_s > 0:
        raise ValueError(f"--distance-cap-s must be > 0, got {args.distance_cap_s}")
    if args.stage2_iterations or (args.resume and two_stage.is_two_stage(out)):
        return two_stage.run(args, run_one_stage)
    two_stage.check_options(args)
    return run_one_stage(args)


def run_one_stage(args) -> int:
    """Train one run (the whole command, or one stage of a two-stage one)."""
    if args.minutes is not None and not args.minutes > 0:
        raise ValueError(f"--minutes must be > 0, got {args.minutes}")
    if args.iterations < 1:
        raise ValueError(f"--iterations must be >= 1, got {args.iterations}")
    if args.envs < 1 or args.steps_per_env < 1:
        raise ValueError("--envs and --steps-per-env must be >= 1")
    if args.resume and args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if args.curriculum_replay and (args.task != "navigation" or args.terrain != "curriculum"):
        raise ValueError("--curriculum-replay: only for navigation on the terrain curriculum (--terrain curriculum)")
    if args.reward_scale and args.task not in ("navigation", "centroid"):
        raise ValueError("--reward-scale: only for navigation and centroid")
    if args.terminate_on_collision and args.task != "centroid":
        raise ValueError("--terminate-on-collision: only for centroid")
    if args.collision_margin is not None and args.task != "centroid":
        raise ValueError("--collision-margin: only for centroid")
    if args.collision_credit and args.task != "centroid":
        raise ValueError("--collision-credit: only for centroid")
    if args.collision_shape and args.task != "centroid":
        raise ValueError("--collision-shape: only for centroid")
    if args.time_limit is not None and args.task != "centroid":
        raise ValueError("--time-limit: only for centroid")
    if args.shaping_credit and args.task != "navigation":
        raise ValueError("--shaping-credit: only for navigation")
    if args.comm_radius is not None and args.task == "soccer":
        raise ValueError("--comm-radius: only for centroid, navigation and packing")
    if args.ball_features and args.task != "soccer":
        raise ValueError("--ball-features: only for soccer")
    if args.field_edge and args.task != "soccer":
        raise ValueError("--field-edge: only for soccer")
    if args.kick_restitution is not None and args.task != "soccer":
        raise ValueError("--kick-restitution: only for soccer")
    if args.init_pad_entity_inputs and not args.init_policy:
        raise ValueError("--init-pad-entity-inputs: only with --init-policy")
    if args.ball_shaping_point and not (args.task == "soccer" and args.ball_shaping):
        raise ValueError("--ball-shaping-point: only for soccer with --ball-shaping > 0")
    strengths = ((args.mix_bot_strength_min, args.mix_bot_strength_max, args.mix_bot_strength_step,
                  args.mix_bot_win_threshold)
                 != (SelfPlayConfig.bot_strength_min, SelfPlayConfig.bot_strength_max,
                     SelfPlayConfig.bot_strength_step, SelfPlayConfig.bot_win_threshold))
    if (args.mix_bot or args.mix_still or strengths) and not (args.task == "soccer" and args.opponent == "self-play"):
        raise ValueError("--mix-bot, --mix-still, --mix-bot-strength-*: only for soccer with --opponent self-play")
    if strengths and not args.mix_bot:
        raise ValueError("--mix-bot-strength-min/-max/-step, --mix-bot-win-threshold: only with --mix-bot > 0")
    out = pathlib.Path(args.out or f"runs/{args.task}_{args.encoder}")
    prepare_folder(args, out)
    if args.resume:
        start = settle_resume(args, out)
        done = sum(1 for _ in open(out / "progress.csv")) - 1 if (out / "progress.csv").is_file() else 0
        print(f"resuming {out} from its checkpoint at iteration {start}"
              + (f" (iterations {start + 1}-{done} of progress.csv are replayed)" if done > start else ""))
    env_options = env_options_from_args(args)
    if args.task == "navigation":
        env_options.setdefault("reward_form", "paper")          # (a resumed run from before the default changed)
        env_options.setdefault("reward_gamma", args.gamma if args.gamma is not None else PPOConfig.gamma)
    if args.task == "packing":
        # the potential form: loophole-free, and it learns (three seeds in reports/packing/README.md);
        # the table's form learned and then lingered (reports/packing/first_run/)
        env_options.setdefault("reward_form", "potential")
        env_options.setdefault("reward_gamma", args.gamma if args.gamma is not None else PPOConfig.gamma)
    # record=False: training never renders, so no per-step snapshots (not an env option of the policy)
    if args.task == "soccer" and args.opponent != "self-play":
        env_options["opponent"] = args.opponent
    venv = sim.make_vec(args.task, n_envs=args.envs, seed=args.seed, record=False, **env_options)
    if args.task == "soccer" and args.opponent == "self-play":
        venv = SelfPlayVecEnv(venv, SelfPlayConfig(pool_size=args.pool_size, win_threshold=args.win_threshold,
                                                   min_iterations=args.snapshot_min_iterations,
                                                   window=args.match_window, seed=args.seed,
                                                   p_bot=args.mix_bot, p_still=args.mix_still,
                                                   bot_strength_min=args.mix_bot_strength_min,
                                                   bot_strength_max=args.mix_bot_strength_max,
                                                   bot_strength_step=args.mix_bot_strength_step,
                                                   bot_win_threshold=args.mix_bot_win_threshold))
    cfg_kw = {"num_steps_per_env": args.steps_per_env}
    for f in dataclasses.fields(PPOConfig):
        if f.name != "num_steps_per_env" and getattr(args, f.name, None) is not None:
            cfg_kw[f.name] = getattr(args, f.name)
    config = None if args.resume else PPOConfig(**cfg_kw)
    network = None if args.resume else {"encoder": args.encoder, "dtype": np.dtype(args.dtype).type}
    extra = {"task": args.task, "encoder": args.encoder, "env_options": env_options, "n_envs": args.envs}
    out.mkdir(parents=True, exist_ok=True)
    if not args.resume:
        settings = {k: v for k, v in vars(args).items() if not k.startswith("_")}
        write_json_atomic(out / "run.json", {"command": "multientity train", "settings": settings, **extra})
    validate = None
    if args.validate_every:
        if args.task not in ("navigation", "packing", "soccer"):
            raise ValueError("--validate-every: validation episodes exist for navigation, packing and soccer only")
        make = {"navigation": cross_corridor_validation, "packing": packing_validation,
                "soccer": soccer_validation}[args.task]
        validate = make(env_options, args.validate_episodes, args.validate_seed)
    summary = train(venv, out, iterations=args.iterations, config=config, network=network, resume=args.resume,
                    seed=args.seed, checkpoint_every=args.checkpoint_every, extra_spec=extra,
                    max_seconds=60 * args.minutes if args.minutes else None, validate=validate,
                    validate_every=args.validate_every or 0, init_policy=args.init_policy,
                    init_pad_entity_inputs=args.init_pad_entity_inputs)
    if summary["budget_hit"]:
        print(f"wall-time cap of {args.minutes:g} min reached at iteration {summary['iteration']} "
              f"of {args.iterations}")
    print(f"policy: {summary['policy']}")
    print(f"outputs in {out}/")
    return 0
