"""The ground plane under a walking camera, to carry the model's scale through a turn in place.

A turn in place shows no parallax, so the depths of the scene that comes into view are unknown and the
scale after the turn is only a convention (the median depth it had before).  The ground is the exception:
the camera's centre does not move during the turn, so the plane fitted to the patches of the walk before it
gives, in the model's own scale, the depth of every ray that meets the ground afterwards.

Planes are ``n . X + c = 0`` in world coordinates, ``n`` a unit normal pointing to the camera's side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GroundPlane:
    """A plane under the camera: ``normal . X + offset = 0`` (world), the camera on the normal's side."""

    normal: np.ndarray
    offset: float
    #: Share of the candidate points within the fit's tolerance.
    inlier_share: float
    #: Number of points within the fit's tolerance.
    inliers: int

    def height(self, centre: np.ndarray) -> float:
        """Signed distance of a camera centre from the plane (positive on the normal's side)."""
        return float(self.normal @ centre + self.offset)

    def in_camera(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, float]:
        """The plane seen from camera ``(R, t)`` (world-to-camera): its normal in camera axes and the
        camera's height above it."""
        return R @ self.normal, self.height(-R.T @ t)

    def moved_with(self, R: np.ndarray, t: np.ndarray, normal_cam: np.ndarray, height: float,
                   scale: float) -> "GroundPlane":
        """The same plane after the camera it was seen from moved to ``(R, t)`` and its scene was scaled by
        ``scale`` (a pose-graph optimisation): ``normal_cam`` and ``height`` from :meth:`in_camera` before."""
        normal = R.T @ normal_cam
        return GroundPlane(normal=normal, offset=float(scale * height - normal @ (-R.T @ t)),
                           inlier_share=self.inlier_share, inliers=self.inliers)


def fit_ground_plane(points: np.ndarray, centre: np.ndarray, down: np.ndarray, *, max_tilt_deg: float = 40.0,
                     tolerance: float = 0.04, min_points: int = 20, min_share: float = 0.3,
                     hypotheses: int = 64, seed: int = 0) -> GroundPlane | None:
    """RANSAC plane through world ``points`` below a camera at ``centre`` whose image 'down' (its y axis) is
    the unit vector ``down`` (world).  A hypothesis is kept only when its normal is within ``max_tilt_deg``
    of 'up' and the camera is above it; points count as inliers within ``tolerance`` times the camera's
    height.  None when fewer than ``min_points`` points, or fewer than ``min_share`` of them, fit the best
    plane (no ground in view, or the patches below the camera are not one plane)."""
    points = np.asarray(points, dtype=float)
    below = (points - centre) @ down > 0
    pts = points[below]
    if len(pts) < max(min_points, 3):
        return None
    rng = np.random.default_rng(seed)
    idx = np.stack([rng.choice(len(pts), size=3, replace=False) for _ in range(hypotheses)])
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    normal = np.cross(b - a, c - a)
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-12
    normal = normal[ok] / norm[ok, None]
    offset = -np.einsum("ij,ij->i", normal, a[ok])
    side = np.sign(normal @ centre + offset)  # orient every normal to the camera's side
    normal, offset = normal * side[:, None], offset * side
    height = normal @ centre + offset
    upright = (normal @ -down) >= np.cos(np.deg2rad(max_tilt_deg))
    ok = upright & (height > 1e-12)
    if not ok.any():
        return None
    normal, offset, height = normal[ok], offset[ok], height[ok]
    dist = np.abs(pts @ normal.T + offset)  # (points, hypotheses)
    count = np.sum(dist <= tolerance * height, axis=0)
    best = int(np.argmax(count))
    inl = dist[:, best] <= tolerance * height[best]
    n, o = _least_squares_plane(pts[inl])
    if n @ centre + o < 0:
        n, o = -n, -o
    h = float(n @ centre + o)
    if h <= 0 or n @ -down < np.cos(np.deg2rad(max_tilt_deg)):
        return None
    inl = np.abs(pts @ n + o) <= tolerance * h
    share = float(inl.mean())
    if inl.sum() < min_points or share < min_share:
        return None
    return GroundPlane(normal=n, offset=float(o), inlier_share=share, inliers=int(inl.sum()))


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Total-least-squares plane (unit normal, offset) through ``points``."""
    mean = points.mean(axis=0)
    normal = np.linalg.svd(points - mean, full_matrices=False)[2][-1]
    return normal, float(-normal @ mean)


def ground_inv_depth(plane: GroundPlane, R: np.ndarray, t: np.ndarray, bearing: np.ndarray,
                     min_angle_deg: float) -> np.ndarray:
    """Inverse z-depth at which each ray ``bearing[i]`` ([x, y, 1], camera ``(R[i], t[i])``, world-to-camera)
    meets the plane; NaN for a ray less than ``min_angle_deg`` below the plane's horizon (far or never on
    the ground) or for a camera not above the plane."""
    ray = np.einsum("nji,nj->ni", R, bearing)  # world directions, z-depth 1 along the optical axis
    centre = -np.einsum("nji,nj->ni", R, t)
    height = centre @ plane.normal + plane.offset
    along = ray @ plane.normal  # < 0: the ray goes down to the plane
    steep = -along >= np.sin(np.deg2rad(min_angle_deg)) * np.linalg.norm(ray, axis=1)
    ok = steep & (height > 0)
    return np.where(ok, -along / np.where(ok, height, 1.0), np.nan)
