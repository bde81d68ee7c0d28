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


def read_largest_features(database: Path, image_ids: list[int], count: int) -> list[np.ndarray]:
    """Per image, the descriptors (float32 (M, 128), L2-normalised, M <= ``count``) of its ``count``
    largest-scale SIFT keypoints, from the database, in ``image_ids`` order (scale ties keep COLMAP's order)."""
    import pycolmap

    out = []
    with pycolmap.Database.open(database) as db:
        for image_id in image_ids:
            if not db.exists_descriptors(image_id) or not db.exists_keypoints(image_id):
                out.append(np.zeros((0, 128), np.float32))
                continue
            keypoints = np.asarray(db.read_keypoints(image_id), dtype=np.float64)
            if len(keypoints) == 0:  # e.g. a frame its mask leaves unusable
                out.append(np.zeros((0, 128), np.float32))
                continue
            d = db.read_descriptors(image_id)
            data = np.asarray(getattr(d, "data", d), dtype=np.float32).reshape(len(keypoints), -1)
            if keypoints.shape[1] >= 6:  # affine shape a11 a12 a21 a22: the scale is sqrt |det|
                scale = np.sqrt(np.abs(keypoints[:, 2] * keypoints[:, 5] - keypoints[:, 3] * keypoints[:, 4]))
            else:  # x, y, scale, orientation
                scale = keypoints[:, 2]
            top = np.argsort(-scale, kind="stable")[:count]
            chosen = data[top]
            out.append(chosen / np.maximum(np.linalg.norm(chosen, axis=1, keepdims=True), 1e-12))
    return out


def _nearest_passing(sim: np.ndarray, max_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """For similarities (q, k, m) of q unit descriptors to the m of each of k images: each query's nearest
    descriptor in each image (q, k), and whether it passes Lowe's ratio test there (q, k).  ``sim`` is overwritten."""
    best = np.argmax(sim, axis=2)
    first = np.take_along_axis(sim, best[:, :, None], axis=2)[:, :, 0]
    np.put_along_axis(sim, best[:, :, None], -2.0, axis=2)
    second = sim.max(axis=2)
    d1, d2 = (np.sqrt(np.maximum(2.0 - 2.0 * s, 0.0)) for s in (first, second))
    return best, d1 < max_ratio * d2


def screen_matches(features: list[np.ndarray], max_ratio: float = 0.8) -> np.ndarray:
    """Mutual nearest-neighbour matches passing Lowe's ratio test between every two images' (few, unit)
    descriptors, the smaller of the two directions' counts: a symmetric (n, n) count matrix, zero on the
    diagonal (a cheap overlap test of all pairs)."""
    n = len(features)
    m = max((len(f) for f in features), default=0)
    counts = np.zeros((n, n))
    if n < 2 or m < 2:
        return counts
    padded = np.zeros((n, m, 128), np.float32)
    valid = np.zeros((n, m), bool)
    for k, f in enumerate(features):
        padded[k, :len(f)], valid[k, :len(f)] = f, True
    padding = ~valid.all()
    for a in range(n - 1):  # one image against the later ones, (m, k, m) similarities: every pair once
        later = padded[a + 1:]
        k = len(later)
        sim = (padded[a] @ later.reshape(k * m, 128).T).reshape(m, k, m)
        if padding:
            sim[~valid[a]] = -2.0
            sim[:, ~valid[a + 1:]] = -2.0
        in_b, ok_ab = _nearest_passing(sim.copy(), max_ratio)                      # a's features -> each b
        in_a, ok_ba = _nearest_passing(sim.transpose(2, 1, 0).copy(), max_ratio)  # each b's features -> a
        images = np.arange(k)[None, :]
        mutual_ab = in_a[in_b, images] == np.arange(m)[:, None]
        mutual_ba = in_b[in_a, images] == np.arange(m)[:, None]
        from_a = (ok_ab & mutual_ab & valid[a][:, None]).sum(axis=0)
        from_b = (ok_ba & mutual_ba & valid[a + 1:].T).sum(axis=0)
        counts[a, a + 1:] = np.minimum(from_a, from_b)
    return counts + counts.T


def screened_pairs(counts: np.ndarray, min_matches: float, partners: int) -> set[tuple[int, int]]:
    """Pairs (``i < j``) to match from a screen's counts: each image with its ``partners`` best-screened
    images among those with at least ``min_matches`` screen matches (ties to the nearer index), and always with
    the next image, so the images stay one chain."""
    n = len(counts)
    pairs = {(i, i + 1) for i in range(n - 1)}
    order = np.argsort(-counts, axis=1, kind="stable")
    for i in range(n):
        chosen = [int(j) for j in order[i] if j != i and counts[i, j] >= min_matches][:partners]
        pairs.update((min(i, j), max(i, j)) for j in chosen)
    return pairs
