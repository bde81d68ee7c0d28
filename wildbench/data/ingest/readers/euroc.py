"""EuRoC MAV (ASL format): ``mav0/cam0`` with its calibration, ground truth from
``mav0/state_groundtruth_estimate0``.

The ground truth is the pose of the body (IMU) frame in the world, ``w x y z``
quaternions, at 200 Hz; cam0's pose is ``T_world_body @ T_body_cam0`` with
``T_BS`` of ``cam0/sensor.yaml``, interpolated to the image timestamps
(nanoseconds, written as seconds).  Images keep their radial-tangential
distortion by default (COLMAP ``OPENCV``: fx fy cx cy k1 k2 p1 p2, exactly
EuRoC's model); ``undistort`` remaps them to ``PINHOLE`` with the same K.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import invert, quat_wxyz_to_xyzw, quat_xyzw_to_matrix
from wildbench.data.ingest.readers.common import (Item, ReaderConfig, floats, image_size, interpolate_poses, read_list,
                                             select, undistort_maps, write_frames)
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence

MAX_GT_GAP = 0.05


def read_sensor_yaml(path: Path) -> dict:
    """cam0/sensor.yaml: T_BS (4x4), intrinsics, distortion, resolution, rate."""
    import yaml

    if not path.is_file():
        raise InputError(path, "missing camera calibration")
    text = "\n".join(line for line in path.read_text().splitlines() if not line.startswith("%YAML"))
    try:
        data = yaml.safe_load(text)
        T_BS = np.array(data["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
        calib = {"T_BS": T_BS, "intrinsics": [float(v) for v in data["intrinsics"]],
                 "distortion_model": str(data.get("distortion_model", "radial-tangential")),
                 "distortion_coefficients": [float(v) for v in data["distortion_coefficients"]],
                 "resolution": [int(v) for v in data["resolution"]], "rate_hz": float(data.get("rate_hz", 20))}
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"cannot parse camera calibration ({exc})") from None
    if calib["distortion_model"] != "radial-tangential" or len(calib["distortion_coefficients"]) != 4:
        raise InputError(path, f"unsupported distortion {calib['distortion_model']} "
                               f"{calib['distortion_coefficients']} (expected radial-tangential k1 k2 p1 p2)")
    return calib


def read_euroc(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
               progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A EuRoC sequence (the folder holding ``mav0/``, or ``mav0`` itself) into a sequence folder."""
    path, out = Path(path), Path(out)
    mav = path / "mav0" if (path / "mav0").is_dir() else path
    cam = mav / "cam0"
    if not cam.is_dir():
        raise InputError(path, "not a EuRoC sequence (no mav0/cam0)")
    calib = read_sensor_yaml(cam / "sensor.yaml")
    data_csv = cam / "data.csv"
    rows = read_list(data_csv, 2)
    ns = np.array([int(r[0]) for r in rows], dtype=np.int64)
    files = [cam / "data" / r[1] for r in rows]
    keep = select(len(rows), config)
    if not keep:
        raise InputError(data_csv, "no frames selected")
    width, height = image_size(files[keep[0]])
    if [width, height] != calib["resolution"]:
        raise InputError(files[keep[0]], f"image is {width}x{height}, sensor.yaml says {calib['resolution']}")
    stamps = ns * 1e-9

    poses = None
    gt_csv = mav / "state_groundtruth_estimate0" / "data.csv"
    if gt_csv.is_file():
        gt_rows = read_list(gt_csv, 8)
        gt_ns = np.array([int(r[0]) for r in gt_rows], dtype=np.int64)
        values = floats(gt_csv, gt_rows, slice(1, 8))
        R_world_body = quat_xyzw_to_matrix(quat_wxyz_to_xyzw(values[:, 3:7]))
        T_bc = calib["T_BS"]
        R_c2w = R_world_body @ T_bc[:3, :3]
        C = values[:, 0:3] + np.einsum("nij,j->ni", R_world_body, T_bc[:3, 3])
        R_w2c, t_w2c = invert(R_c2w, C)
        valid, R, t = interpolate_poses(gt_ns * 1e-9, R_w2c, t_w2c, stamps[keep], MAX_GT_GAP)
        poses = [(R[i], t[i]) if valid[i] else None for i in range(len(keep))]

    fx, fy, cx, cy = calib["intrinsics"]
    k = calib["distortion_coefficients"]
    undistort = bool(config.undistort)
    if undistort:
        intrinsics = Intrinsics.pinhole(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)
        maps = undistort_maps(intrinsics, np.array(k))
    else:
        intrinsics = Intrinsics(model="OPENCV", width=width, height=height, params=(fx, fy, cx, cy, *k))
        maps = None
    items = (Item(timestamp=float(stamps[i]), image_file=files[i], pose_w2c=None if poses is None else poses[n])
             for n, i in enumerate(keep))
    extra = {"dataset": "EuRoC MAV", "camera": "cam0",
             "poses_of": "cam0 (state_groundtruth_estimate0 body pose composed with cam0 T_BS)"
             if poses is not None else None,
             "calibration": {"T_BS": calib["T_BS"], "intrinsics": calib["intrinsics"],
                             "distortion_model": calib["distortion_model"], "distortion_coefficients": k},
             "undistorted": undistort}
    return write_frames(out, items, total=len(keep), name=config.name or out.name, source=str(path),
                        fps=calib["rate_hz"] / config.stride, width=width, height=height, intrinsics=intrinsics,
                        extra=extra, maps=maps, progress=progress, overwrite=overwrite,
                        override=config.intrinsics)
