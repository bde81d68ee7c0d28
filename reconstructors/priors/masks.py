"""Mask providers (paper Sec. III-B.2): frame -> boolean keep-mask, True = usable pixel.

No patch or feature may be taken on a masked pixel: dynamic objects
(pedestrians, riders, vehicles, animals) and regions without strong
constraints (sky) are masked.  Providers, by the name of config key ``mask=``:

- ``off``: every pixel kept.
- ``oracle``: the sequence's ``semantics/`` labels (:mod:`wildbench.core.labels`) of the masked classes.
- ``file``: PNG keep-masks, nonzero = keep (the paper code's convention): the
  sequence's ``masks/`` or any folder of ``<stem>.png`` (or ``<image name>.png``, COLMAP's naming).
- ``classical``: offline on real video, no model: OpenCV's HOG people detector
  (pedestrians; riders are often found as people) plus a sky segmenter from
  colour, brightness, gradient and connection to the top border
  (:func:`segment_sky`).  It cannot find vehicles or animals.
- ``learned``: a semantic segmentation model (SegFormer-style logits or
  Mask2Former/MaskFormer queries) read through ``transformers`` from a local
  folder or a Hugging Face hub id (:mod:`.models`; predictions cached per
  sequence, :mod:`.cache`), with an id -> class mapping taken from the model's ``id2label``
  through :data:`LABEL_SYNONYMS` or given explicitly.

Every provider can dilate the masked area by ``dilate`` pixels, and raises
:class:`~reconstructors.priors.errors.FrameUnusable` when a frame keeps at most
``min_keep_fraction`` of its pixels; :meth:`MaskProvider.keep_mask_or_none`
turns that into a warning and ``None`` so the caller skips the frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from reconstructors.priors.errors import FrameUnusable, PriorFileError
from reconstructors.priors.classical_masks import (MIN_PERSON_HEIGHT, MIN_PERSON_SHARE, ClassicalMasks, boxes_to_keep,
                                                   detect_people, segment_sky)
from reconstructors.priors.inference import load_local_model, preprocess
from reconstructors.priors.learned_masks import LearnedMasks, model_ids_for_classes
from reconstructors.priors.mask_provider import (CLASS_ALIASES, LABEL_SYNONYMS, MaskProvider, dilate_masked, parse_classes,
                                                 patch_keep_mask, sample_patch_centres)
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.labels import LABEL_IDS
from wildbench.core.sequence import Sequence

__all__ = ["CLASS_ALIASES", "LABEL_SYNONYMS", "MIN_PERSON_HEIGHT", "MIN_PERSON_SHARE", "ClassicalMasks", "FileMasks",
           "LearnedMasks", "MaskCache", "MaskProvider", "NoMask", "OracleMasks", "boxes_to_keep", "detect_people",
           "dilate_masked", "load_local_model", "make_mask_provider", "model_ids_for_classes", "parse_classes",
           "patch_keep_mask", "preprocess", "sample_patch_centres", "segment_sky"]


class NoMask(MaskProvider):
    """``mask=off``: every pixel is kept."""

    name = "off"

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        return np.ones((self.sequence.height, self.sequence.width), bool)


class OracleMasks(MaskProvider):
    """``mask=oracle``: ground-truth labels in ``semantics/`` of the masked classes."""

    name = "oracle"

    def __init__(self, sequence: Sequence, *, classes: str | Iterable[str] | None = None, **kw: Any):
        super().__init__(sequence, **kw)
        if not sequence.has("semantics"):
            raise InputError(sequence.root / "semantics", "mask=oracle needs the sequence's semantics/ labels")
        self.classes = parse_classes(classes)
        self._ids = np.array([LABEL_IDS[c] for c in self.classes], dtype=np.int64)

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        try:
            labels = self.sequence.read_semantics(index)
        except InputError as exc:
            raise PriorFileError(exc.path, str(exc).split(": ", 1)[-1], frame=index) from None
        if labels.ndim != 2:
            raise PriorFileError(self.sequence.root / "semantics", f"label image has shape {labels.shape}, "
                                 "expected a single channel", frame=index)
        return ~np.isin(labels, self._ids)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "classes": list(self.classes)}


class FileMasks(MaskProvider):
    """``mask=file``: PNG keep-masks, nonzero = keep; the sequence's ``masks/`` or ``folder``."""

    name = "file"

    def __init__(self, sequence: Sequence, *, folder: str | Path | None = None, **kw: Any):
        super().__init__(sequence, **kw)
        self.folder = Path(folder) if folder else sequence.root / "masks"
        if not self.folder.is_dir():
            raise InputError(self.folder, "mask=file: mask folder does not exist")

    def path(self, index: int) -> Path:
        """The mask file of frame ``index``: ``<stem>.png``, else ``<image file name>.png``."""
        frame = self.sequence.frames[index]
        first = self.folder / f"{frame.stem}.png"
        if first.is_file():
            return first
        second = self.folder / f"{Path(frame.image).name}.png"
        return second if second.is_file() else first

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        import cv2

        path = self.path(index)
        if not path.is_file():
            raise PriorFileError(path, "missing mask file", frame=index)
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise PriorFileError(path, "unreadable or corrupt mask image", frame=index)
        if mask.shape != (self.sequence.height, self.sequence.width):
            raise PriorFileError(path, f"mask is {mask.shape[1]}x{mask.shape[0]}, "
                                 f"expected {self.sequence.width}x{self.sequence.height}", frame=index)
        return mask > 0

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "folder": str(self.folder)}



MASK_PROVIDERS: dict[str, type[MaskProvider]] = {
    "off": NoMask, "oracle": OracleMasks, "file": FileMasks, "classical": ClassicalMasks, "learned": LearnedMasks}


def make_mask_provider(name: str, sequence: Sequence, **options: Any) -> MaskProvider:
    """The provider for config value ``mask=name`` (off, oracle, file, classical, learned).

    ``options`` go to the provider: ``dilate``, ``min_keep_fraction`` for all;
    ``classes`` (oracle, learned); ``folder`` (file); ``people``, ``sky``,
    ``min_person_height``, ``min_person_share``, ``min_weight``, ``box_pad`` (classical); ``model``,
    ``id2class``, ``input_size``, ``device``, ``cache`` (learned).
    """
    if name not in MASK_PROVIDERS:
        raise ConfigError(f"mask={name!r} is not one of {', '.join(MASK_PROVIDERS)}")
    try:
        return MASK_PROVIDERS[name](sequence, **options)
    except TypeError as exc:
        raise ConfigError(f"mask={name}: {exc}") from None


class MaskCache:
    """A keep-mask function (frame -> mask, or None for an unusable frame) computed once per frame.

    Masks are kept as PNG files in ``folder`` (a run's scratch space), so later passes over the same frames
    (a backward pass of the VO, the feature extraction of a post-refinement) read them instead of running
    the provider again, and an unusable frame warns once.
    """

    def __init__(self, compute: "Callable[[int], np.ndarray | None]", folder: str | Path):
        self.compute = compute
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._unusable: set[int] = set()

    def __call__(self, index: int) -> np.ndarray | None:
        import cv2

        path = self.folder / f"{index:06d}.png"
        if path.is_file():
            return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 0
        if index in self._unusable:
            return None
        mask = self.compute(index)
        if mask is None:
            self._unusable.add(index)
            return None
        if not cv2.imwrite(str(path), mask.astype(np.uint8) * 255):
            raise OSError(f"cannot write {path}")
        return mask

    def keep_mask(self, index: int, image: np.ndarray | None = None) -> np.ndarray:
        """The cached mask with :meth:`MaskProvider.keep_mask`'s contract (``image`` is not needed: a mask
        depends on its frame's index alone): raises :class:`FrameUnusable` for an unusable frame."""
        mask = self(index)
        if mask is None:
            raise FrameUnusable(index, "its mask keeps too few pixels")
        return mask

