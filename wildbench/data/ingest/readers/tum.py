"""TUM RGB-D (``rgbd_dataset_freiburgN_*``): rgb.txt, depth.txt, groundtruth.txt.

Ground truth (motion capture, ~100 Hz, camera-to-world of the colour camera's
optical frame) is interpolated to the colour timestamps; frames outside it, or
inside a gap of more than ``MAX_GT_GAP`` seconds, have no pose.  Depth
(16-bit PNG, 5000 units per metre, 0 = none; registered to the colour image)
is matched to each colour frame by nearest timestamp within ``MAX_DEPTH_DT``.
Freiburg 1/2 images are undistorted by default (their 5-parameter distortion
has a k3 that COLMAP's OPENCV model cannot hold); freiburg 3 is already undistorted.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.data.ingest.readers.common import (Item, ReaderConfig, floats, image_size, interpolate_poses, read_list,
                                             select, undistort_maps, write_frames)
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.core.trajectory import associate, read_tum

#: fx fy cx cy k1 k2 p1 p2 k3 of the colour cameras, from the TUM RGB-D web page.
CALIBRATION = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3, 0.2624, -0.9531, -0.0054, 0.0026, 1.1633),
    "freiburg2": (520.9, 521.0, 325.1, 249.7, 0.2312, -0.7849, -0.0033, -0.0001, 0.9172),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, 0.0, 0.0, 0.0, 0.0, 0.0),
}
DEPTH_SCALE = 5000.0
MAX_GT_GAP = 0.1
MAX_DEPTH_DT = 0.02


def _calibration(path: Path) -> tuple[float, ...] | None:
    match = re.search(r"freiburg([123])", str(path.resolve()))
    return CALIBRATION[f"freiburg{match.group(1)}"] if match else None


def read_tum_rgbd(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
                  progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A TUM RGB-D sequence folder into a sequence folder."""
    import cv2

    path, out = Path(path), Path(out)
    rgb_list = path / "rgb.txt"
    rows = read_list(rgb_list, 2)
    stamps = floats(rgb_list, rows, slice(0, 1))[:, 0]
    files = [path / r[1] for r in rows]
    keep = select(len(rows), config)
    if not keep:
        raise InputError(rgb_list, "no frames selected")
    width, height = image_size(files[keep[0]])

    poses = None
    gt_file = path / "groundtruth.txt"
    if gt_file.is_file():
        gt = read_tum(gt_file)
        valid, R, t = interpolate_poses(gt.timestamps, gt.R, gt.t, stamps[keep], MAX_GT_GAP)
        poses = [(R[i], t[i]) if valid[i] else None for i in range(len(keep))]

    depth_for: dict[int, Path] = {}
    depth_list = path / "depth.txt"
    if config.depth and depth_list.is_file():
        drows = read_list(depth_list, 2)
        dstamps = floats(depth_list, drows, slice(0, 1))[:, 0]
        i_d, i_rgb = associate(dstamps, stamps[keep], MAX_DEPTH_DT)
        depth_for = {int(j): path / drows[int(i)][1] for i, j in zip(i_d, i_rgb)}

    calib = _calibration(path)
    intrinsics, maps, coeffs = None, None, None
    if calib is not None:
        intrinsics = Intrinsics.pinhole(fx=calib[0], fy=calib[1], cx=calib[2], cy=calib[3], width=640, height=480)
        coeffs = np.array(calib[4:])
        intrinsics = intrinsics.scaled(width, height)
        undistort = config.undistort if config.undistort is not None else bool(np.any(coeffs != 0))
        if undistort and np.any(coeffs != 0):
            maps = undistort_maps(intrinsics, coeffs)
        elif np.any(coeffs != 0):
            raise InputError(path, "this camera's distortion has k3 != 0, which COLMAP's OPENCV model cannot "
                                   "hold: import it undistorted (drop --keep-distortion)")

    def depth_loader(file: Path):
        def load() -> np.ndarray:
            raw = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
            if raw is None or raw.dtype != np.uint16:
                raise InputError(file, "unreadable depth image (expected 16-bit PNG)")
            depth = raw.astype(np.float32) / DEPTH_SCALE
            depth[raw == 0] = np.nan
            return depth
        return load

    items = (Item(timestamp=float(stamps[i]), image_file=files[i],
                  pose_w2c=None if poses is None else poses[n],
                  depth=depth_loader(depth_for[n]) if n in depth_for else None)
             for n, i in enumerate(keep))
    extra = {"dataset": "TUM RGB-D", "poses_of": "colour camera (motion capture, interpolated to image times)",
             "calibration": None if calib is None else {"fx_fy_cx_cy": calib[:4], "k1_k2_p1_p2_k3": calib[4:]},
             "undistorted": maps is not None,
             "depth": "sensor depth registered to the colour image, 5000 units/m, matched by nearest timestamp"
             if depth_for else None}
    if calib is None:
        extra["note"] = "no freiburg1/2/3 in the path: camera calibration unknown"
    if config.depth and depth_for and len(depth_for) < len(keep):
        raise InputError(depth_list, f"only {len(depth_for)} of {len(keep)} frames have a depth image within "
                                     f"{MAX_DEPTH_DT} s; import with --no-depth")
    fps = float(1.0 / np.median(np.diff(stamps))) if len(stamps) > 1 else 30.0
    return write_frames(out, items, total=len(keep), name=config.name or out.name, source=str(path), fps=fps,
                        width=width, height=height, intrinsics=intrinsics, extra=extra, maps=maps,
                        progress=progress, overwrite=overwrite,
                        override=config.intrinsics)
