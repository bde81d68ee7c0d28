"""Nearest-neighbour search over global descriptors."""

from __future__ import annotations

import numpy as np


def similarity_matrix(descriptors: np.ndarray) -> np.ndarray:
    """Cosine similarities ``(n, n)`` of row-wise global descriptors (rows need not be normalised)."""
    g = np.asarray(descriptors, dtype=np.float32)
    g = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    return g @ g.T


def top_k_pairs(descriptors: np.ndarray, k: int, *, exclude_within: int = 0,
                min_similarity: float | None = None) -> list[tuple[int, int, float]]:
    """Loop candidates: for each image its ``k`` most similar images at least ``exclude_within + 1``
    positions away in the sequence (temporal neighbours are matched anyway).

    Returns unique ``(i, j, similarity)`` with ``i < j``, sorted by ``(i, j)``.
    Images without features (zero descriptors) get no pairs.
    """
    g = np.asarray(descriptors, dtype=np.float32)
    n = len(g)
    if n < 2 or k <= 0:
        return []
    sim = similarity_matrix(g)
    idx = np.arange(n)
    invalid = np.abs(idx[:, None] - idx[None, :]) <= exclude_within
    empty = np.linalg.norm(g, axis=1) == 0
    invalid |= empty[:, None] | empty[None, :]
    if min_similarity is not None:
        invalid |= sim < min_similarity
    sim = np.where(invalid, -np.inf, sim)
    kk = min(k, n - 1)
    # argsort with a stable tie-break on the index so results do not depend on the sort algorithm
    order = np.lexsort((np.broadcast_to(idx, (n, n)), -sim), axis=1)[:, :kk]
    rows = np.repeat(idx, kk)
    cols = order.reshape(-1)
    keep = np.isfinite(sim[rows, cols])
    rows, cols = rows[keep], cols[keep]
    a, b = np.minimum(rows, cols), np.maximum(rows, cols)
    pairs = np.unique(np.stack([a, b], axis=1), axis=0) if len(a) else np.zeros((0, 2), np.int64)
    return [(int(i), int(j), float(sim[i, j])) for i, j in pairs]
