"""A cache of the learned priors' predictions per sequence and frame, shared by runs and seeds.

A learned depth or mask model gives the same output for the same frame every time, so its predictions are
computed once and read back by every later run of any seed (config key ``prior_cache``: ``on``, the
default; ``off``; or a folder).  Layout::

    <root>/<sequence name>/<kind>-<key>/key.json
    <root>/<sequence name>/<kind>-<key>/<frame stem>.<image hash>.npz

- ``root``: ``prior_cache=<folder>``, or by default ``<wildbench cache>/priors`` (the wildbench cache is
  ``$WILDBENCH_CACHE`` or ``~/.cache/wildbench``), never inside the sequence folder, which stays as it was
  recorded or rendered.
- ``key``: the first 16 hex digits of the SHA-256 of everything that changes the stored output, written
  out in ``key.json``: the model (hub id, commit and the SHA-256 of its files, so a re-saved folder is a
  new model), the input size, the image processor used, the device, and what is stored.
- ``image hash``: the first 16 hex digits of the SHA-256 of the frame's image file, so a frame whose image
  changed is computed again.

What is stored is the model's output before any cheap post-processing that settings change: the depth
model's prediction at its own resolution (the upsampling to the frame, the relative/metric handling and
the outlier clipping come after), the segmentation model's class per pixel (the masked classes and the
dilation come after).  Files are ``.npz`` (a zip with a CRC-32 per member), written to a temporary name
and renamed, so a reader never sees half a file; one that does not load, fails its CRC or has the wrong
shape or type is computed again and replaced, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from wildbench.core.sequence import Sequence


def default_root() -> Path:
    """``<wildbench cache>/priors``: ``$WILDBENCH_CACHE`` or ``~/.cache/wildbench``, read now."""
    return Path(os.environ.get("WILDBENCH_CACHE", Path.home() / ".cache" / "wildbench")).expanduser() / "priors"


def cache_key(fields: dict[str, Any]) -> str:
    """SHA-256 (hex) of ``fields`` as sorted JSON."""
    return hashlib.sha256(json.dumps(fields, sort_keys=True, default=str).encode()).hexdigest()


class PredictionCache:
    """Per-frame predictions of one model configuration on one sequence (module doc).

    ``stats`` (``hits``, ``computed``, ``corrupt``: files found unreadable and computed again) is updated
    in place as frames are asked for; the priors' record holds the same dict, so ``result.json`` has the
    counts of the whole run.
    """

    def __init__(self, root: str | Path, sequence: Sequence, kind: str, fields: dict[str, Any], *,
                 compress: bool = False):
        self.sequence = sequence
        self.fields = {"kind": kind, **fields}
        self.key = cache_key(self.fields)
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", sequence.name) or "sequence"
        self.folder = Path(root).expanduser() / name / f"{kind}-{self.key[:16]}"
        self.compress = compress
        self._image_hash: dict[int, str] = {}
        self.stats: dict[str, Any] = {"folder": str(self.folder), "key": self.key, "hits": 0, "computed": 0,
                                      "corrupt": 0}

    def image_hash(self, index: int) -> str:
        if index not in self._image_hash:
            digest = hashlib.sha256(self.sequence.image_path(index).read_bytes()).hexdigest()
            self._image_hash[index] = digest[:16]
        return self._image_hash[index]

    def path(self, index: int) -> Path:
        """The cache file of frame ``index``."""
        return self.folder / f"{self.sequence.frames[index].stem}.{self.image_hash(index)}.npz"

    def load(self, index: int, check: Callable[[np.ndarray], bool] | None = None) -> np.ndarray | None:
        """The stored prediction of frame ``index``, or None when there is none or it cannot be trusted."""
        path = self.path(index)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                array = np.asarray(data["prediction"])
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile):
            self.stats["corrupt"] += 1
            return None
        if check is not None and not check(array):
            self.stats["corrupt"] += 1
            return None
        return array

    def store(self, index: int, array: np.ndarray) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        key_file = self.folder / "key.json"
        if not key_file.is_file():
            _atomic_write(key_file, lambda f: f.write((json.dumps(self.fields, indent=2, sort_keys=True,
                                                                  default=str) + "\n").encode()))
        save = np.savez_compressed if self.compress else np.savez
        _atomic_write(self.path(index), lambda f: save(f, prediction=array))

    def get(self, index: int, compute: Callable[[], np.ndarray],
            check: Callable[[np.ndarray], bool] | None = None) -> np.ndarray:
        """Frame ``index``'s stored prediction, else ``compute()`` stored and returned."""
        cached = self.load(index, check)
        if cached is not None:
            self.stats["hits"] += 1
            return cached
        array = np.asarray(compute())
        self.store(index, array)
        self.stats["computed"] += 1
        return array


def _atomic_write(path: Path, write: Callable[[Any], None]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def make_cache(setting: str, sequence: Sequence, kind: str, fields: dict[str, Any],
               **kw: Any) -> PredictionCache | None:
    """The cache a ``prior_cache=`` value asks for: ``on`` (:func:`default_root`), ``off`` (None) or a folder."""
    value = (setting or "on").strip()
    if value == "off":
        return None
    return PredictionCache(default_root() if value == "on" else Path(value), sequence, kind, fields, **kw)
