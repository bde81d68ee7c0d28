"""Geometric verification of a loop candidate and its relative Sim(3) (paper Sec. III-C).

1. SIFT keypoints on both frames (OpenCV, at most ``max_keypoints``), frames whose shorter side is below
   ``min_side`` upsampled by an integer factor first; mutual nearest neighbours that pass Lowe's ratio
   test (0.8);
2. each match is lifted to 3D on both sides with the reconstruction's depth (a lookup the caller provides:
   scaled depth prior, or patch depths);
3. ``A_from_B`` is estimated robustly with pycolmap's LO-RANSAC Sim(3) (``estimate_sim3d_robust``: Umeyama
   on minimal samples, seeded), with coordinates normalised by the median depth of frame A so that
   ``max_error`` is relative to scene depth;
4. refinement by reprojection (``refine``, default): PnP (Levenberg-Marquardt) of B's 3D points in A's
   pixels from the RANSAC transform, inliers re-chosen at ``max_reprojection`` px, then the scale from the
   depth ratio (noisy depths on both sides bias a 3D-3D fit);
5. accepted when at least ``min_inliers`` (25) and a fraction ``min_inlier_ratio`` (0.3) of the lifted
   matches are (reprojection) inliers.

``docs/results.md`` has the measurements behind the defaults.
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
    min_side: int = field(default=288, metadata={"help": (
        "frames whose shorter side is below this are upsampled (bilinear, by an integer factor) before SIFT "
        "(default 288)")})
    ratio: float = field(default=0.8, metadata={"help": "Lowe ratio test"})
    min_matches: int = field(default=30, metadata={"help": (
        "matches (and then matches with depth on both sides) needed to try (default 30)")})
    max_error: float = field(default=0.05, metadata={"help": "RANSAC 3D error, relative to the median depth"})
    min_inliers: int = field(default=25, metadata={"help": "inliers needed to accept the loop"})
    min_inlier_ratio: float = field(default=0.3, metadata={"help": "inlier fraction needed to accept"})
    refine: bool = field(default=True, metadata={"help": (
        "refine the RANSAC Sim(3) by reprojection (PnP of B's points in A's pixels, then the scale from the "
        "depth ratio): noisy depths on both sides bias a 3D-3D fit, reprojection does not at small baselines")})
    max_reprojection: float = field(default=2.0, metadata={"help": (
        "reprojection inlier threshold, pixels of the frame (default 2)")})


@dataclass(kw_only=True)
class LoopVerification:
    accepted: bool
    reason: str
    a_from_b: Sim3 | None = None  # maps camera-B coordinates into camera-A coordinates
    n_matches: int = 0
    n_lifted: int = 0
    n_inliers: int = 0


#: Pixels by which OpenCV's SIFT (without ``enable_precise_upscale``) places its keypoints right and down of
#: where they are: its first octave doubles the image with pixel centres at +0.5 and halves the keypoints
#: without them (measured against COLMAP's SIFT on the same frame: 0.25 px, and 0.00 with the precise upscale).
OPENCV_DOUBLING_SHIFT = 0.25


def upsampling(shape: tuple[int, ...], config: VerifyConfig) -> int:
    """Integer factor a frame of ``shape`` is upsampled by before SIFT (``min_side``)."""
    return max(1, int(np.ceil(config.min_side / max(min(shape[:2]), 1))))


def sift_features(gray: np.ndarray, config: VerifyConfig, first_octave: int = -1, max_side: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """SIFT keypoints (pixel coordinates of ``gray``, (N, 2)), descriptors and detector responses (N,),
    upsampled per ``min_side``, or shrunk (area averaging) to at most ``max_side`` pixels on the longer side;
    ``first_octave`` -1 (OpenCV's: that image doubled first) or 0 (at that size: about a third of the cost,
    and fewer keypoints)."""
    import cv2

    if first_octave not in (-1, 0):
        raise ValueError(f"first_octave must be -1 or 0, got {first_octave}")
    f = upsampling(gray.shape, config)
    img = cv2.resize(gray, None, fx=f, fy=f, interpolation=cv2.INTER_LINEAR) if f > 1 else gray
    if max_side is not None and max(img.shape[:2]) > max_side:
        shrink = max_side / max(img.shape[:2])
        img = cv2.resize(img, (max(1, round(img.shape[1] * shrink)), max(1, round(img.shape[0] * shrink))),
                         interpolation=cv2.INTER_AREA)
    if first_octave == 0:  # OpenCV's SIFT doubles what it is given: give it half
        img = cv2.resize(img, (max(1, round(img.shape[1] / 2)), max(1, round(img.shape[0] / 2))),
                         interpolation=cv2.INTER_AREA)
    kp, des = cv2.SIFT_create(nfeatures=config.max_keypoints).detectAndCompute(img, None)
    # OpenCV's SIFT doubles ``img`` by a resize with pixel centres at +0.5 but halves the keypoints without
    # them: its points are OPENCV_DOUBLING_SHIFT to the right and down of where they are in ``img``
    at = np.array([k.pt for k in kp], np.float64).reshape(-1, 2) - OPENCV_DOUBLING_SHIFT
    # pixel centres: resized x' + 0.5 = s (x + 0.5), s the resized image's size over the frame's
    scale = np.array([img.shape[1] / gray.shape[1], img.shape[0] / gray.shape[0]])
    pts = (at + 0.5) / scale - 0.5
    return pts, des, np.array([k.response for k in kp], np.float64)


@dataclass(frozen=True)
class Features:
    """One frame's verification keypoints: pixel coordinates (N, 2), SIFT descriptors (N, 128) and detector
    responses (N,), kept instead of the image by a caller that verifies the same frame many times (uint8:
    OpenCV's SIFT values are whole numbers up to 255, so nothing is lost at a quarter of the memory)."""

    points: np.ndarray
    descriptors: np.ndarray
    response: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def from_gray(cls, gray: np.ndarray, config: VerifyConfig, first_octave: int = -1) -> "Features":
        pts, des, response = sift_features(gray, config, first_octave)
        if des is None:
            return cls(points=np.zeros((0, 2)), descriptors=np.zeros((0, 128), np.uint8))
        whole = des.min() >= 0 and des.max() <= 255 and np.array_equal(des, np.round(des))
        return cls(points=pts, descriptors=des.astype(np.uint8) if whole else des, response=response)

    def strongest(self, n: int) -> np.ndarray:
        """Descriptors (float32) of the ``n`` keypoints with the strongest response (the set OpenCV's SIFT
        keeps when asked for ``n`` features), in their original order."""
        return self.strongest_subset(n).descriptors.astype(np.float32)

    def strongest_subset(self, n: int) -> "Features":
        """The ``n`` keypoints with the strongest response, in their original order (all of them when there
        are no more, or no responses)."""
        if len(self.response) != len(self.descriptors) or len(self.descriptors) <= n:
            return self
        keep = np.sort(np.argsort(-self.response, kind="stable")[:n])
        return Features(points=self.points[keep], descriptors=self.descriptors[keep], response=self.response[keep])


def match_features(a: Features, b: Features, config: VerifyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (M, 2) of mutual ratio-test matches between the features of A and B."""
    import cv2

    pts_a, pts_b = a.points, b.points
    if len(pts_a) < 2 or len(pts_b) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    des_a, des_b = a.descriptors.astype(np.float32), b.descriptors.astype(np.float32)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    ab = matcher.knnMatch(des_a, des_b, k=2)
    ba = matcher.knnMatch(des_b, des_a, k=1)
    back = np.array([m[0].trainIdx if m else -1 for m in ba])
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in ab
             if len(m) == 2 and m[0].distance < config.ratio * m[1].distance and back[m[0].trainIdx] == m[0].queryIdx]
    if not pairs:
        return np.zeros((0, 2)), np.zeros((0, 2))
    ia, ib = np.array(pairs).T
    return pts_a[ia], pts_b[ib]


def sift_matches(gray_a: np.ndarray, gray_b: np.ndarray, config: VerifyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (M, 2) of mutual ratio-test SIFT matches in A and B."""
    return match_features(Features.from_gray(gray_a, config), Features.from_gray(gray_b, config), config)


def refine_by_reprojection(Xb: np.ndarray, pa: np.ndarray, za: np.ndarray, K: np.ndarray, init: Sim3,
                           max_error: float, rounds: int = 3, scale_points: tuple[np.ndarray, np.ndarray] | None = None
                           ) -> tuple[Sim3, np.ndarray] | None:
    """``A_from_B`` refined on reprojection: PnP of B's points ``Xb`` in A's pixels ``pa``, scale from depths.

    ``x_a ~ K (s R X_b + t) = K s (R X_b + t / s)``: the pixel positions fix ``R`` and ``t' = t / s``
    (Levenberg-Marquardt from ``init``, inliers re-chosen at ``max_error`` pixels each round), the depths
    ``za`` of A fix ``s = median(za / z(R X_b + t'))``.  None when fewer than 6 inliers remain.
    ``scale_points = (Xb2, za2)``: other depths of the same matches (NaN where unknown) to take the scale
    from instead (e.g. the reconstruction's own patch depths, when ``Xb``/``za`` come from a noisier prior).
    """
    import cv2

    def reprojection_inliers(R: np.ndarray, tp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points of B in camera A (``R X_b + t'``) and which of them reproject within ``max_error``."""
        cam = Xb @ R.T + tp
        front = cam[:, 2] > 1e-9
        uv = cam[:, :2] / np.where(front, cam[:, 2], 1.0)[:, None] * np.diag(K)[:2] + K[:2, 2]
        return cam, front & (np.linalg.norm(uv - pa, axis=1) < max_error)

    R, tp = init.R[0], init.t[0] / init.s[0]
    for _ in range(rounds):
        _cam, inliers = reprojection_inliers(R, tp)
        if inliers.sum() < 6:
            return None
        rvec, _ = cv2.Rodrigues(R)
        rvec, tvec = cv2.solvePnPRefineLM(Xb[inliers].astype(np.float64), pa[inliers].astype(np.float64),
                                          K.astype(np.float64), None, rvec.astype(np.float64),
                                          tp.reshape(3, 1).astype(np.float64))
        R, tp = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
    cam, inliers = reprojection_inliers(R, tp)
    if inliers.sum() < 6:
        return None
    ratio = za[inliers] / cam[inliers, 2]
    if scale_points is not None:
        cam2 = scale_points[0] @ R.T + tp
        ratio2 = scale_points[1] / cam2[:, 2]
        ratio2 = ratio2[inliers & np.isfinite(ratio2) & (ratio2 > 0)]
        if len(ratio2) >= 6:
            ratio = ratio2
    s = float(np.median(ratio))
    return Sim3(s=[s], R=R[None], t=(s * tp)[None]), inliers


def robust_pnp(X: np.ndarray, x: np.ndarray, K: np.ndarray, max_error: float, iterations: int = 200
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Camera pose ``(R, t)`` (``x ~ K (R X + t)``) of 3D points ``X`` (N, 3) seen at pixels ``x`` (N, 2):
    EPnP in RANSAC at ``max_error`` pixels, then Levenberg-Marquardt on the inliers.  Returns the pose and the
    inlier indices, or None when RANSAC finds no pose (fewer than 6 points, or no consensus)."""
    import cv2

    if len(X) < 6:
        return None
    X, x = X.astype(np.float64), x.astype(np.float64)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(X, x, K.astype(np.float64), None, iterationsCount=iterations,
                                                 reprojectionError=max_error, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_EPNP)
    if not ok or inliers is None or len(inliers) < 6:
        return None
    idx = inliers.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(X[idx], x[idx], K.astype(np.float64), None, rvec, tvec)
    return cv2.Rodrigues(rvec)[0], tvec.ravel(), idx


def backproject(pixels: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame 3D points of pixels (N, 2) at z-depths (N,)."""
    rays = np.column_stack([(pixels[:, 0] - K[0, 2]) / K[0, 0], (pixels[:, 1] - K[1, 2]) / K[1, 1],
                            np.ones(len(pixels))])
    return rays * depth[:, None]


def relative_sim3(gray_a: np.ndarray | Features, gray_b: np.ndarray | Features, depth_a: DepthLookup,
                  depth_b: DepthLookup, K: np.ndarray, config: VerifyConfig | None = None, seed: int = 0,
                  scale_depths: tuple[DepthLookup, DepthLookup] | None = None) -> LoopVerification:
    """Verify a loop between frames A and B and estimate ``A_from_B``.

    A and B are grey images or their :class:`Features` (extracted with the same ``config``).
    ``scale_depths``: lookups of A and B whose depths the refined transform takes its scale from (see
    :func:`refine_by_reprojection`); default ``depth_a``, ``depth_b``.
    """
    import pycolmap

    from wildbench.core.alignment import umeyama

    config = config or VerifyConfig()
    fa = gray_a if isinstance(gray_a, Features) else Features.from_gray(gray_a, config)
    fb = gray_b if isinstance(gray_b, Features) else Features.from_gray(gray_b, config)
    pa, pb = match_features(fa, fb, config)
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
    if n_inliers < 6 or (not config.refine and (n_inliers < config.min_inliers
                                                 or n_inliers < config.min_inlier_ratio * n_lifted)):
        return LoopVerification(accepted=False, reason=f"{n_inliers}/{n_lifted} Sim(3) inliers",
                                n_matches=n_matches, n_lifted=n_lifted, n_inliers=n_inliers)
    refined = umeyama(Xb[inliers], Xa[inliers], with_scale=True)
    a_from_b = Sim3(s=[refined.s], R=refined.R[None], t=refined.t[None])
    reason = f"{n_inliers}/{n_lifted} Sim(3) inliers"
    if config.refine:
        scale_points = None
        if scale_depths is not None:
            za2, zb2 = scale_depths[0](pa[lifted]), scale_depths[1](pb[lifted])
            scale_points = (backproject(pb[lifted], zb2, K), za2)
        out = refine_by_reprojection(Xb, pa[lifted], za[lifted], K, a_from_b, config.max_reprojection,
                                     scale_points=scale_points)
        if out is None:
            return LoopVerification(accepted=False, reason=reason + ", reprojection refinement failed",
                                    n_matches=n_matches, n_lifted=n_lifted, n_inliers=n_inliers)
        a_from_b, reproj = out
        n_inliers = int(reproj.sum())
        reason = f"{n_inliers}/{n_lifted} reprojection inliers (3D RANSAC {int(inliers.sum())})"
        if n_inliers < config.min_inliers or n_inliers < config.min_inlier_ratio * n_lifted:
            return LoopVerification(accepted=False, reason=reason, n_matches=n_matches, n_lifted=n_lifted,
                                    n_inliers=n_inliers)
    return LoopVerification(accepted=True, reason=reason, a_from_b=a_from_b,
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


def keypoint_depth_lookup(points: np.ndarray, depths: np.ndarray) -> DepthLookup:
    """A lookup of depths known at keypoints only (e.g. a depth map sampled at a frame's :class:`Features`):
    the depth of the keypoint at the queried pixel (within 1e-6 px), NaN elsewhere."""
    from scipy.spatial import cKDTree

    depths = np.asarray(depths, dtype=np.float64)
    tree = cKDTree(points) if len(points) else None

    def lookup(pixels: np.ndarray) -> np.ndarray:
        out = np.full(len(pixels), np.nan)
        if tree is None or len(pixels) == 0:
            return out
        dist, index = tree.query(pixels)
        hit = dist < 1e-6
        out[hit] = depths[index[hit]]
        return np.where(out > 0, out, np.nan)

    return lookup
