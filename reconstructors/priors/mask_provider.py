"""The keep-mask interface every mask provider implements (:class:`MaskProvider`), the masked classes' names,
and the helpers that turn a keep-mask into patch or feature positions."""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Iterable

import numpy as np

from reconstructors.priors.errors import FrameSkippedWarning, FrameUnusable, PriorFileError
from wildbench.core.errors import ConfigError
from wildbench.core.labels import DEFAULT_MASKED_CLASSES, LABEL_IDS
from wildbench.core.sequence import Sequence

#: Alternative spellings accepted in ``classes=`` (config) for :mod:`wildbench.core.labels` names.
CLASS_ALIASES: dict[str, str] = {"person": "pedestrian", "people": "pedestrian", "pedestrians": "pedestrian",
                                 "vehicles": "vehicle", "car": "vehicle", "riders": "rider", "animals": "animal"}

#: Model label names (Cityscapes, ADE20K, COCO, Mapillary spellings) that map to each wildbench class.
LABEL_SYNONYMS: dict[str, tuple[str, ...]] = {
    "pedestrian": ("person", "pedestrian", "people", "human", "person-other"),
    "rider": ("rider", "bicyclist", "motorcyclist", "other rider"),
    "vehicle": ("car", "truck", "bus", "train", "motorcycle", "motorbike", "bicycle", "van", "caravan", "trailer",
                "boat", "airplane", "minibike", "vehicle", "autorickshaw", "on rails", "other vehicle", "wheeled slow"),
    "animal": ("animal", "dog", "cat", "horse", "bird", "sheep", "cow", "elephant", "bear", "zebra", "giraffe",
               "ground animal"),
    "sky": ("sky", "sky-other-merged", "sky-other"),
}


def parse_classes(classes: str | Iterable[str] | None) -> tuple[str, ...]:
    """Masked class names (wildbench label names or :data:`CLASS_ALIASES`), from a list or a comma string."""
    if classes is None:
        return DEFAULT_MASKED_CLASSES
    items = [c.strip().lower() for c in (classes.split(",") if isinstance(classes, str) else classes)]
    out: list[str] = []
    for item in filter(None, items):
        name = CLASS_ALIASES.get(item, item)
        if name not in LABEL_IDS:
            raise ConfigError(f"unknown mask class {item!r}; known: {', '.join(sorted(LABEL_IDS))} "
                              f"(aliases: {', '.join(sorted(CLASS_ALIASES))})")
        if name not in out:
            out.append(name)
    return tuple(out)


def dilate_masked(keep: np.ndarray, pixels: int) -> np.ndarray:
    """Grow the masked (False) area of ``keep`` by ``pixels`` (square structuring element)."""
    if pixels <= 0:
        return keep
    import cv2

    kernel = np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)
    return cv2.erode(keep.astype(np.uint8), kernel, borderType=cv2.BORDER_REPLICATE) > 0


def patch_keep_mask(keep: np.ndarray, patch_size: int) -> np.ndarray:
    """Pixels where a ``patch_size`` x ``patch_size`` patch centred there lies wholly on kept pixels
    and inside the image: sample patch centres from this so no patch touches a masked pixel."""
    r = patch_size // 2
    out = dilate_masked(keep, r)
    if r > 0:
        out = out.copy()
        out[:r], out[-r:], out[:, :r], out[:, -r:] = False, False, False, False
    return out


def sample_patch_centres(keep: np.ndarray, n: int, patch_size: int, seed: int | np.random.Generator) -> np.ndarray:
    """``n`` random patch centres (x, y) in pixels, (n, 2) float, whose whole patch is kept.

    Fewer than ``n`` rows when fewer valid centres exist (none: shape (0, 2)).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    ys, xs = np.nonzero(patch_keep_mask(keep, patch_size))
    pick = rng.choice(len(xs), size=min(n, len(xs)), replace=False) if len(xs) else np.zeros(0, np.int64)
    return np.stack([xs[pick], ys[pick]], axis=1).astype(np.float64)



class MaskProvider(ABC):
    """Frame index (and optionally its RGB image) -> boolean keep-mask (H, W), True = usable."""

    name: ClassVar[str]

    def __init__(self, sequence: Sequence, *, dilate: int = 0, min_keep_fraction: float = 0.0):
        if dilate < 0:
            raise ConfigError(f"mask dilate must be >= 0, got {dilate}")
        if not 0.0 <= min_keep_fraction < 1.0:
            raise ConfigError(f"min_keep_fraction must be in [0, 1), got {min_keep_fraction}")
        self.sequence = sequence
        self.dilate = int(dilate)
        self.min_keep_fraction = float(min_keep_fraction)

    @abstractmethod
    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        """The raw keep-mask of frame ``index`` (before dilation and checks)."""

    def keep_mask(self, index: int, image: np.ndarray | None = None) -> np.ndarray:
        """Boolean keep-mask of frame ``index``; ``image`` (RGB uint8) saves re-reading it.

        Raises :class:`PriorFileError` for a missing or wrong-size mask file,
        :class:`FrameUnusable` when at most ``min_keep_fraction`` of the pixels are kept.
        """
        if not 0 <= index < len(self.sequence):
            raise IndexError(f"frame {index} out of range (sequence has {len(self.sequence)})")
        keep = np.asarray(self._keep(index, image), dtype=bool)
        H, W = self.sequence.height, self.sequence.width
        if keep.shape != (H, W):
            raise PriorFileError(self.sequence.image_path(index),
                                 f"{self.name} mask is {keep.shape}, expected ({H}, {W})", frame=index)
        keep = dilate_masked(keep, self.dilate)
        fraction = float(keep.mean())
        if fraction <= self.min_keep_fraction:
            raise FrameUnusable(index, f"{self.name} mask keeps {100 * fraction:.2f}% of the pixels "
                                       f"(at most {100 * self.min_keep_fraction:.2f}%)")
        return keep

    def keep_mask_or_none(self, index: int, image: np.ndarray | None = None) -> np.ndarray | None:
        """:meth:`keep_mask`, or ``None`` with a :class:`FrameSkippedWarning` when the frame is unusable."""
        try:
            return self.keep_mask(index, image)
        except FrameUnusable as exc:
            warnings.warn(f"skipping {exc}", FrameSkippedWarning, stacklevel=2)
            return None

    def describe(self) -> dict[str, Any]:
        """Settings for ``result.json``."""
        return {"mask": self.name, "dilate": self.dilate, "min_keep_fraction": self.min_keep_fraction}

    def _image(self, index: int, image: np.ndarray | None) -> np.ndarray:
        return self.sequence.read_image(index) if image is None else image

