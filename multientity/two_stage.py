"""``multientity train TASK ... --stage2-iterations N``: one command, a run in two stages.

Stage 1 is the command as given, trained into ``OUT/stage1/``. Stage 2 starts from
stage 1's final policy (``--init-policy``: its parameters; a fresh optimizer, curriculum
and random stream from the same seed) and trains N more iterations into ``OUT/stage2/``
with up to three settings changed: the reward form (``--stage2-reward-form``), the
discount (``--stage2-gamma``) and the learning rate (``--stage2-learning-rate``); every
other option is stage 1's. The navigation recipe that ships (reports/navigation/learner.md,
round 20) is 2,000 iterations of the capped reward form, then 75 of the potential form,
which pays nothing for lingering near a goal, with a longer discount and a lower learning rate.

Each stage folder is an ordinary run (run.json, progress.csv, validation.csv,
checkpoint.npz, policy.npz, curves). ``OUT/`` gets the two end to end:

- ``progress.csv`` and ``validation.csv``: stage 1's rows, then stage 2's with
  ``iteration``, ``agent_steps``, ``env_steps`` and ``time_s`` continuing stage 1's
  last row (training time, validation excluded, as in one run); a ``stage`` column (1 or 2);
- ``learning_curves.png`` of those rows; ``policy.npz``: stage 2's final policy;
- ``run.json``: the command's settings and what each stage changed.

So ``compare-runs``, ``reproduce navigation --gee-run`` and ``eval`` read ``OUT/`` as one
run. ``--resume`` continues whichever stage is unfinished (stage 2 only after stage 1 has
its final policy; a stage with its final policy.npz and no checkpoint counts as finished); the
stages' lengths and stage 2's settings come from ``OUT/run.json``.
Stage 2 of this command trains exactly what the separate command
``multientity train TASK ... --init-policy OUT/stage1/policy.npz`` with the changed
options would (tested).
"""

from __future__ import annotations

import copy
import json
import pathlib
import shutil

from gee.checkpoint import atomic_path, write_json_atomic
from rl.plotting import plot_learning_curves
from rl.policy import load_checkpoint
from rl.run import read_csv, write_csv_atomic
from sim.navigation import REWARD_FORMS

# the options stage 2 may change, each as "--stage2-X" -> the stage-1 option X
STAGE2_OPTIONS = {"stage2_reward_form": "reward_form", "stage2_gamma": "gamma",
                  "stage2_learning_rate": "learning_rate"}
# columns that count up over a run: stage 2's continue from stage 1's last row
CUMULATIVE = ("iteration", "agent_steps", "env_steps", "time_s")
MERGED_FILES = ("run.json", "progress.csv", "validation.csv", "policy.npz", "learning_curves.png")


def add_arguments(parser):
    group = parser.add_argument_group("a second stage (multientity/two_stage.py)")
    group.add_argument("--stage2-iterations", type=int, default=0, metavar="N",
                       help="after --iterations, train N more from the final policy (into OUT/stage2/; OUT/ "
                            "gets both stages end to end); 0: one stage (default)")
    group.add_argument("--stage2-reward-form", default=None, choices=REWARD_FORMS,
                       help="stage 2's --reward-form (default: stage 1's)")
    group.add_argument("--stage2-gamma", type=float, default=None, metavar="G",
                       help="stage 2's --gamma (default: stage 1's)")
    group.add_argument("--stage2-learning-rate", type=float, default=None, metavar="LR",
                       help="stage 2's --learning-rate (default: stage 1's)")


def is_two_stage(out: pathlib.Path) -> bool:
    """Does ``out`` hold a two-stage run (its run.json lists stages)?"""
    p = out / "run.json"
    return p.is_file() and "stages" in json.loads(p.read_text())


def check_options(args) -> None:
    """The options of a two-stage command that cannot work; ValueError naming them."""
    if args.stage2_iterations < 0:
        raise ValueError(f"--stage2-iterations must be >= 0, got {args.stage2_iterations}")
    if not args.stage2_iterations:
        given = [f"--{k.replace('_', '-')}" for k in STAGE2_OPTIONS if getattr(args, k) is not None]
        if given and not args.resume:
            raise ValueError(f"{', '.join(given)}: only with --stage2-iterations N > 0")
        return
    if args.minutes is not None:
        raise ValueError("--minutes: not with --stage2-iterations (a wall-time cap would cut stage 1 short "
                         "and start stage 2 from an unfinished policy)")
    if args.stage2_reward_form is not None and args.task not in ("navigation", "packing"):
        raise ValueError("--stage2-reward-form: only for navigation and packing")


def _stage_state(folder: pathlib.Path, iterations: int) -> str:
    """'done' (the stage's checkpoint is at its last iteration and its policy.npz is written),
    'started' (a checkpoint to resume from) or 'new' (no checkpoint yet).

    A stage whose checkpoint was removed (the report folders keep policy.npz and the logs only)
    is 'done' if its policy.npz is at the stage's last iteration; one that is not is a ValueError,
    since a 'new' stage is cleared and trained again, which would delete that policy."""
    ckpt = folder / "checkpoint.npz"
    if not ckpt.is_file() and (folder / "policy.npz").is_file():
        _, spec, _ = load_checkpoint(folder / "policy.npz")
        if int(spec["iteration"]) >= iterations and (folder / "run.json").is_file():
            return "done"
        raise ValueError(f"--resume: {folder} holds a policy.npz at iteration {int(spec['iteration'])} of "
                         f"{iterations} but no checkpoint.npz to continue from; training the stage again "
                         f"would delete it (move it away first, or restore the checkpoint)")
    if not ckpt.is_file() or not (folder / "run.json").is_file():
        return "new"
    _, spec, _ = load_checkpoint(ckpt)
    if int(spec["iteration"]) >= iterations and (folder / "policy.npz").is_file():
        return "done"
    return "started"


def _settle(args, out: pathlib.Path) -> None:
    """On --resume: every option of the command from OUT/run.json (a stage not yet started is built
    from them), as for one stage; the stages' lengths and stage 2's settings too."""
    # imported here, not at the top: cmd_train imports this module, so a top-level import would be circular
    from multientity.cmd_train import RUN_DEFINING, VALIDATION, take_stored_settings
    take_stored_settings(args, json.loads((out / "run.json").read_text())["settings"],
                         ("iterations", "stage2_iterations", *STAGE2_OPTIONS, *RUN_DEFINING),
                         f"two-stage run in {out}", keep=(*VALIDATION, "checkpoint_every"))


def stage_args(args, stage: int, out: pathlib.Path, state: str):
    """The single-stage command of ``stage`` (1 or 2) of the two-stage command ``args``."""
    a = copy.copy(args)
    a.out = str(out / f"stage{stage}")
    a.stage2_iterations = 0
    for k in STAGE2_OPTIONS:
        setattr(a, k, None)
    a.resume, a.overwrite = state == "started", state == "new"     # 'new': clear a stage that never checkpointed
    if stage == 2:
        a.iterations = args.stage2_iterations
        if state == "new":        # on resume the stage's run.json supplies these (and its init policy's path)
            for k2, k in STAGE2_OPTIONS.items():
                if getattr(args, k2) is not None:
                    setattr(a, k, getattr(args, k2))
            a.init_policy = str(out / "stage1" / "policy.npz")
        else:
            a.init_policy = None
            for k in STAGE2_OPTIONS.values():
                setattr(a, k, None)
    if a.reward_form != "capped":     # the cap belongs to the stage in the capped form (on resume, its run.json)
        a.distance_cap_s = None
    return a


def merge(out: pathlib.Path) -> None:
    """Write OUT/progress.csv and OUT/validation.csv from the stage folders, stage 2 continuing
    stage 1's cumulative columns, and OUT/learning_curves.png of them."""
    s1, s2 = out / "stage1", out / "stage2"
    progress1 = read_csv(s1 / "progress.csv") if (s1 / "progress.csv").is_file() else []
    last = progress1[-1] if progress1 else {}           # where stage 2's counters continue from
    for name in ("progress.csv", "validation.csv"):
        first = progress1 if name == "progress.csv" else read_csv(s1 / name) if (s1 / name).is_file() else []
        second = read_csv(s2 / name) if (s2 / name).is_file() else []
        rows = [dict(r, stage=1) for r in first]
        for r in second:
            rows.append(dict(r, stage=2, **{k: r[k] + last[k] for k in CUMULATIVE if k in r and k in last}))
        for r in rows:          # integers stay integers in the CSV
            for k in ("iteration", "agent_steps", "env_steps", "episodes", "stage"):
                if k in r and r[k] == r[k]:
                    r[k] = int(r[k])
        if rows:
            write_csv_atomic(out / name, rows, fieldnames=list(dict.fromkeys(["stage", *(k for r in rows for k in r)])))
    if (out / "progress.csv").is_file():
        plot_learning_curves(out / "progress.csv", out / "learning_curves.png")


def run(args, run_one) -> int:
    """Train the two stages of ``args`` (``run_one(stage_args)`` trains one stage: cmd_train's
    single-stage ``run``), then write OUT's merged files."""
    out = pathlib.Path(args.out or f"runs/{args.task}_{args.encoder}")
    if args.resume and args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if args.resume:
        if not is_two_stage(out):
            raise ValueError(f"--resume: {out} holds no two-stage run to continue (run.json with stages)")
        _settle(args, out)
    else:       # refuses a folder with files unless --overwrite, then removes a run's files (these too)
        from multientity.cmd_train import prepare_folder        # not at the top: see _settle
        prepare_folder(args, out)
        if args.overwrite:
            for folder in ("stage1", "stage2"):
                shutil.rmtree(out / folder, ignore_errors=True)
    check_options(args)
    out.mkdir(parents=True, exist_ok=True)
    if not args.resume:
        settings = {k: v for k, v in vars(args).items() if not k.startswith("_")}
        changed = {STAGE2_OPTIONS[k]: v for k, v in settings.items() if k in STAGE2_OPTIONS and v is not None}
        write_json_atomic(out / "run.json", {
            "command": "multientity train", "settings": settings, "task": args.task, "encoder": args.encoder,
            "stages": [{"folder": "stage1", "iterations": args.iterations},
                       {"folder": "stage2", "iterations": args.stage2_iterations, "changed": changed,
                        "init_policy": "stage1/policy.npz"}]})
    for stage, iterations in ((1, args.iterations), (2, args.stage2_iterations)):
        state = _stage_state(out / f"stage{stage}", iterations)
        if state == "done":
            print(f"stage {stage}: done ({out / f'stage{stage}'})")
            continue
        print(f"stage {stage} of 2: {iterations} iterations into {out / f'stage{stage}'}"
              + (" (resumed)" if state == "started" else ""))
        try:
            code = run_one(stage_args(args, stage, out, state))
        except ValueError:
            if stage == 1 and state == "new" and _stage_state(out / "stage1", iterations) == "new":
                for name in MERGED_FILES:    # refused before training: leave no half-made run behind
                    (out / name).unlink(missing_ok=True)
                shutil.rmtree(out / "stage1", ignore_errors=True)
            raise
        merge(out)
        if code:
            return code
    with atomic_path(out / "policy.npz") as tmp:
        shutil.copyfile(out / "stage2" / "policy.npz", tmp)
    print(f"policy (stage 2's final): {out / 'policy.npz'}")
    return 0


def interrupted(args) -> str:
    """What Ctrl-C leaves behind in a two-stage run."""
    out = pathlib.Path(args.out or f"runs/{args.task}_{args.encoder}")
    return (f"each stage in {out} keeps its last checkpoint; continue with "
            f"`multientity train {args.task} --out {out} --resume`")
