"""Readers for datasets with ground truth: each turns a dataset folder into a sequence folder.

``READERS`` maps the ``wildbench datasets import FORMAT`` names to reader functions
``(path, out, config, progress, overwrite) -> Sequence``.
"""

from __future__ import annotations

from typing import Callable

from wildbench.data.ingest.readers.colmap import read_colmap
from wildbench.data.ingest.readers.common import ReaderConfig
from wildbench.data.ingest.readers.euroc import read_euroc
from wildbench.data.ingest.readers.kitti import read_kitti
from wildbench.data.ingest.readers.nerfstudio import read_nerfstudio
from wildbench.data.ingest.readers.sevenscenes import read_7scenes
from wildbench.data.ingest.readers.tartanair import read_tartanair
from wildbench.data.ingest.readers.tum import read_tum_rgbd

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
