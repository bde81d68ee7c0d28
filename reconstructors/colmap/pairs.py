"""Which image pairs are matched: COLMAP's sequential window, and loop candidates by image retrieval."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reconstructors.retrieval import make_descriptor, top_k_pairs

if TYPE_CHECKING:
    from reconstructors.colmap.common import SfmConfig


def sequential_pairs(n: int, overlap: int, quadratic: bool = False) -> set[tuple[int, int]]:
    """COLMAP's sequential pairs over ``n`` frames (``i < j``)."""
    pairs: set[tuple[int, int]] = set()
    for i in range(n):
        for d in range(1, overlap + 1):
            if i + d < n:
                pairs.add((i, i + d))
        if quadratic:
            for k in range(overlap):
                j = i + 2 ** k
                if j >= n:
                    break
                pairs.add((i, j))
    return pairs


def read_descriptors(database: Path, image_ids: list[int]) -> list[np.ndarray]:
    """Per-image SIFT descriptors (float32 (N, 128)) from the database, in ``image_ids`` order."""
    import pycolmap

    out = []
    with pycolmap.Database.open(database) as db:
        for image_id in image_ids:
            if not db.exists_descriptors(image_id):
                out.append(np.zeros((0, 128), np.float32))
                continue
            d = db.read_descriptors(image_id)
            data = np.asarray(getattr(d, "data", d), dtype=np.float32)  # uint8 RootSIFT, scaled
            out.append(data.reshape(len(data), -1))
    return out


def loop_candidate_pairs(database: Path, image_ids: list[int], cfg: SfmConfig, seed: int,
                         exclude_within: int) -> tuple[list[tuple[int, int, float]], dict[str, Any]]:
    """Retrieval loop candidates (indices into ``image_ids``) and what the retrieval did."""
    t0 = time.perf_counter()
    descriptors = read_descriptors(database, image_ids)
    # COLMAP stores descriptors L1_ROOT-normalised (RootSIFT), so an L2 normalisation suffices
    descriptor = make_descriptor(cfg.retrieval, cfg.vocabulary_size, input_norm="l2")
    if sum(len(d) for d in descriptors) < cfg.vocabulary_size:
        return [], {"descriptor": descriptor.info(), "skipped": "too few local descriptors for a vocabulary"}
    descriptor.fit(descriptors, seed=seed)
    global_descriptors = descriptor.describe_all(descriptors)
    pairs = top_k_pairs(global_descriptors, cfg.loop_candidates, exclude_within=exclude_within)
    return pairs, {"descriptor": descriptor.info(), "k": cfg.loop_candidates, "exclude_within": exclude_within,
                   "seconds": time.perf_counter() - t0}
