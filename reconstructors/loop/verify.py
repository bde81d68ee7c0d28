"""Geometric verification of a loop candidate and its relative Sim(3) (paper Sec. III-C).

1. SIFT keypoints on both frames (OpenCV), mutual nearest neighbours that
   pass Lowe's ratio test;
2. each match is lifted to 3D on both sides with the reconstruction's depth
   (a lookup the caller provides: scaled depth prior, or patch depths);
3. ``A_from_B`` is estimated robustly with pycolmap's LO-RANSAC Sim(3)
   (``estimate_sim3d_robust``, seeded), with coordinates normalised by the
   median depth of frame A so that ``max_error`` is relative to scene depth;
4. accepted when at least ``min_inliers`` (default 25) matches and a fraction
   ``min_inlier_ratio`` (0.3) of the lifted matches are inliers; the transform
   is refined by Umeyama on the inliers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from reconstructors.loop.sim3 import Sim3

#: ``lookup(pixels (N, 2)) -> z-depths (N,)``, NaN where unknown.
DepthLookup = Callable[[np.ndarray], np.ndarray]


@dataclass(kw_only=True)
class VerifyConfig:
    max_keypoints: int = field(default=2000, metadata={"help": "SIFT keypoints per frame"})
    ratio: float = field(default=0.8, metadata={"help": "Lowe ratio test"})
    min_matches: int = field(default=30, metadata={"help": "matches with depth on both sides needed to try"})
    max_error: float = field(default=0.05, metadata={"help": "RANSAC 3D error, relative to the median depth"})
    min_inliers: int = field(default=25, metadata={"help": "inliers needed to accept the loop"})
    min_inlier_ratio: float = field(default=0.3, metadata={"help": "inlier fraction needed to accept"})


@dataclass(kw_only=True)
class LoopVerification:
    accepted: bool
    reason: str
    a_from_b: Sim3 | None = None  # maps camera-B coordinates into camera-A coordinates
    n_matches: int = 0
    n_lifted: int = 0
    n_inliers: int = 0


def sift_matches(gray_a: np.ndarray, gray_b: np.ndarray, config: VerifyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (M, 2) of mutual ratio-test SIFT matches in A and B."""
    import cv2

    sift = cv2.SIFT_create(nfeatures=config.max_keypoints)
    kp_a, des_a = sift.detectAndCompute(gray_a, None)
    kp_b, des_b = sift.detectAndCompute(gray_b, None)
    if des_a is None or des_b is None or len(kp_a) < 2 or len(kp_b) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    ab = matcher.knnMatch(des_a, des_b, k=2)
    ba = matcher.knnMatch(des_b, des_a, k=1)
    back = np.array([m[0].trainIdx if m else -1 for m in ba])
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in ab
             if len(m) == 2 and m[0].distance < config.ratio * m[1].distance and back[m[0].trainIdx] == m[0].queryIdx]
    if not pairs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    ia, ib = np.array(pairs).T
    pa = np.array([kp.pt for kp in kp_a])[ia]
    pb = np.array([kp.pt for kp in kp_b])[ib]
    return pa, pb


def backproject(pixels: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame 3D points of pixels (N, 2) at z-depths (N,)."""
    rays = np.column_stack([(pixels[:, 0] - K[0, 2]) / K[0, 0], (pixels[:, 1] - K[1, 2]) / K[1, 1],
                            np.ones(len(pixels))])
    return rays * depth[:, None]


def relative_sim3(gray_a: np.ndarray, gray_b: np.ndarray, depth_a: DepthLookup, depth_b: DepthLookup,
                  K: np.ndarray, config: VerifyConfig | None = None, seed: int = 0) -> LoopVerification:
    """Verify a loop between frames A and B and estimate ``A_from_B``."""
    import pycolmap

    from metrics.align import umeyama

    config = config or VerifyConfig()
    pa, pb = sift_matches(gray_a, gray_b, config)
    n_matches = len(pa)
    if n_matches < config.min_matches:
        return LoopVerification(accepted=False, reason=f"only {n_matches} feature matches", n_matches=n_matches)
    za, zb = depth_a(pa), depth_b(pb)
    lifted = np.isfinite(za) & np.isfinite(zb) & (za > 0) & (zb > 0)
    n_lifted = int(lifted.sum())
    if n_lifted < config.min_matches:
        return LoopVerification(accepted=False, reason=f"only {n_lifted} matches with depth on both sides",
                                n_matches=n_matches, n_lifted=n_lifted)
    Xa = backproject(pa[lifted], za[lifted], K)
    Xb = backproject(pb[lifted], zb[lifted], K)
    norm = float(np.median(Xa[:, 2]))
    options = pycolmap.RANSACOptions()
    options.max_error = config.max_error
    options.random_seed = int(seed)
    options.min_num_trials = 200
    options.max_num_trials = 5000
    estimate = pycolmap.estimate_sim3d_robust(Xb / norm, Xa / norm, options)
    if estimate is None:
        return LoopVerification(accepted=False, reason="no Sim(3) consensus", n_matches=n_matches,
                                n_lifted=n_lifted)
    inliers = np.asarray(estimate["inlier_mask"], dtype=bool)
    n_inliers = int(inliers.sum())
    if n_inliers < config.min_inliers or n_inliers < config.min_inlier_ratio * n_lifted:
        return LoopVerification(accepted=False, reason=f"{n_inliers}/{n_lifted} Sim(3) inliers",
                                n_matches=n_matches, n_lifted=n_lifted, n_inliers=n_inliers)
    refined = umeyama(Xb[inliers], Xa[inliers], with_scale=True)
    a_from_b = Sim3(s=[refined.s], R=refined.R[None], t=refined.t[None])
    return LoopVerification(accepted=True, reason=f"{n_inliers}/{n_lifted} Sim(3) inliers", a_from_b=a_from_b,
                            n_matches=n_matches, n_lifted=n_lifted, n_inliers=n_inliers)


def dense_depth_lookup(depth_map: np.ndarray) -> DepthLookup:
    """A lookup reading a dense z-depth map at the nearest pixel (NaN outside or where invalid)."""
    h, w = depth_map.shape

    def lookup(pixels: np.ndarray) -> np.ndarray:
        u = np.floor(pixels[:, 0]).astype(np.int64)
        v = np.floor(pixels[:, 1]).astype(np.int64)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out = np.full(len(pixels), np.nan)
        values = depth_map[v[inside], u[inside]].astype(np.float64)
        out[inside] = np.where(values > 0, values, np.nan)
        return out

    return lookup
