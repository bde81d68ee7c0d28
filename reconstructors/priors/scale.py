"""Per-frame scale alignment of a depth prior to the reconstruction (paper Sec. III-B.3).

A prior depth map ``D_i`` (metric with an error, or relative) is brought to
the reconstruction's arbitrary scale by one factor ``alpha_i`` before its
values initialise patch depths and enter the BA's prior term
``mu * (d_patch - alpha_i * D_ik)``.

The exact form used here.  Patches store *inverse* depth ``P[d]`` (DPVO); the
reconstruction's depth of a patch is ``z = 1 / P[d]``.  We want
``alpha_i * D_i ~= z``, so

    alpha_i = median(z over the latest keyframes' patches) / median(D_i over valid pixels)
            = 1 / ( median(P[d]) * median(D_i) )

(the median commutes with the monotone map ``x -> 1/x``, exactly for an odd
count, to interpolation otherwise).  The paper writes
``alpha_i = median(D_i) / median(P[d])``: taken literally, with ``P[d]`` an
inverse depth, that is ``median(D_i) * median(z)``, which is not a ratio of
like quantities; read with ``P[d]`` a depth it is the reciprocal of the
factor that maps ``D_i`` onto the reconstruction.  :func:`align_scale_median`
implements the form above; :func:`align_scale_pairs` is the per-patch variant
``alpha = median_k(z_k / D(x_k))`` for when the prior depth is sampled at the
patches' own pixels (robust to a new frame seeing a different depth range).
Both are pure functions of arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(kw_only=True, frozen=True)
class ScaleAlignment:
    """``alpha`` maps prior depth to reconstruction depth (``z ~= alpha * D``); ``None`` when not enough samples."""

    alpha: float | None
    n_reconstruction: int  # valid patch inverse depths used
    n_prior: int  # valid prior depths used
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.alpha is not None


def _valid_inverse_depths(inv_depth: np.ndarray) -> np.ndarray:
    d = np.asarray(inv_depth, dtype=np.float64).reshape(-1)
    return d[np.isfinite(d) & (d > 0)]


def align_scale_median(depth_map: np.ndarray, patch_inverse_depths: np.ndarray, *, keep: np.ndarray | None = None,
                       min_samples: int = 8) -> ScaleAlignment:
    """``alpha_i = median(1 / P[d]) / median(D_i)`` (see the module doc for why this form).

    ``depth_map``: the new frame's prior depth (NaN/<=0 = unknown);
    ``patch_inverse_depths``: inverse depths of the latest keyframes' patches
    (e.g. the last three, as in the paper), any shape; non-finite or
    non-positive ones are ignored; ``keep``: optional keep-mask restricting
    the prior's pixels (masked dynamic objects and sky carry no scale).
    """
    inv = _valid_inverse_depths(patch_inverse_depths)
    D = np.asarray(depth_map, dtype=np.float64)
    valid = np.isfinite(D) & (D > 0)
    if keep is not None:
        valid &= np.asarray(keep, dtype=bool)
    prior = D[valid]
    if len(inv) < min_samples or len(prior) < min_samples:
        return ScaleAlignment(alpha=None, n_reconstruction=len(inv), n_prior=len(prior),
                              reason=f"need {min_samples} valid samples, have {len(inv)} patches and "
                                     f"{len(prior)} prior pixels")
    alpha = float(np.median(1.0 / inv) / np.median(prior))
    return ScaleAlignment(alpha=alpha, n_reconstruction=len(inv), n_prior=len(prior))


def align_scale_pairs(prior_depths: np.ndarray, patch_inverse_depths: np.ndarray, *,
                      min_samples: int = 8) -> ScaleAlignment:
    """``alpha = median_k(z_k / D_k)`` over patches with both a valid inverse depth and a valid prior depth.

    ``prior_depths[k]`` is the prior depth at patch ``k``'s pixel in its own
    frame (see :func:`sample_depth`), ``patch_inverse_depths[k]`` its
    reconstruction inverse depth; both of the same shape.
    """
    D = np.asarray(prior_depths, dtype=np.float64).reshape(-1)
    inv = np.asarray(patch_inverse_depths, dtype=np.float64).reshape(-1)
    if D.shape != inv.shape:
        raise ValueError(f"prior_depths {D.shape} and patch_inverse_depths {inv.shape} differ in size")
    ok = np.isfinite(D) & (D > 0) & np.isfinite(inv) & (inv > 0)
    n = int(ok.sum())
    if n < min_samples:
        return ScaleAlignment(alpha=None, n_reconstruction=n, n_prior=n,
                              reason=f"need {min_samples} patches with both depths, have {n}")
    return ScaleAlignment(alpha=float(np.median(1.0 / (inv[ok] * D[ok]))), n_reconstruction=n, n_prior=n)


def sample_depth(depth_map: np.ndarray, xy: np.ndarray, *, pixel_centre: float = 0.5) -> np.ndarray:
    """Depth at pixel positions ``xy`` (N, 2; x right, y down): nearest pixel, NaN outside the image or
    where unknown.  ``pixel_centre`` is where pixel (0, 0)'s centre lies: 0.5 in COLMAP's convention
    (pixel (0, 0) spans [0, 1), the default), 0.0 in OpenCV's (``cv2.remap``, LK tracks)."""
    D = np.asarray(depth_map)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    col = np.floor(xy[:, 0] - pixel_centre + 0.5).astype(np.int64)
    row = np.floor(xy[:, 1] - pixel_centre + 0.5).astype(np.int64)
    inside = (col >= 0) & (col < D.shape[1]) & (row >= 0) & (row < D.shape[0])
    out = np.full(len(xy), np.nan, np.float64)
    out[inside] = D[row[inside], col[inside]]
    out[~(np.isfinite(out) & (out > 0))] = np.nan
    return out


def prior_inverse_depths(depth_map: np.ndarray, xy: np.ndarray, alpha: float, *, fallback: float,
                         pixel_centre: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Initial inverse depths of new patches at ``xy`` from an aligned prior: ``1 / (alpha * D(x))``.

    Returns ``(inv_depth (N,), has_prior (N,) bool)``; patches without a valid
    prior depth get ``fallback`` (e.g. the median inverse depth of the
    latest keyframes, DPVO's initialisation) and ``has_prior`` False, so the
    BA adds the prior residual only where it is True.
    """
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha must be a positive number, got {alpha}")
    D = sample_depth(depth_map, xy, pixel_centre=pixel_centre)
    has = np.isfinite(D)
    inv = np.full(len(D), float(fallback), np.float64)
    inv[has] = 1.0 / (alpha * D[has])
    return inv, has
