"""Atomic file and folder writes: a crash never leaves a half-written result."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


def current_umask() -> int:
    """The process's umask, read without changing it where ``/proc`` says it (Linux), else set and restored."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split(":", 1)[1].strip(), 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    The file gets the mode a plain ``open(path, "w")`` would give it (0666 less the umask), not the
    owner-only mode of a temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(path: Path, flag: str = "--out", replace: bool = False) -> None:
    """Raise :class:`InputError` unless the folder ``path`` can be created or written (nothing is left behind).

    The folder that receives the new files (``path`` itself when it exists, or with ``replace`` its
    parent, where a replacement is staged; else the nearest existing ancestor) must accept a new
    file: this catches a path under a regular file and a read-only or immutable folder, also for root.
    """
    from wildbench.core.errors import InputError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(path, f"{flag} exists and is not a folder")
    if replace and path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        raise InputError(path, f"{flag} cannot be replaced: the folder is read-only or immutable")
    target = path if path.is_dir() and not replace else path.parent
    while not target.exists() and target != target.parent:
        target = target.parent
    if not target.is_dir():
        raise InputError(path, f"{flag} cannot be created: {target} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".wildbench-probe-", dir=target)
    except OSError as exc:
        raise InputError(path, f"{flag} cannot be written: {target} does not accept new files "
                               f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, paths and dataclass-like values for JSON."""
    import dataclasses

    import numpy as np

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def atomic_write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")


@contextmanager
def staged_directory(final: Path, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary sibling folder that replaces ``final`` on success.

    On an exception the staging folder is removed and ``final`` is left as it
    was.  The swap is a rename, so readers see either the old folder or the
    complete new one.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    stage = final.parent / f".{final.name}.staging-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        if final.exists():
            if not overwrite:
                raise FileExistsError(f"{final} already exists")
            trash = final.parent / f".{final.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(final, trash)
            try:
                os.replace(stage, final)
            except BaseException:
                os.replace(trash, final)
                raise
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(stage, final)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
