"""TartanAir: ``image_left/NNNNNN_left.png``, ``depth_left/NNNNNN_left_depth.npy``, ``pose_left.txt``.

Poses are ``tx ty tz qx qy qz qw`` camera-to-world of an NED camera body
(x forward, y right, z down); they are converted to OpenCV camera axes in
:func:`wildbench.core.geometry.ned_c2w_to_w2c`, keeping TartanAir's NED world.
The camera is the fixed pinhole fx = fy = 320, cx = 320, cy = 240 at 640x480.
TartanAir has no timestamps: frame ``i`` is at ``i / fps``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import ned_c2w_to_w2c
from wildbench.data.ingest.config import natural_key
from wildbench.data.ingest.readers.common import (Item, ReaderConfig, floats, image_size, read_numbered_list, select,
                                             write_frames)
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence

FX = FY = 320.0
CX, CY = 320.0, 240.0
DEFAULT_FPS = 10.0


def read_tartanair(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
                   progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A TartanAir trajectory folder (e.g. ``abandonedfactory/Easy/P000``) into a sequence folder."""
    path, out = Path(path), Path(out)
    image_dir = path / "image_left"
    if not image_dir.is_dir():
        raise InputError(image_dir, "missing (not a TartanAir trajectory folder?)")
    files = sorted((p for p in image_dir.iterdir() if p.suffix.lower() == ".png"), key=lambda p: natural_key(p.name))
    if not files:
        raise InputError(image_dir, "no PNG images")
    pose_file = path / "pose_left.txt"
    poses = None
    if pose_file.is_file():
        rows, numbers = read_numbered_list(pose_file, 7)
        values = floats(pose_file, rows, slice(0, 7))
        if len(values) != len(files):
            raise InputError(pose_file, f"{len(values)} poses for {len(files)} images")
        norms = np.linalg.norm(values[:, 3:7], axis=1)
        if np.any(np.abs(norms - 1) > 1e-3):
            bad = int(np.argmax(np.abs(norms - 1) > 1e-3))
            raise InputError(pose_file, f"line {numbers[bad]}: quaternion norm {norms[bad]:.6f} is not 1")
        poses = ned_c2w_to_w2c(values[:, :3], values[:, 3:7] / norms[:, None])
    keep = select(len(files), config)
    if not keep:
        raise InputError(image_dir, "no frames selected")
    width, height = image_size(files[keep[0]])
    fps = config.fps or DEFAULT_FPS
    depth_dir = path / "depth_left"

    def depth_loader(image: Path):
        file = depth_dir / f"{image.stem}_depth.npy"

        def load() -> np.ndarray:
            if not file.is_file():
                raise InputError(file, "missing depth (import with --no-depth)")
            try:
                depth = np.load(file, allow_pickle=False).astype(np.float32)
            except (OSError, ValueError) as exc:
                raise InputError(file, f"unreadable depth ({exc})") from None
            if depth.shape != (height, width):
                raise InputError(file, f"depth is {depth.shape}, expected ({height}, {width})")
            return depth
        return load

    with_depth = config.depth and depth_dir.is_dir()
    items = (Item(timestamp=i / fps, image_file=files[i],
                  pose_w2c=None if poses is None else (poses[0][i], poses[1][i]),
                  depth=depth_loader(files[i]) if with_depth else None) for i in keep)
    intrinsics = Intrinsics.pinhole(fx=FX, fy=FY, cx=CX, cy=CY, width=640, height=480).scaled(width, height)
    extra = {"dataset": "TartanAir", "poses_of": "left camera (NED body converted to OpenCV axes; NED world kept)",
             "timestamps": f"synthetic: frame index / {fps:g}",
             "depth": "rendered depth in metres" if with_depth else None}
    return write_frames(out, items, total=len(keep), name=config.name or out.name, source=str(path),
                        fps=fps / config.stride, width=width, height=height, intrinsics=intrinsics, extra=extra,
                        progress=progress, overwrite=overwrite, override=config.intrinsics)
