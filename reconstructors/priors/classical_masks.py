"""``mask=classical``: offline on real video, no model: OpenCV's HOG people detector (pedestrians; riders are
often found as people) plus a sky segmenter from colour, brightness, gradient and connection to the top border
(:func:`segment_sky`).  It cannot find vehicles or animals."""

from __future__ import annotations

from typing import Any

import numpy as np

from reconstructors.priors.mask_provider import MaskProvider
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Sequence


def _enclosed_holes(region: np.ndarray, max_area: int) -> np.ndarray:
    """The pixels of the components of ~region that touch no border and cover at most ``max_area`` pixels."""
    import cv2

    _, holes, stats, _ = cv2.connectedComponentsWithStats((~region).astype(np.uint8), connectivity=4)
    fill = stats[:, cv2.CC_STAT_AREA] <= max_area
    fill[0] = False
    fill[holes[0]] = fill[holes[-1]] = fill[holes[:, 0]] = fill[holes[:, -1]] = False
    return fill[holes]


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
    v = np.maximum(np.maximum(r, g), b)  # per-channel maxima: rgb.max(axis=2) at a fraction of its cost
    s = (v - np.minimum(np.minimum(r, g), b)) / np.maximum(v, 1e-6)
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
        for t in top[stats[top, cv2.CC_STAT_AREA] >= min_area * labels.size]:
            x, y, bw, bh = stats[t, :4]  # the component's bounding box: its pixels, in row-major order
            rows, cols = np.nonzero(labels[y:y + bh, x:x + bw] == t)
            seed_sets.append((rows + y, cols + x))
    basis = np.stack([np.ones(h, np.float32), np.arange(h, dtype=np.float32) / h], axis=1)  # (h, 2)
    bright = v >= min_brightness
    sky = np.zeros((h, w), bool)
    for seed_rows, seed_cols in seed_sets:
        seed_rgb = rgb[seed_rows, seed_cols]
        inliers = np.ones(len(seed_rows), bool)  # of the seeds; the model is fitted on the seeds alone
        for _ in range(2):
            coef, *_ = np.linalg.lstsq(basis[seed_rows[inliers]], seed_rgb[inliers], rcond=None)  # (2, 3)
            fitting = np.linalg.norm(seed_rgb - (basis @ coef)[seed_rows], axis=1) <= colour_tolerance
            if fitting.sum() < 0.2 * len(seed_rows):
                break
            inliers = fitting
        squared = np.square(rgb - (basis @ coef)[:, None, :])
        residual = np.sqrt(squared[..., 0] + squared[..., 1] + squared[..., 2])  # the RGB distance per pixel
        close = ((residual <= colour_tolerance) & bright).astype(np.uint8)
        n_grown, grown = cv2.connectedComponents(close, connectivity=4)
        rows, cols = seed_rows[inliers], seed_cols[inliers]
        chosen = np.zeros(n_grown, bool)  # the grown components that hold an inlier seed
        chosen[grown[rows, cols][close[rows, cols] > 0]] = True
        chosen[0] = False
        region = chosen[grown]
        if not region.any():
            continue
        region |= _enclosed_holes(region, int(max_hole * h * w))
        column_run = np.where(region.all(axis=0), h, np.argmin(region, axis=0))  # sky rows from the top
        top_run = int(column_run.sum())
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
#: The people detector probes every this many frames; the frames next to a probe that found someone are
#: detected too (``DETECT_BETWEEN``), so a frame's boxes are its own and frames far from anyone cost no HOG.
DETECT_EVERY = 4
#: ... and what a frame between detection frames masks (see :class:`ClassicalMasks`).
DETECT_BETWEEN = "detect"


def _hog_gray(image: np.ndarray, min_height: int, max_side: int) -> tuple[np.ndarray, float]:
    """The grey copy of an RGB image that HOG runs on, rescaled so that people ``min_height`` pixels tall fill the
    detector's 128-pixel window (never beyond ``max_side`` pixels on its longer side), and that scale."""
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    scale = min(128.0 / min_height, max_side / max(gray.shape))
    if abs(scale - 1.0) > 1e-3:
        gray = cv2.resize(gray, None, fx=scale, fy=scale,
                          interpolation=cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA)
    return gray, scale


def _hog_rects(hog: Any, gray: np.ndarray, win_stride: int, scale_step: float) -> tuple[np.ndarray, np.ndarray]:
    """``hog.detectMultiScale`` on ``gray``: rectangles (N, 4) as x, y, width, height in its pixels, weights (N,)."""
    if gray.shape[0] < 128 or gray.shape[1] < 64:
        return np.zeros((0, 4)), np.zeros(0)
    rects, weights = hog.detectMultiScale(gray, winStride=(win_stride, win_stride), padding=(8, 8), scale=scale_step)
    return np.asarray(rects, dtype=np.float64).reshape(-1, 4), np.asarray(weights, dtype=np.float64).reshape(-1)


def _image_boxes(rects: np.ndarray, weights: np.ndarray, scale: float, min_weight: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The rectangles of weight ``min_weight`` or more as boxes x0, y0, x1, y1 in the image's pixels."""
    good = weights >= min_weight
    boxes = rects[good] / scale
    boxes[:, 2:] += boxes[:, :2]
    return boxes, weights[good]


def _people_detector(hog: Any | None, levels: int = 64) -> Any:
    """``hog``, or OpenCV's HOG people detector (its default window and blocks) with at most ``levels``
    pyramid levels."""
    import cv2

    if hog is None:
        hog = cv2.HOGDescriptor((64, 128), (16, 16), (8, 8), (8, 8), 9, 1, -1, 0, 0.2, True, levels, False)
        hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    return hog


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
    gray, scale = _hog_gray(image, min_height, max_side)
    return _image_boxes(*_hog_rects(_people_detector(hog), gray, win_stride, scale_step), scale, min_weight)


def search_regions(near: np.ndarray, width: int, height: int, *, margin: float, shrink: float,
                   scale_step: float) -> list[tuple[int, int, int, int, float]]:
    """Where HOG looks for the people of boxes ``near`` (N, 4, in the HOG image's pixels, ``width`` x ``height``):
    each box grown by ``margin`` of its height on every side, overlapping regions joined, each with the
    factor its crop is shrunk by before the detector's pyramid starts (a power of ``scale_step``, so that people
    down to 1/``shrink`` of its smallest box's height are still found): (x0, y0, x1, y1, factor) each."""
    regions = []
    for x0, y0, x1, y1 in np.asarray(near, dtype=np.float64).reshape(-1, 4):
        grow = margin * (y1 - y0)
        level = max(0, int(np.floor(np.log(max((y1 - y0) / (128.0 * shrink), 1.0)) / np.log(scale_step))))
        regions.append([max(0.0, x0 - grow), max(0.0, y0 - grow), min(float(width), x1 + grow),
                        min(float(height), y1 + grow), scale_step ** level])
    joined = True
    while joined:  # join overlapping regions until none overlap (a few boxes a frame)
        joined = False
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                a, b = regions[i], regions[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    regions[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]), min(a[4], b[4])]
                    del regions[j]
                    joined = True
                    break
            if joined:
                break
    out = []
    for x0, y0, x1, y1, f in regions:  # at least the detector's window at the region's first level
        x0, x1 = _at_least(x0, x1, 64.0 * f, float(width))
        y0, y1 = _at_least(y0, y1, 128.0 * f, float(height))
        out.append((int(np.floor(x0)), int(np.floor(y0)), int(np.ceil(x1)), int(np.ceil(y1)), f))
    return out


def _at_least(lo: float, hi: float, size: float, limit: float) -> tuple[float, float]:
    """The interval [lo, hi] grown about its centre to ``size`` (if shorter), kept inside [0, limit]."""
    if hi - lo >= size:
        return lo, hi
    lo = min(max(0.0, 0.5 * (lo + hi - size)), max(0.0, limit - size))
    return lo, min(limit, lo + size)


def detect_people_near(image: np.ndarray, near: np.ndarray, *, hog: Any | None = None,
                       min_height: int = MIN_PERSON_HEIGHT, min_weight: float = 0.3, margin: float = 0.5,
                       shrink: float = 1.22, levels: int = 9, max_cost: float = 0.5, win_stride: int = 8,
                       max_side: int = 1280, scale_step: float = 1.05) -> tuple[np.ndarray, np.ndarray]:
    """HOG people detections of ``image`` (as :func:`detect_people`) looked for only around the boxes ``near``
    (N, 4, in the image's pixels: a nearby frame's people): in each box grown by ``margin`` of its height on every
    side, on ``levels`` pyramid levels from people 1/``shrink`` of the box's height up (9 levels of 1.05: about
    1.5x).  When those regions would cost more than ``max_cost`` of the whole frame's detection (their pixels over
    the squared shrink factor, against the frame's), the whole frame is detected instead; with no box near,
    nothing is."""
    import cv2

    near = np.asarray(near, dtype=np.float64).reshape(-1, 4)
    if len(near) == 0:
        return np.zeros((0, 4)), np.zeros(0)
    gray, scale = _hog_gray(image, min_height, max_side)
    h, w = gray.shape
    regions = search_regions(near * scale, w, h, margin=margin, shrink=shrink, scale_step=scale_step)
    cost = sum((x1 - x0) * (y1 - y0) / f ** 2 for x0, y0, x1, y1, f in regions)
    if cost > max_cost * w * h:
        return detect_people(image, hog=hog, min_height=min_height, min_weight=min_weight, win_stride=win_stride,
                             max_side=max_side, scale_step=scale_step)
    hog = _people_detector(None, levels)
    found, found_weights = [np.zeros((0, 4))], [np.zeros(0)]
    for x0, y0, x1, y1, f in regions:
        crop = gray[y0:y1, x0:x1]
        if f > 1.0:
            crop = cv2.resize(crop, (max(1, round((x1 - x0) / f)), max(1, round((y1 - y0) / f))),
                              interpolation=cv2.INTER_AREA)
        rects, weights = _hog_rects(hog, crop, win_stride, scale_step)
        found.append(rects * np.array([(x1 - x0) / crop.shape[1], (y1 - y0) / crop.shape[0]] * 2) + [x0, y0, 0, 0])
        found_weights.append(weights)
    return _image_boxes(np.concatenate(found), np.concatenate(found_weights), scale, min_weight)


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

    The people detector runs on every ``detect_every``-th frame (and the last one).  What a frame in between
    masks is ``between``'s choice:

    - ``shift``: the union of the boxes found on the detection frames before and after it, so a person
      walking between them stays covered.  Each detection frame's boxes follow the image to the frame in
      between: shifted by the global translation between the two images (phase correlation of small grey
      copies, the longer side ``SHIFT_SIDE`` pixels), and dropped when the two views share too little for one
      (correlation peak below ``MIN_SHIFT_RESPONSE``: a fast turn), so a camera turning between detections
      does not carry boxes onto what has moved into their place.
    - ``detect``: the detection frames are probes.  A frame between two probes that found nobody masks
      nobody; one next to a probe that found someone is detected itself, as with ``detect_every=1``.  On a
      video with few people the detector runs on about one frame in ``detect_every``, on a crowded one on
      nearly every frame, and a frame's boxes are always its own.
    - ``near``: as ``detect``, but a frame between probes looks for people only around the boxes the probes
      before and after it found (:func:`detect_people_near`); somebody whom neither probe found is left to
      the next probe.  The boxes are still the frame's own.

    Frames may be asked for in any order: the result of a frame depends only on its index.  ``detect_every=1``
    detects on every frame.  The defaults are probes (``DETECT_EVERY``, ``DETECT_BETWEEN``).
    """

    #: what a frame between detection frames masks (see the class doc)
    BETWEEN = ("shift", "detect", "near")
    #: ... in words, for ``describe``
    BETWEEN_DESCRIPTIONS = {
        "shift": "shifted by phase correlation",
        "detect": "its own detection when a detection frame around it found someone, else none",
        "near": "its own detection around the boxes the detection frames around it found, else none"}

    #: longer side (pixels) of the grey copies the boxes' shift is measured on
    SHIFT_SIDE = 160
    #: phase-correlation peak below which two frames are taken to share too little for one shift
    MIN_SHIFT_RESPONSE = 0.2

    name = "classical"

    def __init__(self, sequence: Sequence, *, people: bool = True, sky: bool = True,
                 min_person_height: int = MIN_PERSON_HEIGHT, min_person_share: float = MIN_PERSON_SHARE,
                 min_weight: float = 0.3, box_pad: float = 0.1, detect_every: int = DETECT_EVERY,
                 between: str = DETECT_BETWEEN,
                 **kw: Any):
        super().__init__(sequence, **kw)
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
        if between not in self.BETWEEN:
            raise ConfigError(f"mask between must be one of {', '.join(self.BETWEEN)}, got {between!r}")
        self.between = between
        self._hog = _people_detector(None)
        self._boxes: dict[int, np.ndarray] = {}  # detection frame -> boxes
        self._small: dict[int, np.ndarray] = {}  # detection frame -> its small grey copy (SHIFT_SIDE)

    def detection_frames(self, index: int) -> tuple[int, ...]:
        """The frames whose people boxes frame ``index`` masks: itself, the detection frames around it
        (``between=shift``), or none (``between=detect`` between two detection frames that found nobody)."""
        around = self.probes_around(index)
        if around == (index,) or self.between == "shift":
            return around
        return (index,) if any(len(self.people_boxes(f)) for f in around) else ()

    def probes_around(self, index: int) -> tuple[int, ...]:
        """The probes (detection frames) before and after frame ``index``; itself when it is one."""
        k, last = self.detect_every, len(self.sequence) - 1
        if k == 1 or index % k == 0 or index == last:
            return (index,)
        before = index - index % k
        return (before, min(before + k, last))

    def people_boxes(self, frame: int, image: np.ndarray | None = None) -> np.ndarray:
        """HOG boxes (N, 4) of detection frame ``frame``, computed once per run (a few floats a frame)."""
        if frame not in self._boxes:
            probes = self.probes_around(frame)
            if self.between == "near" and probes != (frame,):
                near = np.concatenate([self.people_boxes(p) for p in probes])
                boxes, _ = detect_people_near(self._image(frame, image), near, hog=self._hog,
                                              min_height=self.min_person_height, min_weight=self.min_weight)
            else:
                boxes, _ = detect_people(self._image(frame, image), hog=self._hog,
                                         min_height=self.min_person_height, min_weight=self.min_weight)
            self._boxes[frame] = boxes
        return self._boxes[frame]

    def people_frames(self) -> list[int]:
        """The frames the people detector has run on so far, in index order."""
        return sorted(self._boxes)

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
            boxes = np.concatenate([np.zeros((0, 4))] + [self.moved_boxes(f, index, image)
                                                         for f in self.detection_frames(index)])
            if len(boxes):
                keep &= boxes_to_keep(boxes, H, W, self.box_pad)
        if self.sky:
            keep &= ~segment_sky(image)
        return keep

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "people": self.people, "sky": self.sky,
                "min_person_height": self.min_person_height, "min_person_share": self.min_person_share,
                "min_weight": self.min_weight, "box_pad": self.box_pad,
                "detect_every": self.detect_every, "between": self.between if self.detect_every > 1 else None,
                "boxes_between_detections": None if self.detect_every == 1 else
                self.BETWEEN_DESCRIPTIONS[self.between]}
