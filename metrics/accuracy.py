"""Accuracy against ground truth: ATE, RPE, scale drift, focal error and failure-aware scores.

Poses here are **camera-to-world** ``(R_c2w, C)`` arrays of poses already matched
one-to-one (reference i <-> estimate i), which is what evo works on; convert
with :func:`wildbench.core.geometry.invert`.  Definitions:

* **ATE** (evo ``evo_ape``, translation part): after aligning the estimated
  centres to the reference (``none`` / ``se3`` / ``sim3`` Umeyama, evo's ``-a`` /
  ``-as``), ``e_i = ||C_est_i - C_ref_i||``; rmse, mean, median, std
  (population), min, max, sse as evo reports them.
* **RPE** (evo ``evo_rpe``): pairs (i, j) by a frame delta (``ids = 0, d, 2d ...``,
  consecutive ids paired; ``all_pairs`` pairs every i with i + d) or a travelled
  distance delta in metres (evo's greedy consecutive rule, on the estimate's
  path unless ``pairs_from_reference``); ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``;
  translation error ``||t(E)||`` and rotation error ``angle(R(E))`` in degrees.
* **Scale drift**: local scale ``s_w = L_est(w) / L_ref(w)`` (path lengths over
  consecutive windows of ``window`` matched poses); drift is
  ``100 (max s_w / min s_w - 1)`` percent, 0 for a constant scale.
* **Focal error**: ``100 |f_est * w_ref / w_est - f_ref| / f_ref`` (focal in
  pixels, normalised by image width so a resized camera is comparable).
* **Completeness**: registered frames of the largest model / frames with ground truth.
* **Penalised ATE**: RMSE over *all* ground-truth frames in which an unregistered
  frame has error ``penalty * rms_radius`` (``rms_radius``: RMS distance of the
  reference centres from their centroid, the error of placing the frame at the
  centroid).  Leaving a frame unregistered therefore never scores better than
  registering it with an error below the penalty; plain ATE, which ignores
  missing frames, rewards dropping hard frames instead.
* **AUC** (COLMAP's benchmark, relative pose): for ordered frame pairs (i, j),
  the error is ``max(dR, dt)`` in degrees where dR is the angle of the relative
  rotation error and dt the angle between relative translation directions (0
  when the reference baseline is below ``min_baseline``); a pair whose frames are
  not registered in one common model scores 180°.  AUC at threshold T is the
  area under the recall-vs-error curve up to T, divided by T, in percent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from metrics.align import Alignment, Similarity, align

DeltaUnit = Literal["frames", "m"]


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Angle (degrees) of each rotation in (N, 3, 3), by atan2 of sine and cosine (exact near 0 too)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin = np.linalg.norm(axis, axis=1) / 2.0
    cos = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.rad2deg(np.arctan2(sin, cos))


def relative_angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Angle (degrees) of ``A_k^T B_k`` for rotation stacks (N, 3, 3)."""
    A = np.asarray(A, dtype=np.float64).reshape(-1, 3, 3)
    B = np.asarray(B, dtype=np.float64).reshape(-1, 3, 3)
    return rotation_angle_deg(np.transpose(A, (0, 2, 1)) @ B)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross without its overhead)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ni,ni->n", a, a))


def vector_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between row vectors of ``a`` and ``b`` (N, 3), by atan2; 0 where one is zero."""
    return np.rad2deg(np.arctan2(_norm(_cross(a, b)), np.einsum("ni,ni->n", a, b)))


@dataclass(kw_only=True)
class ErrorStats:
    """Summary statistics of an error array, as evo computes them."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float
    n: int

    def to_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def error_stats(errors: np.ndarray) -> ErrorStats:
    """rmse, mean, median, std (population), min, max, sse and count of ``errors``."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if len(e) == 0:
        raise ValueError("no errors to summarise")
    sq = e * e
    return ErrorStats(rmse=float(np.sqrt(np.mean(sq))), mean=float(np.mean(e)), median=float(np.median(e)),
                      std=float(np.std(e)), min=float(np.min(e)), max=float(np.max(e)), sse=float(np.sum(sq)),
                      n=int(len(e)))


@dataclass(kw_only=True)
class AteResult:
    errors: np.ndarray  # (N,) centre errors after alignment
    stats: ErrorStats
    alignment: Similarity
    rot_errors_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) orientation errors
    est_R: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))  # aligned camera-to-world rotations
    est_C: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # aligned centres


def ate(ref_R: np.ndarray, ref_C: np.ndarray, est_R: np.ndarray, est_C: np.ndarray,
        alignment: Alignment = "sim3") -> AteResult:
    """Absolute trajectory error of matched camera-to-world poses (evo ``evo_ape`` translation part)."""
    ref_C = np.asarray(ref_C, dtype=np.float64).reshape(-1, 3)
    est_C = np.asarray(est_C, dtype=np.float64).reshape(-1, 3)
    if ref_C.shape != est_C.shape:
        raise ValueError(f"{len(ref_C)} reference poses but {len(est_C)} estimated poses")
    sim = align(est_C, ref_C, alignment)
    est_R2, est_C2 = sim.apply_c2w(est_R, est_C)
    errors = np.linalg.norm(est_C2 - ref_C, axis=1)
    rot = relative_angle_deg(ref_R, est_R2)
    return AteResult(errors=errors, stats=error_stats(errors), alignment=sim, rot_errors_deg=rot, est_R=est_R2,
                     est_C=est_C2)


def _chain_from_zero(nxt: np.ndarray) -> np.ndarray:
    """Indices visited by ``0 -> nxt[0] -> ...`` (sentinel ``len(nxt)`` ends it), by pointer doubling."""
    n = len(nxt)
    jump = np.append(np.asarray(nxt, dtype=np.int64), n)  # n is absorbing
    tables = [jump]
    while (1 << len(tables)) <= n:
        tables.append(tables[-1][tables[-1]])
    reached = np.zeros(n + 1, dtype=bool)
    reached[0] = True
    for table in reversed(tables):
        reached[table[reached]] = True
    reached[n] = False
    return np.nonzero(reached)[0]


def rpe_pairs(C: np.ndarray, delta: float, delta_unit: DeltaUnit = "frames", *, all_pairs: bool = False,
              rel_tol: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of evo's RPE for a frame delta or a travelled-distance delta (metres) along ``C``."""
    n = len(C)
    if delta_unit == "frames":
        if delta < 1 or int(delta) != delta:
            raise ValueError(f"frame delta must be a positive integer, got {delta}")
        d = int(delta)
        if all_pairs:
            i = np.arange(max(n - d, 0))
            return i, i + d
        ids = np.arange(0, n, d)
        return ids[:-1], ids[1:]
    if delta_unit != "m":
        raise ValueError(f"unknown delta unit {delta_unit!r}; known: frames, m")
    if not delta > 0:
        raise ValueError(f"distance delta must be positive, got {delta}")
    D = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray(C, dtype=np.float64), axis=0), axis=1))])
    if all_pairs:
        i = np.arange(n - 1)
        p = np.clip(np.searchsorted(D, D[i] + delta, side="left"), i + 1, n - 1)
        lo = np.maximum(np.searchsorted(D, D[np.maximum(p - 1, 0)], side="left"), i + 1)
        err_hi = np.abs(D[p] - D[i] - delta)
        err_lo = np.abs(D[lo] - D[i] - delta)
        use_lo = (p - 1 >= i + 1) & (err_lo <= err_hi)
        j = np.where(use_lo, lo, p)
        err = np.where(use_lo, err_lo, err_hi)
        keep = err <= delta * rel_tol
        return i[keep], j[keep]
    nxt = np.searchsorted(D, D + delta, side="left")  # first j with D[j] >= D[i] + delta (n if none)
    ids = _chain_from_zero(nxt)
    return ids[:-1], ids[1:]


@dataclass(kw_only=True)
class RpeResult:
    i: np.ndarray
    j: np.ndarray
    trans: np.ndarray  # (M,) translation errors
    rot_deg: np.ndarray  # (M,) rotation errors in degrees
    trans_stats: ErrorStats
    rot_stats: ErrorStats
    alignment: Similarity


def rpe(ref_R: np.ndarray, ref_C: np.ndarray, est_R: np.ndarray, est_C: np.ndarray, *, delta: float = 1,
        delta_unit: DeltaUnit = "frames", alignment: Alignment = "none", all_pairs: bool = False,
        pairs_from_reference: bool = False, rel_tol: float = 0.1) -> RpeResult:
    """Relative pose error of matched camera-to-world poses (evo ``evo_rpe``)."""
    ref_R = np.asarray(ref_R, dtype=np.float64).reshape(-1, 3, 3)
    ref_C = np.asarray(ref_C, dtype=np.float64).reshape(-1, 3)
    if len(ref_C) != len(est_C):
        raise ValueError(f"{len(ref_C)} reference poses but {len(est_C)} estimated poses")
    sim = align(np.asarray(est_C, dtype=np.float64).reshape(-1, 3), ref_C, alignment)
    est_R, est_C = sim.apply_c2w(np.asarray(est_R, dtype=np.float64).reshape(-1, 3, 3), est_C)
    i, j = rpe_pairs(ref_C if pairs_from_reference else est_C, delta, delta_unit, all_pairs=all_pairs,
                     rel_tol=rel_tol)
    if len(i) == 0:
        raise ValueError(f"delta = {delta} ({delta_unit}) gives no pose pair among {len(ref_C)} poses")
    # E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j).  With B_k = P_k Q_k^T (per pose): R(E) is conjugate to B_i^T B_j, and
    # ||t(E)|| = ||P_i^T dP - Q_i^T dQ|| = ||B_i^T dP - dQ|| for the centre differences dP, dQ of the pair.
    B = est_R @ np.transpose(ref_R, (0, 2, 1))
    trans = _norm(np.einsum("nji,nj->ni", B[i], est_C[j] - est_C[i]) - (ref_C[j] - ref_C[i]))
    rot = relative_angle_deg(B[i], B[j])
    return RpeResult(i=i, j=j, trans=trans, rot_deg=rot, trans_stats=error_stats(trans), rot_stats=error_stats(rot),
                     alignment=sim)


def local_scales(ref_C: np.ndarray, est_C: np.ndarray, window: int = 20) -> np.ndarray:
    """Ratio of estimated to reference path length over consecutive windows of ``window`` poses."""
    if window < 2:
        raise ValueError(f"window={window} must be at least 2")
    ref_d = np.linalg.norm(np.diff(np.asarray(ref_C, dtype=np.float64), axis=0), axis=1)
    est_d = np.linalg.norm(np.diff(np.asarray(est_C, dtype=np.float64), axis=0), axis=1)
    n_win = len(ref_d) // (window - 1)
    if n_win == 0:
        return np.zeros(0)
    cut = n_win * (window - 1)
    L_ref = ref_d[:cut].reshape(n_win, window - 1).sum(axis=1)
    L_est = est_d[:cut].reshape(n_win, window - 1).sum(axis=1)
    ok = L_ref > 0
    return L_est[ok] / L_ref[ok]


def scale_drift_pct(ref_C: np.ndarray, est_C: np.ndarray, window: int = 20) -> float | None:
    """``100 (max s / min s - 1)`` over the local scales; None when fewer than two windows move."""
    s = local_scales(ref_C, est_C, window)
    s = s[s > 0]
    if len(s) < 2:
        return None
    return float(100.0 * (s.max() / s.min() - 1.0))


def focal_error_pct(f_est: float, width_est: int, f_ref: float, width_ref: int) -> float:
    """Absolute focal-length error in percent, after rescaling the estimate to the reference image width."""
    if f_ref <= 0 or width_est <= 0 or width_ref <= 0:
        raise ValueError("focal lengths and widths must be positive")
    return float(100.0 * abs(f_est * width_ref / width_est - f_ref) / f_ref)


def completeness(n_registered: int, n_frames: int) -> float:
    """Fraction of frames registered (0 when there are no frames)."""
    return float(n_registered) / n_frames if n_frames > 0 else 0.0


def rms_radius(C: np.ndarray) -> float:
    """RMS distance of points (N, 3) from their centroid."""
    C = np.asarray(C, dtype=np.float64).reshape(-1, 3)
    return float(np.sqrt(np.mean(np.sum((C - C.mean(axis=0)) ** 2, axis=1)))) if len(C) else 0.0


def penalised_ate(errors: np.ndarray, n_total: int, penalty_error: float) -> float:
    """RMSE over ``n_total`` frames: ``errors`` for registered ones, ``penalty_error`` for the rest."""
    errors = np.asarray(errors, dtype=np.float64).reshape(-1)
    if n_total <= 0:
        raise ValueError("penalised ATE needs at least one frame")
    if len(errors) > n_total:
        raise ValueError(f"{len(errors)} errors for {n_total} frames")
    missing = n_total - len(errors)
    return float(np.sqrt((np.sum(errors ** 2) + missing * penalty_error ** 2) / n_total))


def sample_pairs(n: int, max_pairs: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i != j) of ``n`` items, or ``max_pairs`` seeded random ones when there are more."""
    if n < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if n * (n - 1) <= max_pairs:
        i, j = np.nonzero(~np.eye(n, dtype=bool))
        return i.astype(np.int64), j.astype(np.int64)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, size=max_pairs)
    j = (i + rng.integers(1, n, size=max_pairs)) % n
    return i, j


def relative_pose_errors(ref_R: np.ndarray, ref_t: np.ndarray, est_R: np.ndarray, est_t: np.ndarray,
                         model: np.ndarray, i: np.ndarray, j: np.ndarray, *,
                         min_baseline: float = 0.0) -> np.ndarray:
    """COLMAP's relative pose error ``max(dR, dt)`` (degrees) for ordered pairs (i, j) of **world-to-camera** poses.

    ``model[k]`` is the model of frame k (-1: unregistered; then ``est_*[k]`` is
    ignored); pairs not in one common model score 180.  With ``A_k = Re_k^T Rg_k``
    the rotation error of (i, j) is the angle of ``A_i^T A_j`` and the relative
    translations ``R_j (C_i - C_j)`` compare as ``A_j (Cg_i - Cg_j)`` against
    ``Ce_i - Ce_j``, so only per-frame matrices are multiplied.
    """
    ref_R = np.asarray(ref_R, dtype=np.float64).reshape(-1, 3, 3)
    est_R = np.asarray(est_R, dtype=np.float64).reshape(-1, 3, 3)
    model = np.asarray(model)
    same = (model[i] >= 0) & (model[i] == model[j])
    i, j = i[same], j[same]
    errors = np.full(len(same), 180.0)
    if len(i) == 0:
        return errors
    A = np.transpose(est_R, (0, 2, 1)) @ ref_R
    Aj = A[j]
    dR = relative_angle_deg(A[i], Aj)
    Cg = -np.einsum("nji,nj->ni", ref_R, np.asarray(ref_t, dtype=np.float64).reshape(-1, 3))
    Ce = -np.einsum("nji,nj->ni", est_R, np.asarray(est_t, dtype=np.float64).reshape(-1, 3))
    g = np.einsum("nij,nj->ni", Aj, Cg[i] - Cg[j])
    e = Ce[i] - Ce[j]
    dt = vector_angle_deg(g, e)
    dt = np.where(np.einsum("ni,ni->n", e, e) > 0, dt, 180.0)
    dt = np.where(_norm(g) < min_baseline, 0.0, dt)
    errors[same] = np.maximum(dR, dt)
    return errors


def pose_auc(errors: np.ndarray, thresholds: np.ndarray | list[float]) -> np.ndarray:
    """AUC (percent) of the recall-vs-error curve up to each threshold, as COLMAP's benchmark computes it.

    The curve joins ``(0, 0)`` and the sorted errors ``(e_k, k/n)`` by straight
    lines and stays flat after the last error below the threshold.
    """
    e = np.sort(np.asarray(errors, dtype=np.float64).reshape(-1))
    if len(e) == 0:
        raise ValueError("no errors to evaluate")
    thresholds = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if np.any(thresholds <= 0):
        raise ValueError("AUC thresholds must be positive")
    x = np.concatenate([[0.0], e])
    r = np.arange(len(x), dtype=np.float64) / len(e)
    # cumulative trapezoid area up to each curve point
    area = np.concatenate([[0.0], np.cumsum(np.diff(x) * (r[1:] + r[:-1]) / 2.0)])
    last = np.searchsorted(x, thresholds, side="right") - 1  # last curve point at or below each threshold
    total = area[last] + r[last] * (thresholds - x[last])
    return 100.0 * total / thresholds
