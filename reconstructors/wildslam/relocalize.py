"""Relocalisation of a frame the VO lost, against the model's recent keyframes.

When tracking is lost, the frame is matched (SIFT, mutual ratio test: :mod:`reconstructors.loop.verify`)
against the newest ``keyframes`` keyframes whose images the patch graph still holds.  Their matched keypoints
are lifted to 3D with the keyframe's own patch depths (:meth:`PatchGraph.depth_lookup`) and the frame is posed
by robust PnP over the correspondences of all those keyframes together.  The pose is accepted with at least
``min_inliers`` inliers making up ``min_inlier_ratio`` of the correspondences; it then seeds the VO's normal
tracking of the frame (as its prediction), which re-attaches the frame to the live patches so the model and
its scale go on.  A return to a place seen long before, whose images the graph no longer holds, is the model
merge's job (:mod:`reconstructors.wildslam.merge`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reconstructors.loop.verify import Features, VerifyConfig, match_features, robust_pnp
from reconstructors.wildslam.graph import PatchGraph


@dataclass(frozen=True, kw_only=True)
class RelocalizeOptions:
    """How a lost frame is relocalised (the ``relocalize*`` keys of the wildslam config)."""

    keyframes: int = 4  # newest keyframes matched against
    min_inliers: int = 30  # PnP inliers needed
    min_inlier_ratio: float = 0.3  # and their fraction of the 2D-3D correspondences
    max_error_px: float = 4.0  # PnP inlier threshold (pixels of the working size)
    verify: VerifyConfig = field(default_factory=VerifyConfig)  # SIFT and matching settings


@dataclass(frozen=True, kw_only=True)
class Relocalization:
    """A lost frame's pose from PnP against keyframes (world-to-camera) and the support it rests on."""

    R: np.ndarray
    t: np.ndarray
    keyframes: list[int]
    correspondences: int
    inliers: int

    def to_dict(self) -> dict:
        return {"keyframes": [int(k) for k in self.keyframes], "correspondences": self.correspondences,
                "inliers": self.inliers}


class Relocalizer:
    """Relocalises frames against one model's recent keyframes; keeps the keyframes' features between
    attempts (a run of lost frames is matched against the same keyframes)."""

    def __init__(self, options: RelocalizeOptions):
        self.options = options
        self._features: dict[int, Features] = {}

    def _keyframe_features(self, graph: PatchGraph, k: int) -> Features:
        if k not in self._features:
            self._features[k] = Features.from_gray(graph.images[k], self.options.verify)
        return self._features[k]

    def __call__(self, graph: PatchGraph, image: np.ndarray,
                 mask: np.ndarray | None = None) -> tuple[Relocalization | None, str]:
        """Pose of ``image`` (the VO's grey uint8 frame) in the model of ``graph``, or None and why not."""
        opt = self.options
        candidates = [k for k in graph.keyframes[-opt.keyframes:] if k in graph.images]
        if not candidates:
            return None, "no keyframe image left to relocalise against"
        query = Features.from_gray(image, opt.verify)
        if mask is not None and len(query.points):
            keep = _inside_mask(query.points, mask)
            query = Features(points=query.points[keep], descriptors=query.descriptors[keep])
        fx, fy, cx, cy = graph.K[0, 0], graph.K[1, 1], graph.K[0, 2], graph.K[1, 2]
        pixels, points, used = [], [], []
        for k in candidates:
            pq, pk = match_features(query, self._keyframe_features(graph, k), opt.verify)
            if len(pk) == 0:
                continue
            z = graph.depth_lookup(k)(pk)
            ok = np.isfinite(z) & (z > 0)
            if not ok.any():
                continue
            Xc = np.stack([(pk[ok, 0] - cx) / fx * z[ok], (pk[ok, 1] - cy) / fy * z[ok], z[ok]], axis=1)
            points.append((Xc - graph.t[k]) @ graph.R[k])  # camera k -> world: R^T (X - t)
            pixels.append(pq[ok])
            used.append(k)
        n = int(sum(len(p) for p in pixels))
        if n < max(opt.min_inliers, 6):
            return None, (f"{n} 2D-3D correspondences with keyframes {candidates} "
                          f"(< relocalize_min_inliers={opt.min_inliers})")
        X, x = np.concatenate(points), np.concatenate(pixels)
        pose = robust_pnp(X, x, graph.K, opt.max_error_px)
        n_in = 0 if pose is None else len(pose[2])
        if n_in < max(opt.min_inliers, opt.min_inlier_ratio * n):
            return None, (f"PnP: {n_in} inliers of {n} 2D-3D correspondences with keyframes {used} "
                          f"(needs {opt.min_inliers} and {opt.min_inlier_ratio:g} of them)")
        R, t, _ = pose
        return Relocalization(R=R, t=t, keyframes=used, correspondences=n, inliers=n_in), ""


def _inside_mask(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Whether each pixel position falls on a kept pixel of ``mask``."""
    h, w = mask.shape
    col = np.clip(np.round(points[:, 0]).astype(int), 0, w - 1)
    row = np.clip(np.round(points[:, 1]).astype(int), 0, h - 1)
    return mask[row, col].astype(bool)
