"""The VO's working resolution: frames, masks, depth maps and the camera scaled to one pixel budget.

Patch sizes, LK windows, flow thresholds and keyframe thresholds are in
pixels, so a VO that runs at the input's own size behaves differently on a
1920x1080 and on a 512x288 copy of the same video.  The paper runs its method
at 512x288 whatever the video; :func:`working_frame` scales every input to the
pixel count of ``working_size`` (keeping the aspect ratio, never enlarging),
so that a portrait 368x480 clip and a landscape 854x480 one get about the same
number of pixels.  Poses do not change with the image size; only the camera
does (:meth:`WorkingFrame.camera`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wildbench.core.errors import ConfigError

NATIVE = "native"


def parse_working_size(text: str) -> tuple[int, int] | None:
    """``"WxH"`` -> (W, H); ``"native"`` -> None.  Raises ConfigError naming the key otherwise."""
    from wildbench.core.config import parse_size
    from wildbench.core.errors import InputError

    if str(text).strip().lower() == NATIVE:
        return None
    try:
        w, h = parse_size(str(text))
    except InputError as exc:
        raise ConfigError(f"working_size={text!r}: must be WIDTHxHEIGHT (e.g. 512x288) or native") from exc
    if w < 16 or h < 16:
        raise ConfigError(f"working_size={text!r}: width and height must be at least 16 pixels")
    return w, h


@dataclass(frozen=True, kw_only=True)
class WorkingFrame:
    """How input frames (``width`` x ``height``) map to the VO's frames (``work_width`` x ``work_height``)."""

    width: int
    height: int
    work_width: int
    work_height: int

    @property
    def scaled(self) -> bool:
        return (self.work_width, self.work_height) != (self.width, self.height)

    @property
    def sx(self) -> float:
        return self.work_width / self.width

    @property
    def sy(self) -> float:
        return self.work_height / self.height

    def camera(self, K: np.ndarray) -> np.ndarray:
        """The pinhole ``K`` of the input frames at the working size (OpenCV pixel centres: the pixel (0, 0)
        covers [-0.5, 0.5], so ``c' = (c + 0.5) s - 0.5``)."""
        K = np.asarray(K, dtype=np.float64).copy()
        if not self.scaled:
            return K
        K[0, 0] *= self.sx
        K[1, 1] *= self.sy
        K[0, 2] = (K[0, 2] + 0.5) * self.sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * self.sy - 0.5
        return K

    def input_points(self, points: np.ndarray) -> np.ndarray:
        """Working-frame pixel coordinates (N, 2) in the input frame's pixels (the inverse of :meth:`camera`'s
        ``c' = (c + 0.5) s - 0.5``)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.scaled:
            return points
        return (points + 0.5) / np.array([self.sx, self.sy]) - 0.5

    def image(self, image: np.ndarray) -> np.ndarray:
        """A grey or colour image at the working size (area averaging)."""
        if not self.scaled:
            return image
        return cv2.resize(image, (self.work_width, self.work_height), interpolation=cv2.INTER_AREA)

    def mask(self, mask: np.ndarray | None) -> np.ndarray | None:
        """A keep-mask at the working size: a working pixel is kept only when every input pixel under it is."""
        if mask is None or not self.scaled:
            return mask
        keep = cv2.resize(mask.astype(np.float32), (self.work_width, self.work_height), interpolation=cv2.INTER_AREA)
        return keep > 0.999

    def depth(self, depth: np.ndarray | None) -> np.ndarray | None:
        """A depth map at the working size (nearest input pixel: depths are never blended across edges)."""
        if depth is None or not self.scaled:
            return depth
        return cv2.resize(depth, (self.work_width, self.work_height), interpolation=cv2.INTER_NEAREST)

    def to_dict(self) -> dict:
        return {"input": [self.width, self.height], "working": [self.work_width, self.work_height],
                "scale": [round(self.sx, 6), round(self.sy, 6)]}


def working_frame(spec: str, width: int, height: int) -> WorkingFrame:
    """The working frame for ``width`` x ``height`` input under ``working_size=spec`` (see module doc)."""
    target = parse_working_size(spec)
    if target is None:
        return WorkingFrame(width=width, height=height, work_width=width, work_height=height)
    s = min(1.0, math.sqrt(target[0] * target[1] / float(width * height)))
    return WorkingFrame(width=width, height=height, work_width=max(16, int(round(width * s))),
                        work_height=max(16, int(round(height * s))))
