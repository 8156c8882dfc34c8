"""Checkpoints: one ``.npz`` of arrays plus a JSON spec, written atomically.

File layout (a plain zip of ``.npy`` members, readable by ``np.load``):
  ``__spec__``        uint8 array, the UTF-8 JSON spec (architecture, task,
                      observation layout, config, versions, ...)
  ``params/<name>``   the network parameters (PyTorch naming and shapes)
  ``<group>/<name>``  anything else the caller stores (optimizer state, RNG ...)

Loading uses ``allow_pickle=False``: a checkpoint is data, never code. A
missing, truncated, corrupted or mismatched file raises ``CheckpointError``
(a ``ValueError``) whose message names the file and the problem.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import pathlib
import signal
import tempfile
import threading
import zipfile
from typing import Mapping

import numpy as np
import scipy

from gee.network import ActorCritic

FORMAT = "multientity-checkpoint-v1"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used, with the reason."""


def _versions() -> dict:
    """The versions stamped into a checkpoint's spec.

    The project's version is that of the installed ``multientity``
    distribution (gee imports nothing of the console package), or
    ``"unknown"`` when gee runs from a tree that was never installed.
    """
    try:
        version = importlib.metadata.version("multientity")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    return {"multientity": version, "numpy": np.__version__, "scipy": scipy.__version__}


def default_file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give (0o666 minus the umask).

    ``tempfile.mkstemp`` creates 0o600 files; atomic writers chmod their temp
    file to this before renaming it, so outputs are as readable as usual.
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def sigint_held():
    """Hold a Ctrl-C (SIGINT) until the block ends, then raise ``KeyboardInterrupt``.

    A KeyboardInterrupt raised inside ``np.savez`` leaves its zip file with an
    open member; closing it then raises ``ValueError`` ("Can't close the ZIP
    file while there is an open writing handle"), which replaces the interrupt,
    so the user sees an error instead of "interrupted". Holding the signal for
    the few milliseconds of a write lets the file be finished and renamed
    first. Only the main thread can install handlers, and only Python's default
    handler is replaced: an ignored SIGINT or a caller's own handler is kept.
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:                       # only after a clean block: an exception from it wins
        raise KeyboardInterrupt


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """The project's one atomic file writer: ``with atomic_path(p) as tmp:`` write ``tmp``.

    Yields a fresh temporary path in ``path``'s folder (created if missing;
    ``suffix`` lets writers that infer the format from the name, such as
    matplotlib or ``np.savez``, see the right one). On a clean exit the file
    gets the usual mode (:func:`default_file_mode`) and ``os.replace`` moves it
    over ``path`` in one step, so readers see the old file or the new one,
    never a partial one. On an exception the temporary file is removed and the
    exception propagates. The name is unique (``mkstemp``): two writers of the
    same file never share a temporary file. A Ctrl-C during the write is held
    until the file is in place (:func:`sigint_held`).
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with sigint_held():
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + suffix, dir=path.parent)
        os.close(fd)
        try:
            yield tmp
            os.chmod(tmp, default_file_mode())
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


def write_text_atomic(path, text: str) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_path`; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
    return pathlib.Path(path)


def write_json_atomic(path, obj, indent: int = 2) -> pathlib.Path:
    """Write ``obj`` as JSON (plus a final newline) through :func:`atomic_path`; returns the path."""
    return write_text_atomic(path, json.dumps(obj, indent=indent) + "\n")


def save_checkpoint(path, params: Mapping[str, np.ndarray], spec: Mapping,
                    extra: Mapping[str, np.ndarray] | None = None) -> pathlib.Path:
    """Write ``params`` (+ ``extra`` arrays) and the JSON ``spec`` to ``path`` atomically.

    The file is written to a temporary name in the same folder and renamed
    over ``path``, so a crash leaves either the old file or the new one.
    ``spec`` must be JSON-serialisable; ``format`` and ``versions`` are added.
    """
    path = pathlib.Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"checkpoint path must end in .npz, got {path}")
    spec = dict(spec)
    spec.setdefault("format", FORMAT)
    spec.setdefault("versions", _versions())
    try:
        # No sort_keys: key order carries meaning (the order of entity
        # categories fixes the policy's input layout) and JSON keeps it.
        spec_bytes = json.dumps(spec).encode("utf-8")
    except TypeError as err:
        raise ValueError(f"checkpoint spec is not JSON-serialisable: {err}") from None
    arrays = {"__spec__": np.frombuffer(spec_bytes, dtype=np.uint8)}
    arrays.update({f"params/{k}": np.asarray(v) for k, v in params.items()})
    for k, v in (extra or {}).items():
        if k.startswith("params/") or k == "__spec__":
            raise ValueError(f"extra array name {k!r} collides with the reserved names")
        arrays[k] = np.asarray(v)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    return path


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], dict, dict[str, np.ndarray]]:
    """Read a checkpoint: returns ``(params, spec, extra)``.

    Raises ``CheckpointError`` naming the problem for a missing, truncated,
    corrupted or foreign file.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError):
        # (numpy's own message for a text file suggests allow_pickle=True: never for a checkpoint)
        raise CheckpointError(f"{path}: not a readable .npz checkpoint (truncated, corrupted or another "
                              "kind of file)") from None
    if "__spec__" not in arrays:
        raise CheckpointError(f"{path}: no '__spec__' entry, so not a multientity checkpoint")
    try:
        spec = json.loads(arrays.pop("__spec__").tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: its spec is not valid JSON: {err}") from None
    if spec.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format {spec.get('format')!r}, expected {FORMAT!r}")
    params = {k[len("params/"):]: v for k, v in arrays.items() if k.startswith("params/")}
    extra = {k: v for k, v in arrays.items() if not k.startswith("params/")}
    return params, spec, extra


def assign_params(target: Mapping[str, np.ndarray], source: Mapping[str, np.ndarray],
                  where: str = "checkpoint") -> None:
    """Copy ``source`` into the arrays of ``target`` in place, after checking
    that both have the same names and shapes (the message lists what differs)."""
    missing = sorted(set(target) - set(source))
    unexpected = sorted(set(source) - set(target))
    shapes = sorted(f"{k}: {source[k].shape} vs {target[k].shape} expected"
                    for k in set(target) & set(source) if source[k].shape != target[k].shape)
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing {missing[:6]}{' ...' if len(missing) > 6 else ''}")
        if unexpected:
            parts.append(f"unexpected {unexpected[:6]}{' ...' if len(unexpected) > 6 else ''}")
        if shapes:
            parts.append(f"shape mismatch {shapes[:6]}")
        raise CheckpointError(f"{where}: parameters do not match the architecture: " + "; ".join(parts))
    for k, v in source.items():
        if not np.isfinite(v).all():
            raise CheckpointError(f"{where}: parameter {k!r} contains NaN or inf")
        np.copyto(target[k], v, casting="same_kind")


def save_actor_critic(path, ac, spec: Mapping | None = None,
                      extra: Mapping[str, np.ndarray] | None = None) -> pathlib.Path:
    """Save an ``ActorCritic``: its parameters and ``{"architecture": ac.spec(), **spec}``."""
    full = {"architecture": ac.spec(), **dict(spec or {})}
    return save_checkpoint(path, ac.params, full, extra)


def build_actor_critic(arch: Mapping, params: Mapping[str, np.ndarray] | None = None,
                       where: str = "checkpoint") -> ActorCritic:
    """The one network-from-spec builder: ``ActorCritic.from_spec(arch)``, then
    (if given) ``params`` copied in with :func:`assign_params`.

    ``arch`` is an ``ActorCritic.spec()`` (a checkpoint's ``"architecture"``);
    ``params`` maps names to arrays shaped as in ``ac.params``. An
    architecture that cannot be built, or parameters that do not fit it,
    raise ``CheckpointError`` naming ``where`` (usually the file).
    """
    try:
        ac = ActorCritic.from_spec(arch)
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{where}: cannot build its architecture: {err}") from None
    if params is not None:
        assign_params(ac.params, params, where=where)
    return ac


def load_actor_critic(path, expect: Mapping | None = None):
    """Rebuild the ``ActorCritic`` stored in ``path``; returns ``(ac, spec, extra)``.

    ``expect`` (optional) maps spec keys to required values, e.g.
    ``{"task": "navigation"}`` or ``{"architecture": {...}}`` (a dict value
    is compared key by key); a difference raises ``CheckpointError``.
    """
    params, spec, extra = load_checkpoint(path)
    if "architecture" not in spec:
        raise CheckpointError(f"{path}: the spec has no 'architecture', so it is not a policy checkpoint")
    for key, want in (expect or {}).items():
        have = spec.get(key)
        if isinstance(want, Mapping) and isinstance(have, Mapping):
            diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
            if diff:
                raise CheckpointError(f"{path}: {key} mismatch (checkpoint, expected): {diff}")
        elif have != want:
            raise CheckpointError(f"{path}: {key} is {have!r}, expected {want!r}")
    return build_actor_critic(spec["architecture"], params, where=str(path)), spec, extra
