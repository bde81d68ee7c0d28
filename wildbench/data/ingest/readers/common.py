"""Shared pieces of the dataset readers: options, frame selection, pose interpolation, writing."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import invert
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter


@dataclass(kw_only=True, frozen=True)
class ReaderConfig:
    """Options every reader understands (some only apply to some formats)."""

    #: First frame (index into the dataset's frame list).
    first: int = 0
    #: Keep every ``stride``-th frame.
    stride: int = 1
    #: At most this many frames (None: all).
    max_frames: int | None = None
    #: Write sensor / rendered depth into ``depth/`` when the format has it.
    depth: bool = True
    #: Undistort images to PINHOLE (None: the format's default).
    undistort: bool | None = None
    #: Frame rate for formats without timestamps (TartanAir, 7-Scenes, COLMAP); None: the format's default.
    fps: float | None = None
    #: KITTI: camera 0-3 (0: left grey, 2: left colour).
    camera: int = 0
    #: COLMAP: the image folder (default: ``images/`` next to the model's parent folders).
    images: Path | None = None
    #: KITTI: the poses file (default: looked up beside the sequence).
    poses: Path | None = None
    #: Sequence name (default: the output folder's name).
    name: str | None = None
    #: PINHOLE ``(fx, fy, cx, cy)`` to record instead of the dataset's camera (e.g. 7-Scenes colour, f ~ 525).
    intrinsics: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.intrinsics is not None and (len(self.intrinsics) != 4 or min(self.intrinsics[:2]) <= 0):
            raise InputError(None, f"--intrinsics must be four numbers FX,FY,CX,CY with positive focal lengths, "
                                   f"got {self.intrinsics}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(None, f"--fps must be a positive number, got {self.fps}")
        if self.first < 0 or self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise InputError(None, f"bad frame selection first={self.first} stride={self.stride} "
                                   f"max_frames={self.max_frames}")


def select(n: int, config: ReaderConfig) -> list[int]:
    """Indices of the frames to keep out of ``n``."""
    keep = list(range(config.first, n, config.stride))
    return keep if config.max_frames is None else keep[:config.max_frames]


def read_list(path: Path, columns: int) -> list[list[str]]:
    """Whitespace/comma separated rows of a text list, ``#`` comments skipped; errors name the line."""
    return read_numbered_list(path, columns)[0]


def read_numbered_list(path: Path, columns: int) -> tuple[list[list[str]], list[int]]:
    """:func:`read_list` and each row's line of the file (1-based, comments and blank lines counted)."""
    if not path.is_file():
        raise InputError(path, "missing file")
    rows = []
    numbers = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < columns:
            raise InputError(path, f"line {number}: expected {columns} columns, got {len(parts)}")
        rows.append(parts)
        numbers.append(number)
    if not rows:
        raise InputError(path, "no entries")
    return rows, numbers


def floats(path: Path, rows: list[list[str]], columns: slice) -> np.ndarray:
    try:
        return np.array([[float(v) for v in row[columns]] for row in rows], dtype=np.float64)
    except ValueError as exc:
        raise InputError(path, f"not a number ({exc})") from None


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The nearest rotation to each (N, 3, 3) matrix (dataset files store rounded matrices)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64).reshape(-1, 3, 3))
    D = np.ones((len(U), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[:, None, :]) @ Vt


def c2w_matrices_to_w2c(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3|4, 4) camera-to-world matrices (OpenCV axes) to world-to-camera, rotations re-orthonormalised."""
    M = np.asarray(M, dtype=np.float64)
    return invert(orthonormalize(M[:, :3, :3]), M[:, :3, 3])


def interpolate_poses(t_gt: np.ndarray, R_w2c: np.ndarray, t_w2c: np.ndarray, t_query: np.ndarray,
                      max_gap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses at ``t_query`` by linear (centres) and spherical (rotations) interpolation.

    Returns ``(valid, R, t)``; a query outside the ground truth, or between two samples
    more than ``max_gap`` seconds apart, is invalid.
    """
    from scipy.spatial.transform import Rotation, Slerp

    t_gt = np.asarray(t_gt, dtype=np.float64)
    t_query = np.asarray(t_query, dtype=np.float64)
    R_c2w, C = invert(R_w2c, t_w2c)
    valid = (t_query >= t_gt[0]) & (t_query <= t_gt[-1])
    hi = np.clip(np.searchsorted(t_gt, t_query), 1, len(t_gt) - 1) if len(t_gt) > 1 else np.zeros(len(t_query), int)
    if len(t_gt) == 1:
        valid &= np.abs(t_query - t_gt[0]) < 1e-9
        Rq = np.repeat(R_c2w, len(t_query), axis=0)
        Cq = np.repeat(C, len(t_query), axis=0)
    else:
        lo = hi - 1
        valid &= (t_gt[hi] - t_gt[lo]) <= max_gap
        tq = np.clip(t_query, t_gt[0], t_gt[-1])
        w = ((tq - t_gt[lo]) / (t_gt[hi] - t_gt[lo]))[:, None]
        Cq = (1 - w) * C[lo] + w * C[hi]
        Rq = Slerp(t_gt, Rotation.from_matrix(R_c2w))(tq).as_matrix()
    R, t = invert(Rq, Cq)
    return valid, R, t


def undistort_maps(intrinsics: Intrinsics, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cv2 remap tables that undistort to the same pinhole K (OpenCV radial-tangential ``coeffs``)."""
    import cv2

    K = intrinsics.K()
    return cv2.initUndistortRectifyMap(K, np.asarray(coeffs, dtype=np.float64), None, K,
                                       (intrinsics.width, intrinsics.height), cv2.CV_32FC1)


def load_rgb(path: Path) -> np.ndarray:
    """An image file as RGB uint8; errors name the file."""
    from PIL import Image

    if not path.is_file():
        raise InputError(path, "missing image")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(path, f"unreadable or corrupt image ({exc})") from None


def image_size(path: Path) -> tuple[int, int]:
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise InputError(path, "missing image")
    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputError(path, f"unreadable or corrupt image ({exc})") from None


@dataclass(kw_only=True)
class Item:
    """One frame for :func:`write_frames`."""

    timestamp: float
    image_file: Path
    pose_w2c: tuple[np.ndarray, np.ndarray] | None = None
    depth: Any = None  # float32 (H, W) metres, or a callable returning it


def write_frames(out: Path, items: Iterable[Item], *, total: int, name: str, source: str, fps: float,
                 width: int, height: int, intrinsics: Intrinsics | None, extra: dict[str, Any],
                 maps: tuple[np.ndarray, np.ndarray] | None = None, progress: Progress = null_progress,
                 overwrite: bool = False, override: tuple[float, float, float, float] | None = None) -> Sequence:
    """Write a sequence folder; images are copied unless ``maps`` (undistortion) is given.

    ``override`` (``ReaderConfig.intrinsics``) replaces the intrinsics with a user-given pinhole.
    """
    import cv2

    if override is not None:
        fx, fy, cx, cy = (float(v) for v in override)
        extra = {**extra, "intrinsics_source": "user (--intrinsics)",
                 "dataset_intrinsics": None if intrinsics is None else intrinsics.to_dict()}
        intrinsics = Intrinsics.pinhole(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)

    writer = SequenceWriter(out, name=name, source=source, fps=fps, width=width, height=height,
                            intrinsics=intrinsics, extra=extra, overwrite=overwrite)
    try:
        for done, item in enumerate(items):
            size = image_size(item.image_file)
            if size != (width, height):
                raise InputError(item.image_file, f"image is {size[0]}x{size[1]}, expected {width}x{height}")
            depth = item.depth() if callable(item.depth) else item.depth
            if maps is None:
                writer.add_frame(timestamp=item.timestamp, image_file=item.image_file, pose_w2c=item.pose_w2c,
                                 depth=depth)
            else:
                image = cv2.remap(load_rgb(item.image_file), maps[0], maps[1], cv2.INTER_LINEAR)
                if depth is not None:
                    depth = cv2.remap(np.asarray(depth, dtype=np.float32), maps[0], maps[1], cv2.INTER_NEAREST,
                                      borderValue=float("nan"))
                writer.add_frame(timestamp=item.timestamp, image=image, pose_w2c=item.pose_w2c, depth=depth)
            progress("import", done + 1, total)
        return writer.close()
    except BaseException:
        writer.abort()
        raise
