"""The self-calibration of a camera that turns: the focal length from the pairs' homographies.

When the camera mostly rotates (a pan following a subject), the mappers triangulate nothing and refuse their
models, but each pair's homography is then ``H = K R K^-1``: for the right focal length ``K^-1 H K`` is a
rotation up to scale, i.e. its singular values are equal.  The focal length is the one that makes them most
equal over all verified pairs (Hartley's self-calibration from a rotating camera, with the principal point at
the image centre and square pixels).  A translating camera's homographies (a plane seen from two places) are
not conjugate rotations: the residual at the best focal length stays large and the answer is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reconstructors.calib.fov import focal_for_fov, fov_deg


@dataclass(frozen=True)
class RotationFocal:
    """The focal length that makes the homographies most rotation-like, and how well they fit it."""

    focal: float
    #: weighted RMS of the det-normalised singular values' deviation from 1 at ``focal``
    residual: float
    #: the same at the ends of the searched range (a flat curve constrains nothing)
    residual_at_ends: tuple[float, float]
    pairs: int


def rotation_residual(homographies: np.ndarray, weights: np.ndarray, focal: np.ndarray, width: int,
                      height: int) -> np.ndarray:
    """Weighted RMS deviation from 1 of the singular values of ``K^-1 H K`` (det-normalised), per focal (F,);
    ``homographies`` (P, 3, 3), ``weights`` (P,)."""
    f = np.asarray(focal, dtype=np.float64).reshape(-1)
    cx, cy = width / 2.0, height / 2.0
    K = np.zeros((len(f), 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = f
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = cx, cy, 1.0
    K_inv = np.linalg.inv(K)
    M = np.einsum("fij,pjk,fkl->fpil", K_inv, homographies, K)  # (F, P, 3, 3)
    det = np.linalg.det(M)
    M = M / np.cbrt(det)[..., None, None]
    s = np.linalg.svd(M, compute_uv=False)  # (F, P, 3)
    per_pair = np.mean((s - 1.0) ** 2, axis=2)
    w = np.asarray(weights, dtype=np.float64)
    return np.sqrt(per_pair @ w / w.sum())


def focal_from_homographies(homographies: np.ndarray, weights: np.ndarray, width: int, height: int, *,
                            min_fov_deg: float, max_fov_deg: float, samples: int = 400) -> RotationFocal:
    """The focal length (pixels) in the field-of-view range whose ``K^-1 H K`` are most rotation-like: a
    log-spaced search refined by a parabola through the best sample and its neighbours."""
    grid = np.geomspace(focal_for_fov(max_fov_deg, width, height), focal_for_fov(min_fov_deg, width, height), samples)
    H = np.asarray(homographies, dtype=np.float64).reshape(-1, 3, 3)
    residual = rotation_residual(H, weights, grid, width, height)
    k = int(np.argmin(residual))
    focal = float(grid[k])
    if 0 < k < samples - 1:  # parabola in log f through the three samples around the minimum
        x = np.log(grid[k - 1:k + 2])
        a, b, _ = np.polyfit(x, residual[k - 1:k + 2], 2)
        if a > 0:
            focal = float(np.exp(np.clip(-b / (2 * a), x[0], x[2])))
    best = float(rotation_residual(H, weights, np.array([focal]), width, height)[0])
    return RotationFocal(focal=focal, residual=best, residual_at_ends=(float(residual[0]), float(residual[-1])),
                         pairs=len(H))


def database_homographies(database: Path, min_inliers: int) -> tuple[np.ndarray, np.ndarray]:
    """The homographies (P, 3, 3) of a COLMAP database's verified pairs with at least ``min_inliers`` inlier
    matches, and their inlier counts (P,)."""
    import pycolmap

    Hs, counts = [], []
    with pycolmap.Database.open(str(database)) as db:
        _, geometries = db.read_two_view_geometries()
        for geometry in geometries:
            n = len(geometry.inlier_matches)
            H = np.asarray(geometry.H, dtype=np.float64)
            if n >= min_inliers and np.isfinite(H).all() and abs(np.linalg.det(H)) > 1e-12:
                Hs.append(H)
                counts.append(n)
    return np.asarray(Hs, dtype=np.float64).reshape(-1, 3, 3), np.asarray(counts, dtype=np.float64)


def rotation_calibration(database: Path, width: int, height: int, *, min_inliers: int, min_pairs: int,
                         max_residual: float, min_fov_deg: float, max_fov_deg: float
                         ) -> tuple[float | None, dict[str, Any]]:
    """The focal length of a turning camera from the database's pairs (see the module doc), or None, with
    the record of the attempt (``reason`` says why it was refused)."""
    H, counts = database_homographies(database, min_inliers)
    record: dict[str, Any] = {"mapper": "rotation", "ok": False, "pairs": int(len(H))}
    if len(H) < min_pairs:
        record["reason"] = f"rotation: {len(H)} verified pairs with a homography (need {min_pairs})"
        return None, record
    fit = focal_from_homographies(H, counts, width, height, min_fov_deg=min_fov_deg, max_fov_deg=max_fov_deg)
    fov = fov_deg(fit.focal, width, height)
    record.update(focal=fit.focal, fov_deg=fov, residual=fit.residual, residual_at_ends=list(fit.residual_at_ends))
    if fit.residual > max_residual:
        record["reason"] = (f"rotation: the homographies are not those of a turning camera (residual "
                            f"{fit.residual:.4f} > {max_residual:g} at f = {fit.focal:.1f} px)")
        return None, record
    if fit.residual > 0.5 * min(fit.residual_at_ends):
        record["reason"] = (f"rotation: the homographies do not constrain the focal length (residual {fit.residual:.4f}"
                            f" at f = {fit.focal:.1f} px against {min(fit.residual_at_ends):.4f} at the range's end)")
        return None, record
    record["ok"] = True
    record["reason"] = (f"rotation: f = {fit.focal:.1f} px ({fov:.1f}° field of view) makes {len(H)} pairs' "
                        f"homographies rotations (residual {fit.residual:.4f})")
    return fit.focal, record
