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

import warnings
from abc import ABC, abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Iterable

import numpy as np

from reconstructors.priors.errors import FrameSkippedWarning, FrameUnusable, PriorFileError
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.labels import DEFAULT_MASKED_CLASSES, LABEL_IDS
from wildbench.core.sequence import Sequence

if TYPE_CHECKING:
    from reconstructors.priors.cache import PredictionCache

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


# -- classical ---------------------------------------------------------------
def _enclosed_holes(region: np.ndarray, max_area: int) -> tuple[np.ndarray, np.ndarray]:
    """Labels of the components of ~region that touch no border, and their areas (<= ``max_area``)."""
    import cv2

    _, holes, stats, _ = cv2.connectedComponentsWithStats((~region).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
    ids = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] <= max_area)
    ids = np.setdiff1d(ids[ids > 0], border)
    return holes, ids


def segment_sky(image: np.ndarray, *, work_size: int = 256, min_brightness: float = 0.35,
                max_texture: float = 0.035, max_saturation_grey: float = 0.18, min_brightness_grey: float = 0.55,
                colour_tolerance: float = 0.08, min_area: float = 0.001, max_hole: float = 0.1,
                min_top_run: float = 0.75, brighter_than: float = 0.9, min_width: float = 0.03,
                texture_window: int = 3) -> np.ndarray:
    """Boolean sky mask (True = sky) of an RGB uint8 image, without a model.

    Works on the image resized to ``work_size`` on its longer side:

    1. Seeds: bright (max channel >= ``min_brightness``), smooth (the mean of
       the Sobel gradient magnitude of the blurred grey image <= ``max_texture``
       per pixel; ``texture_window`` sets the window) and sky-coloured pixels:
       blue-dominant (b >= r, b >= g - 0.04)
       or a bright grey/white overcast sky (saturation <= ``max_saturation_grey``,
       brightness >= ``min_brightness_grey``).  After a 3x3 opening, each
       component of blue seeds and each of grey seeds (kept apart, so that a
       pale facade cannot join a blue sky) that touches the top border and
       covers ``min_area`` of the image is a sky candidate.
    2. Growth, per candidate: a sky's colour varies smoothly with height, so a
       colour model ``rgb(y) = a + b y`` is fitted to the candidate (refitted
       once on its inliers); the region is every pixel within
       ``colour_tolerance`` (RGB distance, 0-1 units) of the model and at least
       ``min_brightness`` bright, connected to the inliers.  This recovers the
       skyline that the texture test blurs and drops surfaces of a colour near
       the sky's.
    3. Holes and a check: enclosed holes up to ``max_hole`` of the image are
       filled (clouds, birds, wires).  Sky lies above everything else, so in
       each column the sky pixels form one run from the top border; a
       candidate of which less than ``min_top_run`` of the pixels lie in their
       column's run from the top is a surface with windows or other structure
       (a pale facade), not sky, and is dropped; so is a candidate whose
       median brightness is below the ``brighter_than`` quantile of the
       brightness of the rest of the image (daylight sky outshines nearly all
       else; pale walls do not), and one narrower on average than
       ``min_width`` of the image width (a pale pole).

    Known limit: indoors, a bright white wall or window touching the top
    border can pass as an overcast sky; use ``sky=False`` there.
    """
    import cv2

    H, W = image.shape[:2]
    scale = min(1.0, work_size / max(H, W))
    small = cv2.resize(image, (max(1, round(W * scale)), max(1, round(H * scale))), interpolation=cv2.INTER_AREA) \
        if scale < 1.0 else image
    rgb = small.astype(np.float32) / 255.0
    h, w = rgb.shape[:2]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    v = rgb.max(axis=2)
    s = (v - rgb.min(axis=2)) / np.maximum(v, 1e-6)
    gray = cv2.GaussianBlur(rgb.mean(axis=2), (0, 0), 1.0)
    grad = np.hypot(cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    texture = cv2.blur(grad, (texture_window, texture_window))
    smooth = (v >= min_brightness) & (texture <= max_texture)
    grey = (s <= max_saturation_grey) & (v >= min_brightness_grey)
    blue = (b >= r) & (b >= g - 0.04) & ~grey
    kernel = np.ones((3, 3), np.uint8)
    seed_sets = []  # blue and grey seeds form separate components, so a pale facade cannot join a blue sky
    for colour in (blue, grey):
        candidate = cv2.morphologyEx((smooth & colour).astype(np.uint8), cv2.MORPH_OPEN, kernel)
        _, labels, stats, _ = cv2.connectedComponentsWithStats(candidate, connectivity=4)
        top = np.unique(labels[0][labels[0] > 0])
        seed_sets += [labels == t for t in top[stats[top, cv2.CC_STAT_AREA] >= min_area * labels.size]]
    basis = np.stack([np.ones(h, np.float32), np.arange(h, dtype=np.float32) / h], axis=1)  # (h, 2)
    bright = v >= min_brightness
    sky = np.zeros((h, w), bool)
    for seeds in seed_sets:
        inliers = seeds
        for _ in range(2):
            coef, *_ = np.linalg.lstsq(basis[np.nonzero(inliers)[0]], rgb[inliers], rcond=None)  # (2, 3)
            residual = np.linalg.norm(rgb - (basis @ coef)[:, None, :], axis=2)
            fitting = seeds & (residual <= colour_tolerance)
            if fitting.sum() < 0.2 * seeds.sum():
                break
            inliers = fitting
        close = ((residual <= colour_tolerance) & bright).astype(np.uint8)
        _, grown, _, _ = cv2.connectedComponentsWithStats(close, connectivity=4)
        ids = np.unique(grown[inliers & (close > 0)])
        region = np.isin(grown, ids[ids > 0])
        if not region.any():
            continue
        holes, hole_ids = _enclosed_holes(region, int(max_hole * h * w))
        region |= np.isin(holes, hole_ids)
        top_run = np.cumprod(region, axis=0, dtype=np.uint8).sum()
        if top_run < min_top_run * region.sum():
            continue  # structure inside: a facade, not sky
        if region.all() or np.median(v[region]) < np.quantile(v[~region], brighter_than):
            continue  # daylight sky is brighter than nearly everything else
        if region.sum() < min_width * w * region.any(axis=1).sum():
            continue  # thinner than min_width on average: a pole or a wall edge
        sky |= region
    if scale < 1.0:
        sky = cv2.resize(sky.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR) >= 0.5
    return sky


#: The smallest person (pixels tall) the classical people masks look for: HOG's cost grows steeply below it
#: (the frame is upsampled so that such a person fills the detector's 128-pixel window).
MIN_PERSON_HEIGHT = 64
#: ... and as a share of the frame's height: the people masks look for people at least this tall (or
#: ``MIN_PERSON_HEIGHT`` pixels, whichever is larger), so HOG's cost is the same at every frame size.
MIN_PERSON_SHARE = 1.0 / 3.0


def detect_people(image: np.ndarray, *, hog: Any | None = None, min_height: int = MIN_PERSON_HEIGHT,
                  min_weight: float = 0.3, win_stride: int = 8, max_side: int = 1280,
                  scale_step: float = 1.05) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV HOG people detections of an RGB uint8 image: boxes (N, 4) as x0, y0, x1, y1 and weights (N,).

    The detector's window is 64x128; the image is rescaled so that people
    ``min_height`` pixels tall fill it, but never beyond ``max_side`` pixels on
    its longer side (cost), so on large frames the smallest people found are
    taller than ``min_height``.  Detections below ``min_weight`` are dropped; ``scale_step`` is the ratio
    between the detector's pyramid levels.
    """
    import cv2

    if hog is None:
        hog = cv2.HOGDescriptor()
        hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    scale = min(128.0 / min_height, max_side / max(gray.shape))
    if abs(scale - 1.0) > 1e-3:
        gray = cv2.resize(gray, None, fx=scale, fy=scale,
                          interpolation=cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA)
    if gray.shape[0] < 128 or gray.shape[1] < 64:
        return np.zeros((0, 4)), np.zeros(0)
    rects, weights = hog.detectMultiScale(gray, winStride=(win_stride, win_stride), padding=(8, 8), scale=scale_step)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    weights = np.asarray(weights, dtype=np.float64).reshape(-1)
    good = weights >= min_weight
    boxes = rects[good] / scale
    boxes[:, 2:] += boxes[:, :2]
    return boxes, weights[good]


def boxes_to_keep(boxes: np.ndarray, height: int, width: int, pad: float = 0.1) -> np.ndarray:
    """Keep-mask with every box (x0, y0, x1, y1), grown by ``pad`` of its size, masked."""
    keep = np.ones((height, width), bool)
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    dw, dh = pad * (b[:, 2] - b[:, 0]), pad * (b[:, 3] - b[:, 1])
    x0 = np.clip(np.floor(b[:, 0] - dw), 0, width).astype(int)
    x1 = np.clip(np.ceil(b[:, 2] + dw), 0, width).astype(int)
    y0 = np.clip(np.floor(b[:, 1] - dh), 0, height).astype(int)
    y1 = np.clip(np.ceil(b[:, 3] + dh), 0, height).astype(int)
    for xa, xb, ya, yb in zip(x0, x1, y0, y1):  # one slice per box
        keep[ya:yb, xa:xb] = False
    return keep


class ClassicalMasks(MaskProvider):
    """``mask=classical``: HOG people boxes (``people``) and :func:`segment_sky` (``sky``), no model.

    The people detector runs on every ``detect_every``-th frame (and the last one); a frame in between masks
    the union of the boxes found on the detection frames before and after it, so a person walking between
    them stays covered.  Each detection frame's boxes follow the image to the frame in between: shifted by
    the global translation between the two images (phase correlation of small grey copies, the longer side
    ``SHIFT_SIDE`` pixels), and dropped when the two views share too little for one (correlation peak below
    ``MIN_SHIFT_RESPONSE``: a fast turn), so a camera turning between detections does not carry boxes onto
    what has moved into their place.  Frames may be asked for in any order: the result of a frame depends
    only on its index.  ``detect_every=1`` detects on every frame.
    """

    #: longer side (pixels) of the grey copies the boxes' shift is measured on
    SHIFT_SIDE = 160
    #: phase-correlation peak below which two frames are taken to share too little for one shift
    MIN_SHIFT_RESPONSE = 0.2

    name = "classical"

    def __init__(self, sequence: Sequence, *, people: bool = True, sky: bool = True,
                 min_person_height: int = MIN_PERSON_HEIGHT, min_person_share: float = MIN_PERSON_SHARE,
                 min_weight: float = 0.3, box_pad: float = 0.1, detect_every: int = 1, **kw: Any):
        super().__init__(sequence, **kw)
        import cv2

        if int(detect_every) < 1:
            raise ConfigError(f"mask detect_every must be >= 1, got {detect_every}")
        self.people, self.sky = bool(people), bool(sky)
        if not 0.0 <= float(min_person_share) < 1.0:
            raise ConfigError(f"mask min_person_share must be in [0, 1), got {min_person_share}")
        self.min_person_share = float(min_person_share)
        #: the smallest person looked for, in pixels: the larger of the two limits at this sequence's height
        self.min_person_height = max(int(min_person_height), int(round(self.min_person_share * sequence.height)))
        self.min_weight, self.box_pad = float(min_weight), box_pad
        self.detect_every = int(detect_every)
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self._boxes: dict[int, np.ndarray] = {}  # detection frame -> boxes
        self._small: dict[int, np.ndarray] = {}  # detection frame -> its small grey copy (SHIFT_SIDE)

    def detection_frames(self, index: int) -> tuple[int, ...]:
        """The frames whose people boxes frame ``index`` masks: itself, or the detection frames around it."""
        k, last = self.detect_every, len(self.sequence) - 1
        if k == 1 or index % k == 0 or index == last:
            return (index,)
        before = index - index % k
        return (before, min(before + k, last))

    def people_boxes(self, frame: int, image: np.ndarray | None = None) -> np.ndarray:
        """HOG boxes (N, 4) of detection frame ``frame``, computed once per run (a few floats a frame)."""
        if frame not in self._boxes:
            boxes, _ = detect_people(self._image(frame, image), hog=self._hog, min_height=self.min_person_height,
                                     min_weight=self.min_weight)
            self._boxes[frame] = boxes
        return self._boxes[frame]

    def _small_gray(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        """A float32 grey copy of ``image`` with its longer side ``SHIFT_SIDE`` pixels, and its scale."""
        import cv2

        scale = self.SHIFT_SIDE / max(image.shape[:2])
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        return cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA).astype(np.float32), scale

    def moved_boxes(self, frame: int, index: int, image: np.ndarray) -> np.ndarray:
        """The people boxes of detection frame ``frame`` moved into frame ``index`` (RGB ``image``) by the global
        shift between the two images; none when the views share too little for a shift (see the class doc)."""
        import cv2

        boxes = self.people_boxes(frame)
        if frame == index or len(boxes) == 0:
            return boxes
        if frame not in self._small:
            self._small[frame] = self._small_gray(self._image(frame, None))[0]
        here, scale = self._small_gray(image)
        window = cv2.createHanningWindow(here.shape[::-1], cv2.CV_32F)
        (dx, dy), response = cv2.phaseCorrelate(self._small[frame], here, window)
        if response < self.MIN_SHIFT_RESPONSE:
            return np.zeros((0, 4))
        return boxes + np.array([dx, dy, dx, dy]) / scale

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        image = self._image(index, image)
        H, W = image.shape[:2]
        keep = np.ones((H, W), bool)
        if self.people:
            if index in self.detection_frames(index):
                self.people_boxes(index, image)  # detected on the image at hand, not read again
            boxes = np.concatenate([self.moved_boxes(f, index, image) for f in self.detection_frames(index)])
            if len(boxes):
                keep &= boxes_to_keep(boxes, H, W, self.box_pad)
        if self.sky:
            keep &= ~segment_sky(image)
        return keep

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "people": self.people, "sky": self.sky,
                "min_person_height": self.min_person_height, "min_person_share": self.min_person_share,
                "min_weight": self.min_weight, "box_pad": self.box_pad,
                "detect_every": self.detect_every,
                "boxes_between_detections": "shifted by phase correlation" if self.detect_every > 1 else None}


# -- learned -----------------------------------------------------------------
def model_ids_for_classes(id2label: dict[int, str], classes: Iterable[str]) -> dict[int, str]:
    """Model class ids whose label name is a synonym (:data:`LABEL_SYNONYMS`) of one of ``classes``."""
    wanted = {syn: cls for cls in classes for syn in LABEL_SYNONYMS.get(cls, (cls,))}
    return {int(i): wanted[name.strip().lower()] for i, name in id2label.items() if name.strip().lower() in wanted}


IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def load_local_model(folder: str | Path, auto_class: str) -> tuple[Any, Any | None]:
    """A ``transformers`` model (and its image processor, when the folder has one) from a local folder only."""
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise InputError(folder, "not a local transformers model folder (no config.json)")
    import transformers

    try:
        model = getattr(transformers, auto_class).from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(folder, f"cannot load the model: {exc}") from None
    processor = None
    if (folder / "preprocessor_config.json").is_file():
        processor = transformers.AutoImageProcessor.from_pretrained(folder, local_files_only=True)
    return model.eval(), processor


def preprocess(image: np.ndarray, processor: Any | None, size: int, multiple: int) -> Any:
    """``pixel_values`` (1, 3, h, w) for a model: its processor, or ImageNet normalisation at ``size``."""
    import cv2
    import torch

    if processor is not None:
        return processor(images=image, return_tensors="pt")["pixel_values"]
    H, W = image.shape[:2]
    s = size / max(H, W)
    h = max(multiple, int(round(H * s / multiple)) * multiple)
    w = max(multiple, int(round(W * s / multiple)) * multiple)
    x = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR).astype(np.float32)
    x = (x / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


class LearnedMasks(MaskProvider):
    """``mask=learned``: a semantic segmentation model (``model=``) from a local ``transformers`` folder or a
    Hugging Face hub id (``org/name[@revision]``, resolved through the hub cache: :mod:`.models`).

    Semantic-logit models (SegFormer, UperNet, DPT, BEiT, MobileViT:
    ``AutoModelForSemanticSegmentation``) are argmaxed after bilinear
    upsampling of the logits; Mask2Former/MaskFormer models combine class and
    mask queries as their ``post_process_semantic_segmentation`` does.  Pixels
    whose class maps to a masked wildbench class are masked.  ``id2class``
    (model id -> wildbench class name) overrides the mapping from the model's
    ``id2label``.  Without a ``preprocessor_config.json`` the image is resized
    to ``input_size`` on its longer side (a multiple of 32) and ImageNet-normalised.

    ``cache`` (``on``, ``off``/None, a folder, or a :class:`~.cache.PredictionCache`) keeps the model's
    class per pixel of each frame for later runs (:mod:`.cache`); the classes masked are applied after it.
    """

    name = "learned"

    def __init__(self, sequence: Sequence, *, model: str | Path, classes: str | Iterable[str] | None = None,
                 id2class: dict[int, str] | None = None, input_size: int = 512, device: str = "cpu",
                 cache: "str | Path | PredictionCache | None" = None, **kw: Any):
        super().__init__(sequence, **kw)
        from reconstructors.priors.models import resolve_model

        self.source = resolve_model(model, "mask_model")
        self.model_path = self.source.path
        self.classes = parse_classes(classes)
        self.model, self.processor = load_local_model(self.model_path, "AutoModelForSemanticSegmentation"
                                                      if not self._is_universal(self.model_path)
                                                      else "AutoModelForUniversalSegmentation")
        self.device = device
        self.model.to(device)
        self.input_size = int(input_size)
        if id2class is not None:
            mapping = {int(k): parse_classes([v])[0] for k, v in id2class.items()}
            self.id2class = {k: v for k, v in mapping.items() if v in self.classes}
        else:
            self.id2class = model_ids_for_classes(dict(self.model.config.id2label), self.classes)
        if not self.id2class:
            raise ConfigError(f"mask=learned: no class of {self.model_path} maps to {', '.join(self.classes)}; "
                              f"give id2class (model labels: {list(self.model.config.id2label.values())[:20]})")
        self._masked_ids = np.array(sorted(self.id2class), dtype=np.int64)
        self.cache = self._make_cache(cache)

    def _make_cache(self, cache: "str | Path | PredictionCache | None") -> "PredictionCache | None":
        from reconstructors.priors.cache import PredictionCache, make_cache

        if cache is None or isinstance(cache, PredictionCache):
            return cache
        return make_cache(str(cache), self.sequence, "mask", self.cache_fields(), compress=True)

    def cache_fields(self) -> dict[str, Any]:
        """What the stored labels depend on (the cache key, :mod:`.cache`)."""
        from reconstructors.priors.models import prediction_key

        return prediction_key("model class id per pixel at image resolution", self.source, self.model_path,
                              self.processor, self.input_size, self.device)

    @staticmethod
    def _is_universal(folder: Path) -> bool:
        import json

        try:
            model_type = json.loads((folder / "config.json").read_text()).get("model_type", "")
        except (OSError, ValueError):
            return False
        return model_type in ("mask2former", "maskformer", "oneformer")

    def predict_labels(self, image: np.ndarray) -> np.ndarray:
        """Model class id per pixel (H, W) int64 of an RGB uint8 image."""
        import torch

        H, W = image.shape[:2]
        x = preprocess(image, self.processor, self.input_size, 32).to(self.device)
        with torch.inference_mode():
            out = self.model(pixel_values=x)
            if hasattr(out, "class_queries_logits"):
                cls = out.class_queries_logits.softmax(-1)[..., :-1]  # drop the no-object class
                masks = out.masks_queries_logits.sigmoid()
                logits = torch.einsum("bqc,bqhw->bchw", cls, masks)
            else:
                logits = out.logits
            logits = torch.nn.functional.interpolate(logits, size=(H, W), mode="bilinear", align_corners=False)
        return logits.argmax(1)[0].cpu().numpy().astype(np.int64)

    def labels(self, index: int, image: np.ndarray | None = None) -> np.ndarray:
        """:meth:`predict_labels` of frame ``index``, from the cache when it has it."""
        if self.cache is None:
            return self.predict_labels(self._image(index, image))
        n = len(self.model.config.id2label)
        dtype = np.uint8 if n <= 256 else np.uint16 if n <= 65536 else np.int64
        H, W = self.sequence.height, self.sequence.width
        labels = self.cache.get(index, lambda: self.predict_labels(self._image(index, image)).astype(dtype),
                                check=lambda a: a.shape == (H, W) and a.dtype == dtype)
        return labels.astype(np.int64)

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        return ~np.isin(self.labels(index, image), self._masked_ids)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "model": str(self.model_path), "classes": list(self.classes),
                "id2class": {str(k): v for k, v in self.id2class.items()}, "input_size": self.input_size,
                "model_source": self.source.record(),
                "cache": self.cache.stats if self.cache is not None else {"enabled": False}}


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
