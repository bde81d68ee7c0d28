"""GPS ATE: a model's camera centres against the sequence's per-frame GPS positions (local ENU, metres).

The model's world frame is arbitrary (any rotation, scale and origin; it has no notion of "up"), so it is
brought into ENU by a 3D similarity: Sim(3) Umeyama on the frames that are both in the model and in
``gps.csv``.  The error is the RMSE of the 3D residuals, in metres; ``horizontal`` keeps the east and north
parts of the same residuals only (GPS heights are typically 1.5-3x worse than its horizontal positions).
GPS noise bounds the figure from below: a perfect model scores about the track's own RMS error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wildbench.core.alignment import AlignmentError, Similarity, umeyama
from wildbench.core.gps import FrameGps

#: Fewest common frames for the alignment (a Sim(3) has 7 degrees of freedom).
MIN_FRAMES = 3


@dataclass(kw_only=True, frozen=True)
class GpsAte:
    rmse_m: float
    #: 100 rmse / path_length_m (None for a path of length 0).
    pct_path: float | None
    n_frames: int
    #: Length of the GPS path through the common frames, in frame order (GPS noise lengthens it).
    path_length_m: float
    #: Metres per model unit of the alignment.
    scale: float
    horizontal: bool


def common_frames(frame_indices: np.ndarray, gps: FrameGps) -> tuple[np.ndarray, np.ndarray]:
    """Indices into the model's frames and into ``gps`` of the frames both have, in frame order."""
    _, i_model, i_gps = np.intersect1d(np.asarray(frame_indices, dtype=np.int64), gps.frame_indices,
                                       return_indices=True)
    return i_model, i_gps


@dataclass(kw_only=True, frozen=True)
class GpsAlignment:
    """The Sim(3) taking a model's camera centres into the GPS track's ENU frame (metres), and the frames it
    was fitted on."""

    sim: Similarity
    #: Indices into the model's frames and into the FrameGps of the common frames, in frame order.
    i_model: np.ndarray
    i_gps: np.ndarray


def gps_alignment(frame_indices: np.ndarray, centres: np.ndarray, gps: FrameGps) -> GpsAlignment:
    """Sim(3) Umeyama of camera ``centres`` (N, 3) of frames ``frame_indices`` onto their GPS positions; the
    alignment :func:`gps_ate` scores (and report plots draw with).  AlignmentError when it cannot align."""
    i_model, i_gps = common_frames(frame_indices, gps)
    if len(i_model) < MIN_FRAMES:
        raise AlignmentError(f"GPS ATE needs at least {MIN_FRAMES} frames with both a pose and a GPS position, "
                             f"got {len(i_model)}")
    sim = umeyama(np.asarray(centres, dtype=np.float64)[i_model], gps.enu[i_gps], with_scale=True)
    return GpsAlignment(sim=sim, i_model=i_model, i_gps=i_gps)


def gps_ate(frame_indices: np.ndarray, centres: np.ndarray, gps: FrameGps, *, horizontal: bool = False) -> GpsAte:
    """GPS ATE of camera ``centres`` (N, 3) of frames ``frame_indices``; AlignmentError when it cannot align."""
    fit = gps_alignment(frame_indices, centres, gps)
    ref = gps.enu[fit.i_gps]
    residual = ref - fit.sim.apply_points(np.asarray(centres, dtype=np.float64)[fit.i_model])
    if horizontal:
        residual = residual[:, :2]
    rmse = float(np.sqrt(np.mean(np.einsum("ni,ni->n", residual, residual))))
    length = float(np.linalg.norm(np.diff(ref, axis=0), axis=1).sum())
    return GpsAte(rmse_m=rmse, pct_path=100.0 * rmse / length if length > 0 else None, n_frames=int(len(fit.i_model)),
                  path_length_m=length, scale=fit.sim.s, horizontal=horizontal)
