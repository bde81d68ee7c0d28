"""The evaluation protocol shared by the PSNR proxy (:mod:`metrics.psnr`) and the nerfstudio export (numpy only).

Segments of ``segment_frames`` frames, nerfstudio's interval hold-out rule,
and the poses of unregistered frames (identity, the paper's penalty, or the
first registered pose).  Poses come from the run's largest model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from wildbench.core.sequence import Intrinsics, Sequence

Unregistered = Literal["identity", "first"]


@dataclass(kw_only=True)
class FramePoses:
    """A world-to-camera pose and camera for every frame of a sequence."""

    R: np.ndarray  # (N, 3, 3)
    t: np.ndarray  # (N, 3)
    intrinsics: list[Intrinsics]  # one per frame
    registered: np.ndarray  # (N,) bool


def segment_bounds(n_frames: int, segment_frames: int = 500, min_segment_frames: int = 50) -> list[tuple[int, int]]:
    """``[start, stop)`` of each segment; a short trailing remainder joins the previous segment."""
    bounds = [(s, min(s + segment_frames, n_frames)) for s in range(0, n_frames, segment_frames)]
    if len(bounds) > 1 and bounds[-1][1] - bounds[-1][0] < min_segment_frames:
        last = bounds.pop()
        bounds[-1] = (bounds[-1][0], last[1])
    return bounds


def holdout_mask(n_frames: int, eval_interval: int = 8) -> np.ndarray:
    """nerfstudio's interval split: True for held-out (eval) frames, ``i % eval_interval == 0``."""
    return np.arange(n_frames) % eval_interval == 0


def fill_unregistered(n_frames: int, frame_indices: np.ndarray, R: np.ndarray, t: np.ndarray,
                      intrinsics: list[Intrinsics], mode: Unregistered = "identity") -> FramePoses:
    """Poses for all ``n_frames`` from the registered ones (``frame_indices`` sorted, with their cameras).

    ``identity``: unregistered frames get ``R = I, t = 0``; ``first``: the first registered frame's pose.
    Unregistered frames use the first registered frame's camera.
    """
    frame_indices = np.asarray(frame_indices, dtype=np.int64)
    if len(frame_indices) == 0:
        raise ValueError("no registered frame")
    out_R = np.tile(np.eye(3), (n_frames, 1, 1))
    out_t = np.zeros((n_frames, 3))
    if mode == "first":
        out_R[:], out_t[:] = R[0], t[0]
    out_R[frame_indices], out_t[frame_indices] = R, t
    cams = [intrinsics[0]] * n_frames
    for k, i in enumerate(frame_indices):
        cams[int(i)] = intrinsics[k]
    registered = np.zeros(n_frames, dtype=bool)
    registered[frame_indices] = True
    return FramePoses(R=out_R, t=out_t, intrinsics=cams, registered=registered)


def run_frame_poses(run_dir: str | Path, sequence: Sequence, mode: Unregistered = "identity") -> FramePoses | None:
    """Per-frame poses of a run folder's largest model (None when nothing is registered)."""
    from wildbench.core.colmap_model import camera_to_intrinsics, image_name, read_reconstruction
    from wildbench.core.run import RunFolder

    run = RunFolder(run_dir)
    dirs = run.model_dirs()
    if run.result.status != "ok" or not dirs:
        return None
    rec = read_reconstruction(dirs[0])
    index_of = {image_name(sequence, i): i for i in range(len(sequence))}
    rows = []
    for image in rec.images.values():
        if image.has_pose and image.name in index_of:
            pose = image.cam_from_world()
            rows.append((index_of[image.name], pose.rotation.matrix(), np.asarray(pose.translation),
                         camera_to_intrinsics(rec.cameras[image.camera_id])))
    if not rows:
        return None
    rows.sort(key=lambda r: r[0])
    return fill_unregistered(len(sequence), np.array([r[0] for r in rows]), np.stack([r[1] for r in rows]),
                             np.stack([r[2] for r in rows]), [r[3] for r in rows], mode)
