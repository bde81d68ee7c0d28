"""Accuracy of a reconstruction against a synthetic sequence's ground truth."""

from __future__ import annotations

import numpy as np

from metrics.align import umeyama
from wildbench.core.colmap_model import model_poses
from wildbench.core.geometry import camera_centers
from wildbench.core.sequence import Sequence


def ate_pct(rec, seq: Sequence) -> tuple[float, int]:
    """Sim(3)-aligned ATE RMSE in % of the ground-truth path length, and the number of registered frames."""
    poses = model_poses(rec, seq)
    gt = seq.groundtruth()
    C_gt = camera_centers(gt.R, gt.t)
    est = poses.centers
    ref = C_gt[poses.frame_indices]
    err = np.linalg.norm(umeyama(est, ref, with_scale=True).apply_points(est) - ref, axis=1)
    path = np.linalg.norm(np.diff(C_gt, axis=0), axis=1).sum()
    return 100.0 * float(np.sqrt(np.mean(err**2))) / path, len(poses)
