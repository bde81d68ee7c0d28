"""Dataset registry: turns a sequence spec (a folder or a dataset name) into a sequence folder.

Specs understood:

* a path to a sequence folder;
* ``tiny``: the embedded ray-cast room (:mod:`wildbench.data.tiny`), made on first use in the cache.

Other modules add sources through ``SOURCE_MODULES`` (the synthetic world
adds its presets, the manifest adds real videos). The cache folder is
``$WILDBENCH_CACHE`` or ``~/.cache/wildbench``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from wildbench.core.errors import InputError


def cache_dir() -> Path:
    """Where generated sequences are cached."""
    return Path(os.environ.get("WILDBENCH_CACHE", Path.home() / ".cache" / "wildbench")).expanduser()


@dataclass(kw_only=True, frozen=True)
class DatasetSource:
    """A family of named sequences: ``names()`` lists them, ``resolve(name)`` returns a folder (or None)."""

    kind: str
    describe: Callable[[], list[tuple[str, str]]]  # (name, one-line description)
    resolve: Callable[[str], Path | None]


def _tiny_resolve(spec: str) -> Path | None:
    if spec != "tiny":
        return None
    from wildbench.data.tiny import make_tiny_sequence

    folder = cache_dir() / "sequences" / "tiny"
    if not (folder / "sequence.json").is_file():
        make_tiny_sequence(folder, overwrite=True)
    return folder


#: Modules that each define ``dataset_source() -> DatasetSource``; add yours here.
SOURCE_MODULES: tuple[str, ...] = ("wildbench.data.ingest.manifest", "wildbench.data.synth.sources")


def sources() -> list[DatasetSource]:
    """Every dataset source: the embedded one, then those of ``SOURCE_MODULES``."""
    import importlib

    found = [DatasetSource(kind="embedded", resolve=_tiny_resolve,
                           describe=lambda: [("tiny", "24-frame ray-cast room with ground truth (embedded)")])]
    return found + [importlib.import_module(name).dataset_source() for name in SOURCE_MODULES]


def resolve_sequence(spec: str | Path) -> Path:
    """The sequence folder for ``spec`` (a path, or a registered dataset name)."""
    path = Path(spec).expanduser()
    if path.exists():
        return path
    for source in sources():
        folder = source.resolve(str(spec))
        if folder is not None:
            return folder
    raise InputError(path, "no such sequence folder or dataset name (see 'wildbench datasets list')")


def list_datasets() -> list[tuple[str, str, str]]:
    """``(kind, name, description)`` of every known dataset."""
    return [(s.kind, name, text) for s in sources() for name, text in s.describe()]
