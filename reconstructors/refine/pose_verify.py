"""Geometric verification of matched image pairs by known camera poses, in place of COLMAP's RANSAC.

The post-refinement triangulates with the SLAM poses held fixed, so a match is worth keeping exactly when it
agrees with those poses: its Sampson distance to the epipolar geometry the two poses and the shared camera
give is at most ``max_error`` pixels (COLMAP's RANSAC uses the same 4-pixel default).  A pair whose relative
pose has no translation has no epipolar geometry; its matches are held to the rotation's homography
``K R K^-1`` instead (transfer error).  Pairs keeping at least ``min_inliers`` matches are written to the
database as verified two-view geometries (CALIBRATED, or PANORAMIC for a pure rotation) with their inlier
matches; the others are left without a geometry and returned, for COLMAP's RANSAC to try (a frame whose SLAM
pose is wrong keeps the matches that let the refinement re-pose it).  No random sampling: the result depends
only on the matches and the poses.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, NamedTuple

import numpy as np

from wildbench.core.geometry import compose, fundamental_from_pose, hat, invert, sampson_distance


def transfer_distance(H: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """Pixel distance of ``p2`` (M, 2) from ``p1`` (M, 2) mapped by the homography ``H`` (3, 3)."""
    x1 = np.concatenate([np.asarray(p1, np.float64), np.ones((len(p1), 1))], axis=1) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        mapped = x1[:, :2] / x1[:, 2:3]
    d = np.linalg.norm(mapped - np.asarray(p2, np.float64), axis=1)
    return np.where(x1[:, 2] > 0, d, np.inf)


class PairModel(NamedTuple):
    """What two poses say about the matches between their images: camera 2 from camera 1 (``x2 = R x1 + t``)
    and the matrix matches are held to, the fundamental matrix, or for a pure rotation its homography."""

    R: np.ndarray
    t: np.ndarray
    matrix: np.ndarray
    rotation: bool


def pair_model(K: np.ndarray, R1: np.ndarray, t1: np.ndarray, R2: np.ndarray, t2: np.ndarray) -> PairModel:
    """The :class:`PairModel` of world-to-camera poses 1 and 2 of one camera ``K``."""
    R, t = compose(R2, t2, *invert(R1, t1))
    R, t = R[0], t[0]
    if not np.any(t):
        return PairModel(R, t, K @ R @ np.linalg.inv(K), True)
    return PairModel(R, t, fundamental_from_pose(K, K, R, t)[0], False)


def pose_inliers(K: np.ndarray, R1: np.ndarray, t1: np.ndarray, R2: np.ndarray, t2: np.ndarray,
                 p1: np.ndarray, p2: np.ndarray, max_error: float) -> tuple[np.ndarray, PairModel]:
    """Which matches ``p1`` -> ``p2`` (pixels, M x 2) agree with world-to-camera poses 1 and 2 of camera ``K``
    to within ``max_error`` pixels, and the pair's model (``rotation``: tested by its homography)."""
    model = pair_model(K, R1, t1, R2, t2)
    distance = transfer_distance if model.rotation else sampson_distance
    return distance(model.matrix, p1, p2) <= max_error, model


def verify_pairs_with_poses(database: Path, pairs: Iterable[tuple[int, int]], poses: dict[int, Any],
                            K: np.ndarray, *, max_error: float,
                            min_inliers: int) -> tuple[dict[str, Any], list[tuple[int, int]]]:
    """Verify the matched ``pairs`` (database image ids) of ``database`` by ``poses`` (image id ->
    ``pycolmap.Rigid3d`` cam_from_world) of one camera ``K`` (3, 3, COLMAP pixel convention, as the
    keypoints); writes the verified pairs' two-view geometries, returns counts (pairs, verified, inlier share)
    and the pairs left unverified."""
    import pycolmap

    config = pycolmap.TwoViewGeometryConfiguration
    counts = {"verifier": "slam_poses", "pairs": 0, "verified": 0, "pure_rotation": 0, "matches": 0, "inliers": 0,
              "max_error_px": max_error}
    unverified: list[tuple[int, int]] = []
    matrices = {i: (p.rotation.matrix(), np.asarray(p.translation, np.float64)) for i, p in poses.items()}
    with pycolmap.Database.open(database) as db, pycolmap.DatabaseTransaction(db):
        keypoints: dict[int, np.ndarray] = {}
        for a, b in pairs:
            matches = np.asarray(db.read_matches(a, b), dtype=np.uint32).reshape(-1, 2)
            for i in (a, b):
                if i not in keypoints:
                    keypoints[i] = np.asarray(db.read_keypoints(i), np.float64)[:, :2]
            counts["pairs"] += 1
            counts["matches"] += len(matches)
            if len(matches) < min_inliers:
                unverified.append((a, b))
                continue
            good, model = pose_inliers(K, *matrices[a], *matrices[b], keypoints[a][matches[:, 0]],
                                       keypoints[b][matches[:, 1]], max_error)
            if good.sum() < min_inliers:
                unverified.append((a, b))
                continue
            geometry = pycolmap.TwoViewGeometry()
            geometry.config = config.PANORAMIC if model.rotation else config.CALIBRATED
            geometry.inlier_matches = matches[good]
            geometry.cam2_from_cam1 = pycolmap.Rigid3d(pycolmap.Rotation3d(model.R), model.t)
            if model.rotation:
                geometry.H = model.matrix
            else:
                geometry.F = model.matrix
                geometry.E = hat(model.t)[0] @ model.R
            db.write_two_view_geometry(a, b, geometry)
            counts["verified"] += 1
            counts["pure_rotation"] += int(model.rotation)
            counts["inliers"] += int(good.sum())
    counts["inlier_share"] = counts["inliers"] / counts["matches"] if counts["matches"] else 0.0
    counts["left_to_ransac"] = len(unverified)
    return counts, unverified
