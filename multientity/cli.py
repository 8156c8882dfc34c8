"""The ``multientity`` console command.

Each subcommand lives in its own module ``multientity/cmd_<name>.py`` that
defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``
(and ``OUT_IS_FILE = True`` when its ``--out`` names a file, not a folder).
Only subcommands whose module exists are listed, so ``multientity --help``
shows exactly what the checkout can do. Building the parser imports every
subcommand module, and with it ``sim``, ``rl`` and scipy (about 1 s); only
gRPC (``hub``, ``deploy``) and matplotlib are left to the commands that use
them.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import pathlib
import sys
import tempfile

from multientity import __version__

# Single-threaded BLAS unless the user says otherwise. This project's matmuls
# are small (tens to thousands of rows); OpenBLAS's threads spin-wait, and on
# a shared 2-core machine that made a 64x156 @ 156x128 product ~300x slower
# (9.6 ms vs 0.03 ms; compare `OPENBLAS_NUM_THREADS=2` and `=1` runs of
# benchmarks/bench_gee.py, which prints that product's time). Must be set
# before NumPy is first imported, which the subcommand modules do.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Subcommand name -> module. The order is the order shown in --help.
SUBCOMMANDS = {
    "demo": "multientity.cmd_demo",
    "train": "multientity.cmd_train",
    "eval": "multientity.cmd_eval",
    "render": "multientity.cmd_render",
    "compare-mpc": "multientity.cmd_compare_mpc",
    "hub": "multientity.cmd_hub",
    "deploy": "multientity.cmd_deploy",
    "reproduce": "multientity.cmd_reproduce",
    "compare-runs": "multientity.cmd_compare_runs",
    "gradcheck": "multientity.cmd_gradcheck",
    "baseline": "multientity.cmd_baseline",
    "saliency": "multientity.cmd_saliency",
}


def available_subcommands() -> dict[str, str]:
    """Subcommands whose implementing module is present in this checkout."""
    return {name: mod for name, mod in SUBCOMMANDS.items()
            if importlib.util.find_spec(mod) is not None}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multientity",
        description="Multi-robot RL with permutation-invariant Global Entity Encoders "
                    "(pure-NumPy reference implementation).")
    parser.add_argument("--version", action="version", version=f"multientity {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show Python tracebacks for errors (also MULTIENTITY_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in available_subcommands().items():
        module = importlib.import_module(modname)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# What a user can get wrong (a bad option value, a missing, corrupted or foreign
# file, a folder that cannot be written) raises one of these with a message that
# names the problem; the command line shows the message, not a traceback. Anything
# else is a bug and keeps its traceback.
USER_ERRORS = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)


def check_writable_folder(path, name="--out") -> None:
    """Prove that the folder ``path`` exists and takes files, or can be created; ValueError otherwise.

    Nothing is created: the check writes (and removes) a temporary file in
    ``path`` or, when it does not exist yet, in its nearest existing
    ancestor, so a command that then fails leaves no empty folder behind.
    """
    probe = os.path.abspath(os.fspath(path))
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    try:
        if not os.path.isdir(probe):
            raise NotADirectoryError(20, "Not a directory")
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as err:
        raise ValueError(f"{name} {os.fspath(path)!r} is not a writable folder: {err.strerror or err}") from None


def report_folder(args, default: str, shipped) -> str:
    """Where a report command writes: ``--out``, else ``default`` (under ``runs/``); the checkout's
    ``shipped`` reports folder only with ``--update-reports`` (a quick look must not overwrite it)."""
    if args.update_reports and args.out is not None:
        raise ValueError("--out and --update-reports exclude each other (--update-reports writes to "
                         f"{os.fspath(shipped)})")
    out = os.fspath(shipped) if args.update_reports else (args.out or default)
    check_writable_folder(out)
    return out


def checkout_relative(path) -> str:
    """``path`` relative to this checkout when inside it, as the reports quote files; else as given."""
    root = pathlib.Path(__file__).resolve().parents[1]
    try:
        return str(pathlib.Path(path).resolve().relative_to(root))
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> int:
    """Run a subcommand; user errors -> one line ``multientity <cmd>: error: ...`` and exit 2.

    ``--debug`` (before the command) or ``MULTIENTITY_DEBUG=1`` shows the
    traceback instead. Ctrl-C ends with one line (exit 130); a command may add
    what it saved by defining ``interrupted(args) -> str``.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 0
    debug = args.debug or os.environ.get("MULTIENTITY_DEBUG", "") not in ("", "0")
    try:
        out = getattr(args, "out", None)
        if out:                   # before any long work: the results must have somewhere to go
            is_file = getattr(importlib.import_module(SUBCOMMANDS[args.command]), "OUT_IS_FILE", False)
            check_writable_folder(os.path.dirname(os.path.abspath(out)) if is_file else out)
        return int(args._run(args) or 0)
    except USER_ERRORS as err:
        if debug:
            raise
        print(f"multientity {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if debug:
            raise
        module = importlib.import_module(SUBCOMMANDS[args.command])
        extra = getattr(module, "interrupted", None)
        note = extra(args) if extra is not None else ""
        print(f"\nmultientity {args.command}: interrupted" + (f"; {note}" if note else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
