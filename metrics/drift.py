"""End-to-start drift of a trajectory that returns to its start (loop closure).

On a loop that closes, the first and the last frame are (nearly) at the same place.  A VO that drifts puts
them apart; a loop closure that works brings them back together.  The *end-to-start drift* is the error of
the **relative position of the last frame with respect to the first**:

    e = || s R (C_est_last - C_est_first) - (C_ref_last - C_ref_first) ||

with ``(s, R)`` the scale and rotation of the Sim(3) Umeyama alignment of **all** matched camera centres
(the ATE's alignment; only scale and orientation are needed, and the whole trajectory gives them robustly:
an alignment of the first few metres alone is nearly degenerate on a straight start and its scale moves
when a pose-graph optimisation redistributes scale along the loop).  Reported in metres and in percent of the
reference path length, with the angle of the relative-rotation error
``angle((R_ref_first^T R_ref_last)^T (R_est_first^T R_est_last))`` (alignment-free).

Unlike the Sim(3) ATE, which spreads an open gap over the whole trajectory (both ends off by about half of
it), this figure is the gap itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from metrics.accuracy import relative_angle_deg
from metrics.align import umeyama


@dataclass(kw_only=True, frozen=True)
class DriftResult:
    error_m: float  # relative-position error of the last frame w.r.t. the first, reference units
    error_pct: float  # 100 * error_m / reference path length
    rot_error_deg: float  # angle of the first-to-last relative-rotation error
    path_length: float  # reference path length
    ref_gap: float  # ||C_ref_last - C_ref_first|| (about 0 on a loop that closes)

    def as_dict(self) -> dict[str, float]:
        return {"end_to_start_drift_m": self.error_m, "end_to_start_drift_pct": self.error_pct,
                "end_to_start_rot_deg": self.rot_error_deg}


def end_to_start_drift(ref_R: np.ndarray, ref_C: np.ndarray, est_R: np.ndarray, est_C: np.ndarray) -> DriftResult:
    """End-to-start drift of matched camera-to-world poses ``(R_c2w (N, 3, 3), C (N, 3))`` in time order.

    See the module doc.  The first and last *matched* poses are used: pass the whole sequence's frames for
    the figure to mean "end to start".
    """
    ref_R, est_R = np.asarray(ref_R, dtype=np.float64), np.asarray(est_R, dtype=np.float64)
    ref_C, est_C = np.asarray(ref_C, dtype=np.float64), np.asarray(est_C, dtype=np.float64)
    if ref_C.shape != est_C.shape or len(ref_C) < 3:
        raise ValueError(f"need >= 3 matched poses, got {len(ref_C)} reference and {len(est_C)} estimated")
    sim = umeyama(est_C, ref_C, with_scale=True)
    d_est = sim.s * sim.R @ (est_C[-1] - est_C[0])
    d_ref = ref_C[-1] - ref_C[0]
    err = float(np.linalg.norm(d_est - d_ref))
    length = float(np.linalg.norm(np.diff(ref_C, axis=0), axis=1).sum())
    rel_ref = ref_R[0].T @ ref_R[-1]
    rel_est = est_R[0].T @ est_R[-1]
    return DriftResult(error_m=err, error_pct=100.0 * err / max(length, 1e-12),
                       rot_error_deg=float(relative_angle_deg(rel_ref[None], rel_est[None])[0]),
                       path_length=length, ref_gap=float(np.linalg.norm(d_ref)))
