"""Umeyama alignment of point sets (camera centres), exactly as evo's ``-a`` (SE(3)) and ``-as`` (Sim(3)).

Given points ``x`` and reference points ``y`` (both (N, 3)), Umeyama (PAMI 1991) finds ``s, R, t``
minimising ``sum ||y_i - (s R x_i + t)||^2``; with ``with_scale=False`` the scale is fixed to 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class AlignmentError(ValueError):
    """The point sets cannot be aligned (too few or degenerate points)."""


@dataclass(kw_only=True, frozen=True)
class Similarity:
    """``x -> s R x + t`` acting on world points (camera centres)."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    s: float = 1.0

    def apply_points(self, x: np.ndarray) -> np.ndarray:
        """Transform (N, 3) points."""
        return self.s * np.einsum("ij,nj->ni", self.R, np.asarray(x, dtype=np.float64)) + self.t

    def apply_c2w(self, R_c2w: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Transform camera-to-world poses: rotations ``R @ R_c2w``, centres ``s R C + t``."""
        return np.einsum("ij,njk->nik", self.R, np.asarray(R_c2w, dtype=np.float64)), self.apply_points(C)

    def inverse(self) -> "Similarity":
        """``y -> R^T (y - t) / s``: the transform undoing this one."""
        R_inv = np.asarray(self.R, dtype=np.float64).T
        return Similarity(R=R_inv, t=-(R_inv @ np.asarray(self.t, dtype=np.float64)) / self.s, s=1.0 / self.s)

    def matrix(self) -> np.ndarray:
        """The 4x4 Sim(3) matrix ``[[s R, t], [0, 1]]`` (evo's ``alignment_transformation_sim3``)."""
        T = np.eye(4)
        T[:3, :3] = self.s * self.R
        T[:3, 3] = self.t
        return T


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool = False) -> Similarity:
    """Least-squares similarity mapping points ``x`` (N, 3) onto ``y`` (N, 3).

    Numerically the same as ``evo.core.geometry.umeyama_alignment`` (same
    covariance, SVD, reflection fix and degeneracy rule), vectorised.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2:
        raise AlignmentError(f"point sets must have the same (N, 3) shape, got {x.shape} and {y.shape}")
    n, m = x.shape
    if n < 2:
        raise AlignmentError(f"alignment needs at least 2 poses, got {n}")
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mean_x, y - mean_y
    sigma_x = float(np.einsum("ni,ni->", xc, xc)) / n  # ||xc||_F^2 without a (thread-contended) BLAS dot
    cov = np.einsum("ni,nj->ij", yc, xc) / n
    u, d, v = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < m - 1:
        raise AlignmentError(_degeneracy(xc, yc, with_scale))
    S = np.eye(m)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        S[m - 1, m - 1] = -1.0
    R = u @ S @ v
    s = float(np.trace(np.diag(d) @ S) / sigma_x) if with_scale else 1.0
    t = mean_y - s * (R @ mean_x)
    return Similarity(R=R, t=t, s=s)


def _rank(centred: np.ndarray) -> int:
    singular = np.linalg.svd(centred, compute_uv=False)
    return int(np.count_nonzero(singular > max(1e-12, 1e-9 * float(np.abs(centred).max(initial=0.0)))))


def _distinct(points: np.ndarray) -> int:
    scale = max(1.0, float(np.abs(points).max(initial=0.0)))
    return len(np.unique(np.round(points / (1e-9 * scale)), axis=0))


def _degeneracy(xc: np.ndarray, yc: np.ndarray, with_scale: bool) -> str:
    """Why Umeyama cannot fix a rotation for these centred point sets, in words."""
    what = "Sim(3)" if with_scale else "SE(3)"
    need = (f"{what} alignment needs at least 3 matched poses not on one line (the rotation about the line "
            "is undetermined)")
    n = len(xc)
    for name, points in (("estimated", xc), ("reference", yc)):
        if _rank(points) == 0:
            return f"all {n} {name} poses are at one point; {need}"
    for name, points in (("estimated", xc), ("reference", yc)):
        if _rank(points) == 1:
            k = _distinct(points)
            where = f"only {k} distinct {name} positions" if k == 2 else f"the {n} {name} positions lie on one line"
            return f"{where}; {need}" + ("; 2 distinct poses fix only the scale" if with_scale else "")
    return f"degenerate point sets (the {n} matched poses do not fix a rotation); {need}"
