"""Readers for datasets with ground truth: each turns a dataset folder into a sequence folder.

``READERS`` maps the ``wildbench datasets import FORMAT`` names to reader functions
``(path, out, config, progress, overwrite) -> Sequence``.
"""

from __future__ import annotations

from typing import Callable

from wildbench.ingest.readers.colmap import read_colmap
from wildbench.ingest.readers.common import ReaderConfig
from wildbench.ingest.readers.euroc import read_euroc
from wildbench.ingest.readers.kitti import read_kitti
from wildbench.ingest.readers.nerfstudio import read_nerfstudio
from wildbench.ingest.readers.sevenscenes import read_7scenes
from wildbench.ingest.readers.tartanair import read_tartanair
from wildbench.ingest.readers.tum import read_tum_rgbd

READERS: dict[str, Callable] = {
    "tum": read_tum_rgbd,
    "euroc": read_euroc,
    "kitti": read_kitti,
    "tartanair": read_tartanair,
    "7scenes": read_7scenes,
    "colmap": read_colmap,
    "nerfstudio": read_nerfstudio,
}

__all__ = ["READERS", "ReaderConfig"]
