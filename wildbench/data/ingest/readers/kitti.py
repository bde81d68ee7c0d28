"""KITTI odometry: ``sequences/NN/{image_0..3, calib.txt, times.txt}`` and ``poses/NN.txt``.

Poses (sequences 00-10) are 3x4 camera-to-world matrices of the rectified
left grey camera (cam 0) in the frame of its first pose, OpenCV axes.  The
other rectified cameras share its rotation and are offset by
``K^-1 P_i[:, 3]``, which is applied for ``camera`` 1-3.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.data.ingest.config import natural_key
from wildbench.data.ingest.readers.common import (Item, ReaderConfig, c2w_matrices_to_w2c, floats, image_size, read_list,
                                             select, write_frames)
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """calib.txt: ``P0: 12 numbers`` ... as 3x4 matrices."""
    if not path.is_file():
        raise InputError(path, "missing calibration")
    out = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if ":" not in line:
            continue
        key, values = line.split(":", 1)
        try:
            nums = [float(v) for v in values.split()]
        except ValueError:
            raise InputError(path, f"line {number}: not a number") from None
        if len(nums) == 12:
            out[key.strip()] = np.array(nums).reshape(3, 4)
    return out


def _find_poses(path: Path) -> Path | None:
    for candidate in (path / "poses.txt", path.parent.parent / "poses" / f"{path.name}.txt",
                      path.parent / "poses" / f"{path.name}.txt"):
        if candidate.is_file():
            return candidate
    return None


def read_kitti(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
               progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A KITTI odometry sequence folder into a sequence folder."""
    path, out = Path(path), Path(out)
    if config.camera not in (0, 1, 2, 3):
        raise InputError(None, f"KITTI camera must be 0-3, got {config.camera}")
    image_dir = path / f"image_{config.camera}"
    if not image_dir.is_dir():
        raise InputError(image_dir, "missing image folder (not a KITTI odometry sequence?)")
    files = sorted((p for p in image_dir.iterdir() if p.suffix.lower() == ".png"), key=lambda p: natural_key(p.name))
    if not files:
        raise InputError(image_dir, "no PNG images")
    times_file = path / "times.txt"
    stamps = floats(times_file, read_list(times_file, 1), slice(0, 1))[:, 0]
    if len(stamps) != len(files):
        raise InputError(times_file, f"{len(stamps)} timestamps for {len(files)} images in {image_dir.name}")
    calib = read_calib(path / "calib.txt")
    P = calib.get(f"P{config.camera}")
    if P is None:
        raise InputError(path / "calib.txt", f"no P{config.camera} line")
    K = P[:, :3]
    offset = np.linalg.solve(K, P[:, 3])  # x_cam_i = x_cam0 + offset
    keep = select(len(files), config)
    if not keep:
        raise InputError(image_dir, "no frames selected")
    width, height = image_size(files[keep[0]])

    poses_file = config.poses or _find_poses(path)
    poses = None
    if poses_file is not None:
        rows = read_list(Path(poses_file), 12)
        M = floats(Path(poses_file), rows, slice(0, 12)).reshape(-1, 3, 4)
        if len(M) != len(files):
            raise InputError(poses_file, f"{len(M)} poses for {len(files)} images")
        R, t = c2w_matrices_to_w2c(M)  # camera-to-world of cam 0 -> world-to-camera
        t = t + offset
        poses = [(R[i], t[i]) for i in keep]
    intrinsics = Intrinsics.pinhole(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], width=width, height=height)
    items = (Item(timestamp=float(stamps[i]), image_file=files[i], pose_w2c=None if poses is None else poses[n])
             for n, i in enumerate(keep))
    extra = {"dataset": "KITTI odometry", "camera": config.camera,
             "poses_of": f"rectified camera {config.camera} (cam 0 poses offset by {offset.tolist()})"
             if poses is not None else None, "poses_file": None if poses_file is None else str(poses_file)}
    fps = float(1.0 / np.median(np.diff(stamps[keep]))) if len(keep) > 1 else 10.0
    return write_frames(out, items, total=len(keep), name=config.name or out.name, source=str(path), fps=fps,
                        width=width, height=height, intrinsics=intrinsics, extra=extra, progress=progress,
                        overwrite=overwrite, override=config.intrinsics)
