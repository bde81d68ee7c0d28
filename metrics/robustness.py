"""The paper's robustness measures (Sec. IV-A.3): registered images, models, breaks.

Definitions (also printed by :meth:`metrics.evaluate.MetricsConfig.describe`):

* **Registered images**: frames of the sequence registered in the largest model
  (the model with the most sequence frames); images that are not frames of the
  sequence are not counted.
* **Number of models**: models with at least one registered sequence frame.
* **Break**: for the registered frames of one model in frame order with camera
  centres ``c_0 .. c_{n-1}``, step ``d_i = ||c_{i+1} - c_i||`` (i = 0 .. n-2).
  Its local scale ``m_i`` is the mean of the up to ``2k`` neighbouring steps
  ``d_{i-k} .. d_{i+k}`` *excluding* ``d_i`` (clipped at the ends).  The ratio
  is ``r_i = d_i / max(m_i, floor * mean(d))`` (0 when ``d_i = 0``), and step i
  is a break when ``r_i > tau``.  Defaults ``k = 10``, ``tau = 10`` (the paper's
  "10 mean(Δt)"), ``floor = 0.05``: the floor, a fraction of the model's own
  mean step, keeps a still camera (neighbour steps near zero) from turning its
  jitter into breaks (a second floor, ``1e-9`` times the largest centre
  coordinate, absorbs round-off of a perfectly still camera); everything is
  scale-free, so monocular models need no alignment.  A break's location is the frame index of ``c_i``, the last frame
  before the jump.  Beyond the paper: the test is repeated with the steps already
  found to be breaks left out of every local mean (until the set is stable, at
  most ``MAX_PASSES`` times), so two breaks fewer than ``k`` steps apart do not
  inflate each other's local scale and hide each other.
* **Outlier frame** (beyond the paper, whose break ratio misses a single frame thrown off the path and back:
  both of its steps inflate the local mean): for frame i with ``r = min(k_o, i, n-1-i) >= 1`` neighbours on
  each side (``k_o = 3``), the locally smoothed path is the coordinate-wise median ``s_i`` of the centres
  ``c_{i-r} .. c_{i+r}`` without ``c_i``; its local step ``q_i`` is the median of the steps
  ``d_{i-k_o} .. d_{i+k_o-1}`` that do not touch frame i (``d_{i-1}``, ``d_i`` left out).  Frame i is an
  outlier when ``||c_i - s_i|| > factor * max(q_i, floor * mean(d))`` (``factor = 10``, the break test's
  ``tau``) and its neighbours agree on the path: ``||c_i - s_i|| > 2 max_j ||c_j - s_i||``, which a break
  (neighbours on both sides of a jump) does not meet.  End frames are never outliers (a break covers them).
* **Camera travel over scene depth** (beyond the paper): the diagonal of the box around a model's camera
  centres over the median distance of its 3D points from the median centre.  Scale-free.  Far below 1 (a
  still camera, a pan) the model has no path to speak of: its break test measures jitter, and a break there
  says nothing of a split trajectory (:data:`LOW_TRAVEL`).
* **Rotation jump**: the same test on the angles between consecutive
  orientations, ``theta_i = angle(R_{i+1} R_i^T)``, with an absolute floor
  ``rot_floor_deg`` (default 1°) instead of a relative one and threshold
  ``rot_tau`` (default 10): a rotation jump is at least ``rot_tau *
  rot_floor_deg`` degrees and ``rot_tau`` times its neighbours' mean.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from wildbench.core.geometry import camera_centers, rotation_angle

#: Relative round-off floor of the break test (times the largest centre coordinate).
NUMERIC_FLOOR = 1e-9
#: Camera travel below this share of the scene depth: a still or rotating camera, whose breaks are jitter.
LOW_TRAVEL = 0.05


@dataclass(kw_only=True)
class Jumps:
    """Result of a break (or rotation jump) test on one model."""

    values: np.ndarray  # (n-1,) steps (length, or angle in degrees)
    ratios: np.ndarray  # (n-1,) value / local scale
    mask: np.ndarray  # (n-1,) True where a break
    frames: np.ndarray  # frame index of the last frame before each break

    @property
    def count(self) -> int:
        return int(self.mask.sum())


def neighbour_mean(values: np.ndarray, k: int, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean of ``values[i-k:i]`` and ``values[i+1:i+k+1]`` for each i (the value itself excluded).

    Windows are clipped at the ends; ``weights`` (0 or 1) leave values out;
    NaN where a value has no neighbour.
    """
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    if k < 1:
        raise ValueError(f"k={k} must be at least 1")
    if n == 0:
        return np.zeros(0)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    padded = np.concatenate([np.zeros(k), values * w, np.zeros(k)])
    valid = np.concatenate([np.zeros(k), w, np.zeros(k)])
    sums = sliding_window_view(padded, 2 * k + 1).sum(axis=1) - values * w
    counts = sliding_window_view(valid, 2 * k + 1).sum(axis=1) - w
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, np.maximum(sums, 0.0) / np.maximum(counts, 1.0), np.nan)


#: Passes of the break test in which steps already found to be breaks leave the local means.
MAX_PASSES = 5


def _ratios(values: np.ndarray, k: int, floor_value: float, weights: np.ndarray | None) -> np.ndarray:
    local = neighbour_mean(values, k, weights)
    denom = np.maximum(np.nan_to_num(local, nan=0.0), floor_value)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = np.where(values > 0, values / np.where(denom > 0, denom, 1.0), 0.0)
    return np.where((denom > 0) | (values <= 0), ratios, np.inf)


def _jump_test(values: np.ndarray, frames: np.ndarray, k: int, tau: float, floor_value: float) -> Jumps:
    """The paper's ratio test; then, until stable, again with found breaks left out of the local means,
    so that breaks closer than ``k`` steps do not hide each other."""
    ratios = _ratios(values, k, floor_value, None)
    if len(values) < 2:  # a single step has no neighbours to compare with
        ratios = np.zeros_like(values)
    mask = ratios > tau
    for _ in range(MAX_PASSES):
        if not mask.any() or len(values) < 2:
            break
        again = _ratios(values, k, floor_value, (~mask).astype(np.float64))
        new_mask = again > tau
        ratios = again
        if np.array_equal(new_mask, mask):
            break
        mask = new_mask
    return Jumps(values=values, ratios=ratios, mask=mask, frames=np.asarray(frames)[:-1][mask])


def _frames(n: int, frame_indices: np.ndarray | None) -> np.ndarray:
    return np.arange(n, dtype=np.int64) if frame_indices is None else np.asarray(frame_indices, dtype=np.int64)


def translation_breaks(centers: np.ndarray, frame_indices: np.ndarray | None = None, *, k: int = 10,
                       tau: float = 10.0, floor: float = 0.05) -> Jumps:
    """Breaks along one model's camera centres (N, 3) in frame order (see module docstring)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    steps = np.linalg.norm(np.diff(centers, axis=0), axis=1)
    floor_value = floor * float(steps.mean()) if len(steps) else 0.0
    # round-off floor: centres recomputed from (R, t) carry ~1e-16 relative noise, which must not look like motion
    floor_value = max(floor_value, NUMERIC_FLOOR * float(np.abs(centers).max(initial=0.0)))
    return _jump_test(steps, _frames(len(centers), frame_indices), k, tau, floor_value)


def path_outliers(centers: np.ndarray, frame_indices: np.ndarray | None = None, *, k: int = 3,
                  factor: float = 10.0, floor: float = 0.05) -> Jumps:
    """Frames thrown off the path and back, along one model's camera centres (N, 3) in frame order (module
    docstring).  ``values`` are the distances from the smoothed path, ``ratios`` those over the local step."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    n = len(c)
    frames = _frames(n, frame_indices)
    if n < 3:
        return Jumps(values=np.zeros(n), ratios=np.zeros(n), mask=np.zeros(n, bool), frames=frames[:0])
    if k < 1:
        raise ValueError(f"k={k} must be at least 1")
    i = np.arange(n)
    reach = np.minimum(np.minimum(i, n - 1 - i), k)  # neighbours on each side
    offsets = np.concatenate([-np.arange(k, 0, -1), np.arange(1, k + 1)])  # (2k,)
    used = np.abs(offsets)[None, :] <= reach[:, None]  # (n, 2k)
    neighbours = np.where(used[..., None], c[np.clip(i[:, None] + offsets[None], 0, n - 1)], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the end frames have no neighbours: NaN
        smooth = np.nanmedian(neighbours, axis=1)
        off = np.linalg.norm(c - smooth, axis=1)
        spread = np.nanmax(np.linalg.norm(neighbours - smooth[:, None], axis=2), axis=1)
        steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
        step_offsets = np.concatenate([np.arange(-k, -1), np.arange(1, k)])  # steps not touching frame i
        j = i[:, None] + step_offsets[None]
        local = np.where((j >= 0) & (j < n - 1), steps[np.clip(j, 0, n - 2)], np.nan)
        local = np.nanmedian(local, axis=1)
    floor_value = max(floor * float(steps.mean()), NUMERIC_FLOOR * float(np.abs(c).max(initial=0.0)))
    scale = np.maximum(np.nan_to_num(local, nan=0.0), floor_value)
    ratios = np.where(reach >= 1, off / np.where(scale > 0, scale, 1.0), 0.0)
    mask = (reach >= 1) & (ratios > factor) & (off > 2.0 * np.nan_to_num(spread, nan=np.inf))
    return Jumps(values=np.where(reach >= 1, off, 0.0), ratios=ratios, mask=mask, frames=frames[mask])


def rotation_jumps(R: np.ndarray, frame_indices: np.ndarray | None = None, *, k: int = 10, tau: float = 10.0,
                   floor_deg: float = 1.0) -> Jumps:
    """Rotation jumps along one model's orientations (N, 3, 3), world-to-camera or camera-to-world."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    angles = np.rad2deg(rotation_angle(R[1:] @ np.transpose(R[:-1], (0, 2, 1)))) if len(R) > 1 else np.zeros(0)
    return _jump_test(angles, _frames(len(R), frame_indices), k, tau, floor_deg)


def pose_breaks(R_w2c: np.ndarray, t_w2c: np.ndarray, frame_indices: np.ndarray | None = None, *, k: int = 10,
                tau: float = 10.0, floor: float = 0.05, rot_tau: float = 10.0,
                rot_floor_deg: float = 1.0) -> tuple[Jumps, Jumps]:
    """Translation breaks and rotation jumps of world-to-camera poses in frame order."""
    centers = camera_centers(R_w2c, t_w2c)
    return (translation_breaks(centers, frame_indices, k=k, tau=tau, floor=floor),
            rotation_jumps(R_w2c, frame_indices, k=k, tau=rot_tau, floor_deg=rot_floor_deg))


def model_sizes(frame_sets: list[np.ndarray], n_frames: int | None = None) -> np.ndarray:
    """Registered sequence frames per model (frame indices outside ``[0, n_frames)`` and repeats are not counted)."""
    sizes = []
    for frames in frame_sets:
        frames = np.asarray(frames, dtype=np.int64)
        if len(frames) > 1 and not np.all(frames[1:] > frames[:-1]):  # ModelPoses are sorted already
            frames = np.unique(frames)
        if n_frames is not None:
            frames = frames[(frames >= 0) & (frames < n_frames)]
        sizes.append(len(frames))
    return np.asarray(sizes, dtype=np.int64)


def largest_model(sizes: np.ndarray) -> int | None:
    """Index of the model with most registered frames (the first on ties), None when all are empty."""
    sizes = np.asarray(sizes)
    if len(sizes) == 0 or sizes.max() <= 0:
        return None
    return int(np.argmax(sizes))


def travel_over_depth(centers: np.ndarray, points: np.ndarray | None) -> float | None:
    """Diagonal of the box around the camera ``centers`` (N, 3) over the median distance of ``points`` (M, 3)
    from the median centre; None without cameras or points (a model with no 3D points)."""
    if points is None or len(points) == 0 or len(centers) == 0:
        return None
    centre = np.median(centers, axis=0)
    depth = float(np.median(np.linalg.norm(points - centre, axis=1)))
    if depth <= 0:
        return None
    return float(np.linalg.norm(np.ptp(centers, axis=0)) / depth)
