"""What an ingest makes of its source (:class:`IngestConfig`: frame rate, size, span, camera) and the helpers
that fit a frame and its intrinsics to the output size."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wildbench.core.config import parse_size as _parse_size
from wildbench.core.errors import InputError
from wildbench.core.sequence import Intrinsics

INGEST_FORMAT = "wildbench-ingest/1"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
RESIZE_MODES = ("crop", "stretch")
#: Output size (width, height) when none is given, for a landscape source; transposed for a portrait one.
DEFAULT_SIZE = (512, 288)
#: Rate assumed for a folder of images given without one (frames per second).
DEFAULT_FOLDER_FPS = 30.0
#: ``--size WxH`` to ``(width, height)``: :func:`wildbench.core.config.parse_size`, by its name here too.
parse_size = _parse_size


@dataclass(kw_only=True, frozen=True)
class IngestConfig:
    """How to turn a video or an image folder into a sequence."""

    #: Video: frames per second to extract (None: every frame). Folder: the rate of its images
    #: (None: ``DEFAULT_FOLDER_FPS``, assumed).
    fps: float | None = None
    #: Output size (None: ``DEFAULT_SIZE`` in the source's orientation).
    width: int | None = None
    height: int | None = None
    #: Seconds into the source where the sequence starts.
    start: float = 0.0
    #: Seconds of source to take (None: to the end).
    duration: float | None = None
    #: Stop after this many frames (None: no limit).
    max_frames: int | None = None
    #: ``crop``: centre-crop to the target aspect ratio, then resize; ``stretch``: resize only.
    resize: str = "crop"
    #: ``png`` or ``jpg`` for decoded frames (folder images already at the target size are copied as they are).
    image_format: str = "png"
    #: Sequence name (default: the output folder's name).
    name: str | None = None
    #: Known pinhole camera of the source, in its pixels: ``(f,)`` (principal point at the image centre)
    #: or ``(fx, fy, cx, cy)``; None: unknown (reconstructors self-calibrate).
    intrinsics: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(None, f"--fps must be positive, got {self.fps}")
        if (self.width is None) != (self.height is None):
            raise InputError(None, f"--size needs both width and height, got {self.width}x{self.height}")
        if self.width is not None and (self.width <= 0 or self.height <= 0):
            raise InputError(None, f"--size must be positive, got {self.width}x{self.height}")
        if self.intrinsics is not None:
            object.__setattr__(self, "intrinsics", check_intrinsics(self.intrinsics))
        if self.start < 0:
            raise InputError(None, f"--start must be >= 0, got {self.start}")
        if self.duration is not None and not self.duration > 0:
            raise InputError(None, f"--duration must be positive, got {self.duration}")
        if self.resize not in RESIZE_MODES:
            raise InputError(None, f"resize must be one of {RESIZE_MODES}, got {self.resize!r}")
        if self.image_format not in ("png", "jpg"):
            raise InputError(None, f"image format must be png or jpg, got {self.image_format!r}")

    @property
    def end(self) -> float:
        return float("inf") if self.duration is None else self.start + self.duration


def check_intrinsics(values: tuple[float, ...] | list[float], text: str | None = None) -> tuple[float, ...]:
    """``(f,)`` or ``(fx, fy, cx, cy)`` as floats, finite, focal lengths positive; else InputError naming
    ``--intrinsics``."""
    given = text if text is not None else ",".join(f"{v:g}" if isinstance(v, (int, float)) else str(v)
                                                   for v in values)
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(None, f"--intrinsics {given!r}: expected numbers f or fx,fy,cx,cy (pixels)") from None
    if len(out) not in (1, 4):
        raise InputError(None, f"--intrinsics {given!r}: expected f or fx,fy,cx,cy (pixels), got {len(out)} values")
    if not all(np.isfinite(out)):
        raise InputError(None, f"--intrinsics {given!r}: values must be finite")
    for name, value in zip(("fx", "fy") if len(out) == 4 else ("f",), out):
        if not value > 0:
            raise InputError(None, f"--intrinsics {given!r}: focal length {name} = {value:g} must be positive")
    return out


def parse_intrinsics(text: str) -> tuple[float, ...]:
    """``"1500"`` -> ``(1500.0,)``, ``"1500,1490,960,540"`` -> ``(fx, fy, cx, cy)`` (source pixels)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(None, f"--intrinsics {text!r}: expected numbers f or fx,fy,cx,cy (pixels)") from None
    return check_intrinsics(values, text)


def default_size(src_size: tuple[int, int]) -> tuple[int, int]:
    """``DEFAULT_SIZE`` in the orientation of a source of ``src_size`` (width, height): portrait if taller."""
    w, h = DEFAULT_SIZE
    return (h, w) if src_size[1] > src_size[0] else (w, h)


def crop_box(w: int, h: int, width: int, height: int, mode: str) -> tuple[int, int, int, int]:
    """``(x0, y0, cw, ch)``: the part of a ``w`` x ``h`` image that :func:`fit_image` resizes to the output."""
    if mode == "crop":
        target = width / height
        if w / h > target:  # too wide
            cw = max(1, int(round(h * target)))
            return (w - cw) // 2, 0, cw, h
        if w / h < target:
            ch = max(1, int(round(w / target)))
            return 0, (h - ch) // 2, w, ch
    return 0, 0, w, h


def fitted_intrinsics(values: tuple[float, ...], src_size: tuple[int, int], width: int, height: int,
                      mode: str, source: Path | None = None) -> Intrinsics:
    """The ``PINHOLE`` camera of the output images for a source camera ``values`` (``(f,)`` or
    ``(fx, fy, cx, cy)`` in source pixels) after :func:`fit_image`'s crop and resize."""
    w, h = src_size
    where = f"the {w}x{h} source" + (f" {source.name}" if source is not None else "")
    if w <= 0 or h <= 0:
        raise InputError(source, "--intrinsics: the source does not say its image size, so the camera cannot be "
                                 "scaled to the output")
    fx, fy, cx, cy = (values[0], values[0], w / 2.0, h / 2.0) if len(values) == 1 else values
    for name, value, limit in (("cx", cx, w), ("cy", cy, h)):
        if not 0 <= value <= limit:
            raise InputError(None, f"--intrinsics: principal point {name} = {value:g} is outside {where} "
                                   f"(0..{limit} pixels)")
    x0, y0, cw, ch = crop_box(w, h, width, height, mode)
    sx, sy = width / cw, height / ch
    return Intrinsics.pinhole(fx=fx * sx, fy=fy * sy, cx=(cx - x0) * sx, cy=(cy - y0) * sy, width=width,
                              height=height)


def fit_image(image: np.ndarray, width: int, height: int, mode: str) -> np.ndarray:
    """Resize an (H, W, 3) image to ``width`` x ``height`` (centre-cropping first in ``crop`` mode)."""
    import cv2

    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image
    x0, y0, cw, ch = crop_box(w, h, width, height, mode)
    image = image[y0:y0 + ch, x0:x0 + cw]
    shrink = image.shape[1] > width or image.shape[0] > height
    return cv2.resize(np.ascontiguousarray(image), (width, height),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def file_fingerprint(path: Path) -> str:
    """sha256 of a file's size, first and last MiB: cheap identity for resuming."""
    h = hashlib.sha256()
    size = path.stat().st_size
    h.update(str(size).encode())
    with open(path, "rb") as handle:
        h.update(handle.read(1 << 20))
        if size > 1 << 20:
            handle.seek(max(size - (1 << 20), 1 << 20))
            h.update(handle.read())
    return h.hexdigest()[:16]


def natural_key(name: str) -> list[Any]:
    """Sort key that puts ``frame_2`` before ``frame_10``."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]
