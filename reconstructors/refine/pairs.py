"""Image pairs for the post-refinement's matching, chosen from the SLAM poses: covisibility, not a blind window.

A frame's view is sampled by a ``grid`` x ``grid`` set of pixels back-projected to the frame's scene depth
(the SLAM's median patch depth there).  Two frames ``gap`` apart overlap by the share of each one's samples
that the other sees (in front of it, inside its image), the smaller of the two.  Each frame is paired with
the later frames at the gaps ``1 .. near`` and then at gaps growing by ``growth`` up to ``window``, those
that overlap by at least ``min_overlap``; the next frame is always paired so that every frame keeps a
track through its neighbour.  A slow or turning-in-place camera thus reaches far for baseline where the
views still overlap, and a fast one stops where they no longer do, instead of matching ``2 x overlap``
neighbours whatever the motion.
"""

from __future__ import annotations

import numpy as np


def pair_gaps(near: int, growth: float, window: int) -> np.ndarray:
    """Frame gaps tried from every frame: ``1 .. near``, then growing geometrically by ``growth`` to ``window``."""
    gaps = list(range(1, min(near, window) + 1))
    g = float(max(near, 1))
    while True:
        g *= growth
        k = int(round(g))
        if k > window:
            break
        if k > gaps[-1]:
            gaps.append(k)
    return np.asarray(gaps, dtype=np.int64)


def view_samples(R: np.ndarray, t: np.ndarray, K: np.ndarray, width: int, height: int, depth: np.ndarray,
                 grid: int) -> np.ndarray:
    """World points (N, grid*grid, 3): a pixel grid (10 % inset) of each camera back-projected to its depth."""
    u = np.linspace(0.1 * width, 0.9 * width, grid)
    v = np.linspace(0.1 * height, 0.9 * height, grid)
    uu, vv = np.meshgrid(u, v)
    rays = np.linalg.solve(K, np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)]))  # (3, G)
    cam = depth[:, None, None] * rays.T[None]  # (N, G, 3) in each camera
    return np.einsum("nji,ngj->ngi", R, cam - t[:, None, :])  # R^T (X_cam - t)


def seen_share(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Share of each row of ``points`` (M, G, 3) that camera m (``R[m]``, ``t[m]``) sees in its image: (M,)."""
    cam = np.einsum("mij,mgj->mgi", R, points) + t[:, None, :]
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.einsum("ij,mgj->mgi", K, cam)
        x, y = px[..., 0] / z, px[..., 1] / z
    inside = (z > 0) & (x >= 0) & (x < width) & (y >= 0) & (y < height)
    return inside.mean(axis=1)


def covisible_pairs(R: np.ndarray, t: np.ndarray, K: np.ndarray, width: int, height: int, depth: np.ndarray, *,
                    near: int, growth: float, window: int, min_overlap: float,
                    grid: int = 5) -> tuple[set[tuple[int, int]], dict[str, int]]:
    """Pairs ``(i, j)``, ``i < j``, of the N frames in frame order (world-to-camera ``R``, ``t``; ``depth`` (N,)
    their scene depths) chosen as the module docs say, and how many gaps were tried and kept."""
    n = len(R)
    samples = view_samples(R, t, K, width, height, depth, grid)
    pairs: set[tuple[int, int]] = set()
    tried = 0
    for gap in pair_gaps(near, growth, window):
        if gap >= n:
            break
        i = np.arange(n - gap)
        j = i + gap
        overlap = np.minimum(seen_share(samples[i], R[j], t[j], K, width, height),
                             seen_share(samples[j], R[i], t[i], K, width, height))
        keep = overlap >= min_overlap if gap > 1 else np.ones(len(i), dtype=bool)
        tried += len(i)
        pairs.update(zip(i[keep].tolist(), j[keep].tolist()))
    return pairs, {"tried": tried, "kept": len(pairs)}


def keyframe_neighbour_pairs(is_key: np.ndarray, n: int) -> set[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, of positions in a frame-ordered list (``is_key``: which are keyframes): each
    position that is not a keyframe with its ``n`` nearest keyframes, taken alternately before and after it
    (the nearest before first), from one side only where the other has none left."""
    is_key = np.asarray(is_key, dtype=bool)
    keys = np.flatnonzero(is_key)
    others = np.flatnonzero(~is_key)
    if len(keys) == 0 or len(others) == 0 or n < 1:
        return set()
    after = np.searchsorted(keys, others)  # first keyframe after each other frame
    k = np.arange(n)
    # candidates in order of preference: before 0, after 0, before 1, after 1, ...
    slots = np.empty((len(others), 2 * n), dtype=np.int64)
    slots[:, 0::2] = after[:, None] - 1 - k[None, :]
    slots[:, 1::2] = after[:, None] + k[None, :]
    valid = (slots >= 0) & (slots < len(keys))
    order = np.argsort(~valid, axis=1, kind="stable")  # valid candidates first, preference kept
    chosen = np.take_along_axis(slots, order, axis=1)[:, :n]
    usable = np.take_along_axis(valid, order, axis=1)[:, :n]
    rows = np.repeat(others[:, None], n, axis=1)[usable]
    partners = keys[chosen[usable]]
    return set(zip(np.minimum(rows, partners).tolist(), np.maximum(rows, partners).tolist()))
