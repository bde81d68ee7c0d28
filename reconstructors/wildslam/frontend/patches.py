"""Patch selection and appearance sampling (vectorised)."""

from __future__ import annotations

import cv2
import numpy as np


def select_patches(image: np.ndarray, n: int, *, border: int, min_distance: float, min_texture: float,
                   keep: np.ndarray | None = None, grid: tuple[int, int] | None = None) -> np.ndarray:
    """Up to ``n`` patch centres (K, 2) on corners of ``image`` (grey uint8).

    Corners are maxima of the minimum-eigenvalue (Shi-Tomasi) response, at
    least ``min_distance`` apart, ``border`` pixels from the image edge, whose
    RMS grey-level gradient along the weakest direction (5x5 window) is at
    least ``min_texture`` grey levels per pixel (black or flat frames yield none).  Pixels where ``keep`` is False,
    and pixels within ``border`` of one, never receive a patch.

    ``grid = (columns, rows)`` spreads them: each cell first gets its strongest ``ceil(n / cells)`` corners,
    the rest of the budget goes to the strongest remaining ones (without it, the strongest ``n`` corners
    anywhere, which crowd on high-contrast structure such as far facades)."""
    h, w = image.shape
    allowed = np.zeros((h, w), np.uint8)
    allowed[border:h - border, border:w - border] = 255
    if keep is not None:
        k = cv2.erode(keep.astype(np.uint8), np.ones((2 * border + 1, 2 * border + 1), np.uint8))
        allowed &= (k > 0).astype(np.uint8) * 255
    if n <= 0 or not allowed.any():
        return np.zeros((0, 2))
    pool = n if grid is None else 8 * n
    pts = cv2.goodFeaturesToTrack(image, maxCorners=pool, qualityLevel=1e-3, minDistance=float(min_distance),
                                  mask=allowed, blockSize=5, useHarrisDetector=False)
    if pts is None:
        return np.zeros((0, 2))
    pts = pts.reshape(-1, 2).astype(np.float64)  # strongest first
    eig = cv2.cornerMinEigenVal(image, blockSize=5, ksize=3)
    # OpenCV scales 3x3 Sobel output by 1/(4*5*255) and sums its square over the 5x5 block; a ramp of
    # slope g gives a Sobel response of 8 g, so the weakest-direction RMS gradient is:
    lam = eig[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)]
    strength = np.sqrt(np.maximum(lam, 0.0) * (4 * 5 * 255.0) ** 2 / (25.0 * 64.0))
    pts = pts[strength >= min_texture]
    if grid is None or len(pts) <= n:
        return pts[:n]
    cols, rows = grid
    cell = (np.minimum(pts[:, 1] * rows // h, rows - 1) * cols + np.minimum(pts[:, 0] * cols // w, cols - 1)).astype(int)
    # rank of each corner within its cell (pts are sorted strongest first, the sort is stable)
    order = np.argsort(cell, kind="stable")
    first = np.searchsorted(cell[order], cell[order], side="left")
    rank = np.empty(len(pts), dtype=int)
    rank[order] = np.arange(len(pts)) - first
    quota = -(-n // (cols * rows))
    chosen = rank < quota
    if chosen.sum() > n:  # more cells filled than the budget allows: the strongest of the quota picks
        chosen[np.flatnonzero(chosen)[n:]] = False
    rest = np.flatnonzero(~chosen)[: n - int(chosen.sum())]
    chosen[rest] = True
    return pts[chosen]


def sample_patches(image: np.ndarray, centres: np.ndarray, size: int) -> np.ndarray:
    """Bilinear ``size x size`` snippets (K, size, size) float32 around ``centres`` (one remap call)."""
    if len(centres) == 0:
        return np.zeros((0, size, size), np.float32)
    o = np.arange(size, dtype=np.float32) - (size - 1) / 2.0
    gx, gy = np.meshgrid(o, o)
    mx = (centres[:, 0, None, None] + gx[None]).astype(np.float32).reshape(-1, size)
    my = (centres[:, 1, None, None] + gy[None]).astype(np.float32).reshape(-1, size)
    out = cv2.remap(image.astype(np.float32), mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(len(centres), size, size)


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation of snippet pairs (K, s, s) -> (K,) in [-1, 1]."""
    a = a.reshape(len(a), -1).astype(np.float64)
    b = b.reshape(len(b), -1).astype(np.float64)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    den = np.sqrt(np.sum(a * a, axis=1) * np.sum(b * b, axis=1))
    return np.where(den > 1e-9, np.sum(a * b, axis=1) / np.maximum(den, 1e-9), 0.0)
