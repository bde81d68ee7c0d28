"""Depth maps from any external predictor into a folder that ``depth=file`` reads.

:func:`import_depth` (CLI: ``wildbench models import-depth SEQUENCE SOURCE``) reads one file per frame
from ``SOURCE`` and writes ``<stem>.npy`` (float32 z-depth in metres, NaN = unknown, at the sequence's
size) into the sequence's ``depth/`` (or ``out``), with a :data:`~.depth.DEPTH_SOURCE_FILE` saying where
they came from; a run then reads them with ``--set depth=file`` (``depth_folder=<out>`` for another
folder), and records its input as ``learned-depth`` (``kind=learned``, the default) rather than
``rgbd``.  ``depth=oracle`` refuses a ``depth/`` filled this way: it is not ground truth.

Source files, found per frame by ``pattern`` (``{stem}``, ``{index}``, ``{name}`` as in ``depth=file``;
by default the first of ``{stem}.<ext>``, ``{name}.<ext>``, ``{index:06d}.<ext>``, ``{index:05d}.<ext>``,
``{index:04d}.<ext>``, ``{index}.<ext>`` that exists, for the extensions :data:`EXTENSIONS`):

- ``.npy``: a 2-D array (a leading or trailing axis of length 1 is dropped); ``.npz``: its ``depth`` array,
  else its only array;
- ``.png`` / ``.tif`` / ``.tiff`` / ``.pfm``: one channel, read unchanged (16-bit PNGs: 0 and 65535 = unknown).

Each value ``v`` becomes ``scale * v`` metres, or ``scale / v`` with ``inverse`` (a disparity); values that
are not finite or not positive become unknown.  A map of another size is resized (``resize``: ``nearest``,
the default, which makes no depth between a near and a far surface, or ``linear``) when its aspect ratio
is within 2 % of the frame's, and refused otherwise.  A frame without a file is an error unless
``allow_missing`` (it then gets an all-unknown map, which a run skips).

An existing folder is replaced only when ``overwrite`` and when it was written by this importer: a
``depth/`` holding ground truth or a sensor's depth is never touched (write elsewhere with ``out``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np

from reconstructors.priors.depth import DEPTH_SOURCE_FILE, depth_folder_source
from wildbench.core.errors import InputError
from wildbench.core.sequence import Sequence

EXTENSIONS = (".npy", ".npz", ".png", ".tif", ".tiff", ".pfm")
DEFAULT_PATTERNS = ("{stem}", "{name}", "{index:06d}", "{index:05d}", "{index:04d}", "{index}")
MAX_ASPECT_CHANGE = 0.02


def find_source_file(source: Path, sequence: Sequence, index: int, pattern: str | None) -> Path | None:
    """The file of frame ``index`` in ``source`` (module doc), or None."""
    frame = sequence.frames[index]
    names = {"stem": frame.stem, "index": index, "name": Path(frame.image).name}
    if pattern:
        path = source / pattern.format(**names)
        return path if path.is_file() else None
    for base in DEFAULT_PATTERNS:
        for ext in EXTENSIONS:
            path = source / (base.format(**names) + ext)
            if path.is_file():
                return path
    return None


def read_depth_file(path: Path) -> np.ndarray:
    """A 2-D float32 array of the raw values of one predictor file (NaN where a 16-bit PNG says unknown)."""
    import cv2

    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                keys = list(data.keys())
                if "depth" not in keys and len(keys) != 1:
                    raise InputError(path, f"holds arrays {keys}: expected one, or one named depth")
                raw = data["depth" if "depth" in keys else keys[0]]
        else:
            raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if raw is None:
                raise InputError(path, "unreadable depth image")
            if raw.dtype == np.uint16:
                raw = np.where((raw == 0) | (raw == 65535), np.nan, raw.astype(np.float32))
    except (OSError, ValueError) as exc:
        raise InputError(path, f"unreadable depth file ({exc})") from None
    raw = np.asarray(raw)
    if raw.ndim == 3 and 1 in (raw.shape[0], raw.shape[-1]):
        raw = raw.reshape(raw.shape[1:] if raw.shape[0] == 1 else raw.shape[:-1])
    if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.number):
        raise InputError(path, f"expected one channel of depth values, got an array of shape {raw.shape} "
                               f"and type {raw.dtype}")
    return raw.astype(np.float32)


def to_metres(raw: np.ndarray, scale: float, inverse: bool) -> np.ndarray:
    """``scale * raw`` (or ``scale / raw``), non-finite and non-positive values NaN."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.float32(scale) / raw if inverse else raw * np.float32(scale)
    d = d.astype(np.float32)
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return d


def fit_size(depth: np.ndarray, width: int, height: int, resize: str, path: Path) -> np.ndarray:
    """``depth`` at (height, width): unchanged, or resized when its aspect ratio is the frame's (2 %)."""
    import cv2

    h, w = depth.shape
    if (h, w) == (height, width):
        return depth
    if abs((w / h) / (width / height) - 1) > MAX_ASPECT_CHANGE:
        raise InputError(path, f"depth is {w}x{h}, the frames {width}x{height}: another aspect ratio "
                               "(crop or pad the predictions to the frames first)")
    if resize == "linear":
        valid = np.isfinite(depth)
        num = cv2.resize(np.where(valid, depth, 0).astype(np.float32), (width, height),
                         interpolation=cv2.INTER_LINEAR)
        den = cv2.resize(valid.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(den > 0.999, num / den, np.nan)  # no value blended with an unknown one
        return out.astype(np.float32)
    return cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST)


def import_depth(sequence: Sequence, source: str | Path, *, out: str | Path | None = None,
                 pattern: str | None = None, scale: float = 1.0, inverse: bool = False,
                 kind: Literal["learned", "sensor"] = "learned", predictor: str = "",
                 resize: Literal["nearest", "linear"] = "nearest", allow_missing: bool = False,
                 overwrite: bool = False) -> dict[str, Any]:
    """Write every frame's depth from ``source`` into ``out`` (default the sequence's ``depth/``); returns
    the :data:`DEPTH_SOURCE_FILE` record written (module doc).  Checks everything before writing: on an
    error no file is left changed."""
    source = Path(source)
    if not source.is_dir():
        raise InputError(source, "no such folder of depth files")
    if not (scale > 0 and np.isfinite(scale)):
        raise InputError(None, f"scale {scale}: expected a positive number")
    if resize not in ("nearest", "linear") or kind not in ("learned", "sensor"):
        raise InputError(None, f"resize={resize!r} / kind={kind!r}: expected nearest|linear and learned|sensor")
    target = Path(out) if out is not None else sequence.root / "depth"
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        if depth_folder_source(target) is None:
            raise InputError(target, "holds depth that import-depth did not write (ground truth or a sensor's); "
                                     "it is never replaced: write elsewhere with --out and run with "
                                     "depth=file depth_folder=<that folder>")
        if not overwrite:
            raise InputError(target, "holds imported depth already; --overwrite to replace it")
    files, missing = [], []
    for i in range(len(sequence)):
        path = find_source_file(source, sequence, i, pattern)
        files.append(path)
        if path is None:
            missing.append(i)
    if missing and not allow_missing:
        first = sequence.frames[missing[0]]
        raise InputError(source, f"no depth file for {len(missing)} of {len(sequence)} frames (the first: frame "
                                 f"{missing[0]}, {first.stem}; pattern {pattern or 'auto'}); --allow-missing "
                                 "leaves them without depth")
    if len(missing) == len(sequence):
        raise InputError(source, "no depth file for any frame")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        sizes = set()
        for i, path in enumerate(files):
            if path is None:
                depth = np.full((sequence.height, sequence.width), np.nan, np.float32)
            else:
                raw = read_depth_file(path)
                sizes.add(raw.shape[::-1])
                depth = fit_size(to_metres(raw, scale, inverse), sequence.width, sequence.height, resize, path)
            np.save(staging / f"{sequence.frames[i].stem}.npy", depth)
        record = {"written_by": "wildbench models import-depth", "kind": kind, "predictor": predictor,
                  "source": str(source.resolve()), "pattern": pattern or "auto", "scale": scale,
                  "inverse": inverse, "resize": resize, "frames": len(sequence) - len(missing),
                  "missing": missing, "source_sizes": sorted(f"{w}x{h}" for w, h in sizes),
                  "size": f"{sequence.width}x{sequence.height}", "written_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        (staging / DEPTH_SOURCE_FILE).write_text(json.dumps(record, indent=2) + "\n")
        if target.exists():
            old = target.with_name(f".{target.name}.old.{os.getpid()}")
            os.replace(target, old)
            os.replace(staging, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return record
