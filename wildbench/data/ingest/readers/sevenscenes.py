"""Microsoft 7-Scenes: ``frame-NNNNNN.color.{png,jpg}``, ``.depth.png``, ``.pose.txt``.

Accepts the original layout (all files of a ``seq-XX`` folder together) and
the split one (``rgb/``, ``depth/``, ``pose/``, optional ``camera-intrinsics.txt``).
The poses are 4x4 camera-to-world matrices **of the depth camera**
(KinectFusion), not of the colour camera, which is a separate sensor a few cm
away; ``sequence.json`` says so, and no colour intrinsics are claimed (the
depth camera's are recorded under ``extra``).  Depth is the raw sensor depth
in millimetres (0 and 65535 = none), written as float32 metres (NaN = none);
it is in the depth camera's image, not registered to the colour image.
7-Scenes has no timestamps: frame ``i`` is at ``i / fps`` (30 Hz Kinect).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.data.ingest.readers.common import (Item, ReaderConfig, c2w_matrices_to_w2c, image_size, select,
                                             write_frames)
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Sequence

DEFAULT_FPS = 30.0
#: The depth camera's pinhole as 7-Scenes documents it (used when camera-intrinsics.txt is absent).
DEPTH_CAMERA = {"fx": 585.0, "fy": 585.0, "cx": 320.0, "cy": 240.0}
INVALID_DEPTH = (0, 65535)
_COLOR = re.compile(r"^frame-(\d+)\.color\.(png|jpg|jpeg)$", re.IGNORECASE)


def _folder(path: Path, sub: str) -> Path:
    return path / sub if (path / sub).is_dir() else path


def read_pose(file: Path) -> np.ndarray:
    """A 4x4 matrix file (camera-to-world)."""
    if not file.is_file():
        raise InputError(file, "missing pose")
    try:
        M = np.loadtxt(file, dtype=np.float64)
    except ValueError as exc:
        raise InputError(file, f"not a 4x4 matrix ({exc})") from None
    if M.shape != (4, 4):
        raise InputError(file, f"expected a 4x4 matrix, got shape {M.shape}")
    return M


def read_depth_mm(file: Path) -> np.ndarray:
    """16-bit millimetre depth PNG -> float32 metres, NaN where invalid."""
    import cv2

    if not file.is_file():
        raise InputError(file, "missing depth image (import with --no-depth)")
    raw = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise InputError(file, "unreadable depth image (expected a 16-bit single-channel PNG)")
    depth = raw.astype(np.float32) / 1000.0
    depth[np.isin(raw, INVALID_DEPTH)] = np.nan
    return depth


def read_7scenes(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
                 progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A 7-Scenes sequence folder into a sequence folder with ground truth and sensor depth."""
    path, out = Path(path), Path(out)
    rgb_dir, depth_dir, pose_dir = _folder(path, "rgb"), _folder(path, "depth"), _folder(path, "pose")
    if not rgb_dir.is_dir():
        raise InputError(path, "no such folder")
    found = sorted(((int(m.group(1)), p) for p in rgb_dir.iterdir() if (m := _COLOR.match(p.name))))
    if not found:
        raise InputError(rgb_dir, "no frame-NNNNNN.color.png/jpg images (not a 7-Scenes sequence?)")
    keep = select(len(found), config)
    if not keep:
        raise InputError(rgb_dir, "no frames selected")
    width, height = image_size(found[keep[0]][1])
    fps = config.fps or DEFAULT_FPS

    intr_file = path / "camera-intrinsics.txt"
    depth_camera = dict(DEPTH_CAMERA)
    if intr_file.is_file():
        try:
            K = np.loadtxt(intr_file).reshape(3, 3)
        except ValueError as exc:
            raise InputError(intr_file, f"not a 3x3 matrix ({exc})") from None
        depth_camera = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}

    items = []
    skipped = []
    for index, image in (found[i] for i in keep):
        stem = f"frame-{index:06d}"
        M = read_pose(pose_dir / f"{stem}.pose.txt")
        pose = None
        if np.all(np.isfinite(M)):
            R, t = c2w_matrices_to_w2c(M[None])
            pose = (R[0], t[0])
        else:
            skipped.append(index)
        depth_file = depth_dir / f"{stem}.depth.png"
        items.append(Item(timestamp=index / fps, image_file=image, pose_w2c=pose,
                          depth=(lambda f=depth_file: read_depth_mm(f)) if config.depth else None))
    extra = {"dataset": "Microsoft 7-Scenes",
             "poses_of": "depth camera (KinectFusion camera-to-world), not the colour camera: expect a small "
                         "constant offset in colour-only ATE (use Sim(3) alignment)",
             "depth": "raw Kinect sensor depth of the depth camera (mm -> m; 0 and 65535 = none), "
                      "not registered to the colour image" if config.depth else None,
             "depth_camera_intrinsics": depth_camera,
             "colour_intrinsics": "not given by 7-Scenes (a separate sensor, focal about 525 px)",
             "timestamps": f"synthetic: frame index / {fps:g}",
             "frames_without_pose": skipped}
    return write_frames(out, items, total=len(items), name=config.name or out.name, source=str(path),
                        fps=fps / config.stride, width=width, height=height, intrinsics=None, extra=extra,
                        progress=progress, overwrite=overwrite, override=config.intrinsics)
