"""The prior switches as one config mixin, and their resolution for a sequence.

A reconstructor's ``Config`` inherits :class:`PriorSettings` to get the
contract keys (``--set mask=... depth=... depth_noise=... depth_scale_error=...
calib=...``) and calls :func:`resolve_priors` once per run; the returned
:class:`Priors` carries the providers and a record of what was used, which
goes into ``result.json`` (``details.priors``) so no comparison hides that a
method had a prior the others lacked.

Defaults (``auto``) are what a real video would have, on every sequence,
synthetic or real:

- ``mask=auto`` is ``classical`` (HOG people + a colour sky segmenter, no
  model and no ground truth);
- ``depth=auto`` is ``off``: no depth prior, even when the sequence has a
  ``depth/`` folder (the synthetic ground truth, or the sensor depth that
  7-Scenes and TUM imports write, which is not registered to the colour
  camera).

Oracle information is used only when asked for: ``mask=oracle`` (semantic
labels), ``depth=oracle`` (ground-truth depth corrupted like a learned model,
:data:`~reconstructors.priors.depth.ORACLE_LEARNED_LIKE`: 10% smooth noise,
5% per-frame scale jitter, 2% holes, global scale 25% off), and the sensor
depth only with ``depth=file``.  An oracle level left unset (``None``) takes
the learned-like value; set it to 0 for exact ground truth.

The record's ``input`` names the input condition of the run, for tables and
reports (:data:`INPUT_CONDITIONS`): ``monocular`` (images only, masks from
any provider), ``rgbd`` (``depth=file``: a depth sensor), ``simulated-depth``
(``depth=oracle``: a simulated learned prior from ground truth) or
``learned-depth`` (``depth=learned``: a depth model run on the images, or
``depth=file`` on a folder that ``wildbench models import-depth`` filled with a
model's predictions).

``depth_model=`` and ``mask_model=`` take a local model folder or a Hugging
Face hub id ``org/name[@revision]`` (:mod:`reconstructors.priors.models`); a
hub model must be in the hub cache or fetchable when the config is made, else
the config is refused (CLI exit 2) with the ``wildbench models pull`` command
that fetches it.  The record holds the model's commit and the SHA-256 of its
files.  ``prior_cache`` keeps the learned models' predictions per sequence
for later runs and seeds (:mod:`reconstructors.priors.cache`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from reconstructors.priors.depth import ORACLE_LEARNED_LIKE, DepthProvider, make_depth_provider
from reconstructors.priors.classical_masks import DETECT_BETWEEN, DETECT_EVERY, MIN_PERSON_HEIGHT, MIN_PERSON_SHARE
from reconstructors.priors.masks import MaskProvider, make_mask_provider
from wildbench.core.config import help_text as _h
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Sequence

SYNTHETIC_GENERATORS = ("wildbench.synth", "wildbench.tiny")
#: What ``mask=auto`` and ``depth=auto`` resolve to, on every sequence: what a real video would have.
AUTO_MASK = "classical"
AUTO_DEPTH = "off"
#: ``depth=`` value -> the input condition recorded as ``details.priors.input``.
INPUT_CONDITIONS = {"off": "monocular", "file": "rgbd", "oracle": "simulated-depth", "learned": "learned-depth"}


@dataclass(kw_only=True)
class PriorSettings:
    """Config fields for masks, depth priors and calibration (mix into a reconstructor's ``Config``)."""

    mask: Literal["auto", "off", "oracle", "file", "classical", "learned"] = field(default="auto", metadata=_h(
        "keep-masks: auto (= classical, on every sequence: what a real video would have), off, oracle (the "
        "sequence's semantics/ labels), file, classical (HOG people + sky from colour), learned"))
    mask_classes: str = field(default="", metadata=_h(
        "masked classes, comma-separated (default pedestrian,rider,vehicle,animal,sky)"))
    mask_dilate: int = field(default=0, metadata=_h("grow masked areas by this many pixels"))
    mask_detect_every: int = field(default=DETECT_EVERY, metadata=_h(
        "mask=classical: run the people detector on every n-th frame; what a frame between masks is "
        "mask_between's choice (default 4; 1 = every frame)"))
    mask_between: Literal["shift", "detect", "near"] = field(default=DETECT_BETWEEN, metadata=_h(
        "mask=classical with mask_detect_every > 1, a frame between detection frames: detect (the detection "
        "frames are probes: the frame is detected itself when a probe around it found someone, else masks "
        "nobody; the default), near (as detect, but the frame is searched only around the probes' boxes) or "
        "shift (the union of the probes' boxes, moved by the global image shift)"))
    mask_min_height: int = field(default=MIN_PERSON_HEIGHT, metadata=_h(
        "mask=classical: the smallest person (pixels tall, at the sequence's size) the people detector looks for; "
        "smaller people cost more (the frame is upsampled so they fill the detector's 128-pixel window)"))
    mask_min_height_share: float = field(default=MIN_PERSON_SHARE, metadata=_h(
        "mask=classical: ... and as a share of the frame's height; the larger of the two limits applies "
        "(default 1/3: 96 pixels at 512x288, mask_min_height's 64 at 256x144, so the detector's cost per frame "
        "is about the same at every size; 0: mask_min_height alone)"))
    mask_folder: str = field(default="", metadata=_h("mask=file: folder of PNGs (default: the sequence's masks/)"))
    mask_model: str = field(default="", metadata=_h(
        "mask=learned: a local transformers segmentation model folder, or a Hugging Face hub id org/name[@revision] "
        "(SegFormer, Mask2Former; known presets and their pinned revisions: wildbench models list); also "
        "mask.model=", aliases=("mask.model",)))
    depth: Literal["auto", "off", "oracle", "file", "learned"] = field(default="auto", metadata=_h(
        "depth prior: auto (= off, on every sequence: what a real video would have), off, oracle (ground truth "
        "corrupted like a learned model; recorded as input simulated-depth), file (the sequence's depth/, e.g. "
        "a 7-Scenes/TUM sensor; recorded as input rgbd), learned (recorded as input learned-depth)"))
    depth_noise: float | None = field(default=None, metadata=_h(
        "oracle: smooth multiplicative noise (relative std; unset = 0.10)"))
    depth_scale_error: float | None = field(default=None, metadata=_h(
        "oracle: global scale error (0.25 = 25% too far; unset = 0.25)"))
    depth_scale_jitter: float | None = field(default=None, metadata=_h(
        "oracle: per-frame log-scale std (unset = 0.05)"))
    depth_holes: float | None = field(default=None, metadata=_h("oracle: fraction of pixels unknown (unset = 0.02)"))
    depth_folder: str = field(default="", metadata=_h("depth=file: folder of depth files (default: depth/)"))
    depth_model: str = field(default="", metadata=_h(
        "depth=learned: a local Depth Anything model folder, or a Hugging Face hub id org/name[@revision] (known "
        "presets and their pinned revisions: wildbench models list; offline, a model must be in the hub cache: "
        "wildbench models pull ID); also depth.model=", aliases=("depth.model",)))
    prior_cache: str = field(default="on", metadata=_h(
        "learned depth and masks: keep each frame's prediction for later runs and seeds: on (<wildbench cache>/"
        "priors/<sequence>/, the cache being $WILDBENCH_CACHE or ~/.cache/wildbench), off, or a folder"))
    calib: Literal["auto", "sequence"] = field(default="auto", metadata=_h(
        "intrinsics: auto (self-calibration from the images, paper Sec. III-A) or sequence (sequence.json)"))
    intrinsics: str = field(default="", metadata=_h(
        "known camera, skipping self-calibration whatever calib says: 'f' (focal in pixels, principal point at "
        "the image centre) or 'fx,fy,cx,cy' (pixels, OpenCV pixel centres as in COLMAP's PINHOLE)"))


    def check_priors(self) -> None:
        """Raise ValueError (or ConfigError) for settings that cannot work on any sequence (a config's
        ``__post_init__`` calls this, so a bad value exits before any run): a learned model that is not a
        model folder, nor in the Hugging Face cache, nor fetchable now (:func:`~.models.check_models`)."""
        if self.mask == "learned" and not self.mask_model:
            raise ValueError("mask=learned needs mask_model=<local model folder or hub id>")
        if self.depth == "learned" and not self.depth_model:
            raise ValueError("depth=learned needs depth_model=<local model folder or hub id>")
        if self.mask_detect_every < 1:
            raise ValueError(f"mask_detect_every={self.mask_detect_every} must be >= 1")
        if self.mask_min_height < 16:
            raise ValueError(f"mask_min_height={self.mask_min_height} must be >= 16 (pixels)")
        if not 0.0 <= self.mask_min_height_share < 1.0:
            raise ValueError(f"mask_min_height_share={self.mask_min_height_share} must be in [0, 1)")
        if not self.prior_cache.strip():
            raise ValueError("prior_cache must be on, off or a folder")
        # a model that is neither a folder nor cached nor fetchable stops here, before any work: one line
        # (ModelUnavailable, a ConfigError) naming the command that fetches it
        from reconstructors.priors.models import check_models

        check_models({**({"depth_model": self.depth_model} if self.depth == "learned" else {}),
                      **({"mask_model": self.mask_model} if self.mask == "learned" else {})})


@dataclass(kw_only=True)
class Priors:
    """The providers for one run and what was used (``record`` goes into ``result.json``)."""

    mask: MaskProvider
    depth: DepthProvider | None
    record: dict[str, Any]


def is_synthetic(sequence: Sequence) -> bool:
    """Whether the sequence comes from one of wildbench's generators (its ground truth is exact)."""
    return str(sequence.info.extra.get("generator", "")) in SYNTHETIC_GENERATORS


def resolve_priors(sequence: Sequence, settings: PriorSettings, *, seed: int = 0) -> Priors:
    """The mask and depth providers ``settings`` ask for on ``sequence`` (``auto`` resolved, see module doc).

    Raises ConfigError for inconsistent settings (e.g. ``mask=learned`` without
    ``mask_model``) and InputError when the sequence lacks what a provider needs
    (``mask=oracle`` without ``semantics/``, ``depth=file`` without ``depth/``).
    """
    synthetic = is_synthetic(sequence)
    mask = AUTO_MASK if settings.mask == "auto" else settings.mask
    mask_options: dict[str, Any] = {"dilate": settings.mask_dilate}
    if mask in ("oracle", "learned") and settings.mask_classes:
        mask_options["classes"] = settings.mask_classes
    if mask == "classical":
        mask_options["detect_every"] = settings.mask_detect_every
        mask_options["between"] = settings.mask_between
        mask_options["min_person_height"] = settings.mask_min_height
        mask_options["min_person_share"] = settings.mask_min_height_share
    if mask == "file" and settings.mask_folder:
        mask_options["folder"] = settings.mask_folder
    if mask == "learned":
        if not settings.mask_model:
            raise ConfigError("mask=learned needs mask_model=<local model folder or hub id>")
        mask_options["model"] = settings.mask_model
        mask_options["cache"] = settings.prior_cache
    mask_provider = make_mask_provider(mask, sequence, **mask_options)

    depth = AUTO_DEPTH if settings.depth == "auto" else settings.depth
    depth_options: dict[str, Any] = {}
    if depth == "oracle":
        levels = {"noise": settings.depth_noise, "scale_error": settings.depth_scale_error,
                  "scale_jitter": settings.depth_scale_jitter, "holes": settings.depth_holes}
        depth_options = {k: ORACLE_LEARNED_LIKE[k] if v is None else float(v) for k, v in levels.items()}
        depth_options["seed"] = seed
    elif depth == "file" and settings.depth_folder:
        depth_options["folder"] = settings.depth_folder
    elif depth == "learned":
        if not settings.depth_model:
            raise ConfigError("depth=learned needs depth_model=<local model folder or hub id>")
        depth_options["model"] = settings.depth_model
        depth_options["cache"] = settings.prior_cache
    depth_provider = make_depth_provider(depth, sequence, **depth_options)

    condition = INPUT_CONDITIONS[depth]
    if depth == "file" and (getattr(depth_provider, "source", None) or {}).get("kind") == "learned":
        condition = INPUT_CONDITIONS["learned"]  # a model's maps imported into a folder, not a sensor's
    record = {"synthetic": synthetic, "input": condition, "mask": mask_provider.describe(),
              "depth": depth_provider.describe() if depth_provider is not None else {"depth": "off"},
              "calib": settings.calib, "requested": {"mask": settings.mask, "depth": settings.depth}}
    return Priors(mask=mask_provider, depth=depth_provider, record=record)
