"""Depth providers (paper Sec. III-B.3): frame, intrinsics -> metric z-depth map.

Output: float32 (H, W) z-depth in metres (distance along the optical axis),
``NaN`` = unknown.  Inputs with non-finite or non-positive values are read as
unknown.  After each provider's own work, values above ``outlier_factor``
(paper code: 10) times the frame's median valid depth are dropped (set to
unknown): a far outlier is no prior at all for the BA.

Providers, by the name of config key ``depth=``:

- ``off``: :func:`make_depth_provider` returns ``None``.
- ``oracle``: the sequence's ground-truth ``depth/`` with seeded corruption
  (:class:`OracleDepth`), so a prior's error can be swept.
- ``file``: depth files of a real sensor or a model run offline: the
  sequence's ``depth/<stem>.npy`` (metres), or any ``folder`` with a file
  ``pattern`` (``{stem}``, ``{index}``, ``{name}``): ``.npy`` in metres, or
  16-bit PNG scaled by ``png_scale`` (7-Scenes: millimetres, 0.001; 65535 and
  0 = invalid).
- ``learned``: Depth Anything V2 (or any ``AutoModelForDepthEstimation``) read
  through ``transformers`` from a local folder or a Hugging Face hub id
  (:class:`LearnedDepth`, :mod:`.models`), its predictions cached per sequence (:mod:`.cache`).

Errors: a missing, unreadable or wrong-size file raises
:class:`~reconstructors.priors.errors.PriorFileError` naming the file; a frame
without a single valid depth raises
:class:`~reconstructors.priors.errors.FrameUnusable`
(:meth:`DepthProvider.depth_or_none` warns and returns ``None`` instead).
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from reconstructors.priors.errors import FrameSkippedWarning, FrameUnusable, PriorFileError
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.sequence import Intrinsics, Sequence

if TYPE_CHECKING:
    from reconstructors.priors.cache import PredictionCache

#: Oracle corruption that resembles a learned monocular model's error (the synthetic default):
#: 10% smooth multiplicative noise, 5% per-frame scale jitter, 2% holes, and a global scale
#: 25% off (an unknown scale: the BA's per-frame alignment must absorb it).
ORACLE_LEARNED_LIKE: dict[str, float] = {"noise": 0.10, "scale_jitter": 0.05, "holes": 0.02, "scale_error": 0.25}


#: The file that ``wildbench models import-depth`` (:mod:`.external`) writes into a depth folder it fills:
#: where the maps came from, so a run records a model's depth as ``learned-depth``, not as a sensor's.
DEPTH_SOURCE_FILE = "depth_source.json"


def depth_folder_source(folder: str | Path) -> dict[str, Any] | None:
    """The :data:`DEPTH_SOURCE_FILE` record of a depth folder, or None when it has none (or it is unreadable)."""
    import json

    try:
        data = json.loads((Path(folder) / DEPTH_SOURCE_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def clip_outliers(depth: np.ndarray, factor: float) -> np.ndarray:
    """``depth`` with non-finite, non-positive and > ``factor`` x median values set to NaN (float32)."""
    d = np.asarray(depth, dtype=np.float32).copy()
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    if factor > 0 and np.isfinite(d).any():
        med = np.nanmedian(d)
        with np.errstate(invalid="ignore"):
            d[d > factor * med] = np.nan
    return d


class DepthProvider(ABC):
    """Frame index (+ intrinsics, optional RGB image) -> float32 z-depth (H, W), NaN = unknown."""

    name: ClassVar[str]

    def __init__(self, sequence: Sequence, *, outlier_factor: float = 10.0):
        if outlier_factor < 0:
            raise ConfigError(f"outlier_factor must be >= 0 (0 = keep all), got {outlier_factor}")
        self.sequence = sequence
        self.outlier_factor = float(outlier_factor)

    @abstractmethod
    def _depth(self, index: int, intrinsics: Intrinsics | None, image: np.ndarray | None) -> np.ndarray:
        """The raw depth of frame ``index`` (any float; invalid = non-finite or <= 0)."""

    def depth(self, index: int, intrinsics: Intrinsics | None = None, image: np.ndarray | None = None) -> np.ndarray:
        """Metric z-depth of frame ``index``, float32 (H, W), NaN = unknown, outliers dropped.

        ``intrinsics`` are the camera the reconstruction uses (models that need
        a focal length take it from here, else from the sequence); ``image``
        (RGB uint8) saves re-reading the frame.
        """
        if not 0 <= index < len(self.sequence):
            raise IndexError(f"frame {index} out of range (sequence has {len(self.sequence)})")
        raw = np.asarray(self._depth(index, intrinsics, image))
        H, W = self.sequence.height, self.sequence.width
        if raw.shape != (H, W):
            raise PriorFileError(self.sequence.image_path(index), f"{self.name} depth is {raw.shape}, "
                                 f"expected ({H}, {W})", frame=index)
        d = clip_outliers(raw, self.outlier_factor)
        if not np.isfinite(d).any():
            raise FrameUnusable(index, f"{self.name} depth has no valid pixel")
        return d

    def depth_or_none(self, index: int, intrinsics: Intrinsics | None = None,
                      image: np.ndarray | None = None) -> np.ndarray | None:
        """:meth:`depth`, or ``None`` with a :class:`FrameSkippedWarning` when the frame has no valid depth."""
        try:
            return self.depth(index, intrinsics, image)
        except FrameUnusable as exc:
            warnings.warn(f"no depth prior: {exc}", FrameSkippedWarning, stacklevel=2)
            return None

    def describe(self) -> dict[str, Any]:
        """Settings for ``result.json``."""
        return {"depth": self.name, "outlier_factor": self.outlier_factor}


def _sequence_depth(sequence: Sequence, index: int) -> np.ndarray:
    try:
        return sequence.read_depth(index)
    except InputError as exc:
        raise PriorFileError(exc.path, str(exc).split(": ", 1)[-1], frame=index) from None


def smooth_field(rng: np.random.Generator, height: int, width: int, cells: int) -> np.ndarray:
    """A zero-mean, unit-std, low-frequency random field (H, W) float32: Gaussian values on a
    grid of about ``cells`` cells along the longer side, bicubically upsampled."""
    import cv2

    gh = max(2, round(cells * height / max(height, width))) + 1
    gw = max(2, round(cells * width / max(height, width))) + 1
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    field = cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC)
    field -= field.mean()
    return field / max(float(field.std()), 1e-6)


class OracleDepth(DepthProvider):
    """``depth=oracle``: ground-truth depth with seeded corruption (config keys in brackets).

    ``D = D_gt * (1 + scale_error) * exp(j_i) * exp(noise * n_i(x))``, then holes:

    - ``scale_error`` [``depth_scale_error``]: one global factor, the same for every frame
      (0.25 = every depth 25% too far); an unknown scale for a monocular method.
    - ``scale_jitter``: per-frame log-scale ``j_i ~ N(0, scale_jitter^2)``.
    - ``noise`` [``depth_noise``]: smooth multiplicative noise; ``n_i`` is a
      unit-std low-frequency field (:func:`smooth_field`, ``noise_cells`` cells
      across), so the per-pixel relative error has std ~ ``noise``.
    - ``holes``: fraction of pixels made unknown, in smooth blobs (a second
      field thresholded at its ``1 - holes`` quantile).

    Frame ``i`` uses ``numpy.random.default_rng([seed, i])``: the same seed
    gives the same corruption whatever order frames are read in.  Levels that
    resemble a learned model: :data:`ORACLE_LEARNED_LIKE`.
    """

    name = "oracle"

    def __init__(self, sequence: Sequence, *, noise: float = 0.0, scale_error: float = 0.0,
                 scale_jitter: float = 0.0, holes: float = 0.0, noise_cells: int = 6, seed: int = 0, **kw: Any):
        super().__init__(sequence, **kw)
        if not sequence.has("depth"):
            raise InputError(sequence.root / "depth", "depth=oracle needs the sequence's depth/ ground truth")
        source = depth_folder_source(sequence.root / "depth")
        if source is not None and source.get("kind") == "learned":
            what = source.get("predictor") or "imported"
            raise InputError(sequence.root / "depth", f"holds a model's predictions ({what}), not ground truth: "
                             "use depth=file, not depth=oracle")
        if noise < 0 or scale_jitter < 0:
            raise ConfigError(f"depth noise and scale_jitter must be >= 0, got {noise}, {scale_jitter}")
        if scale_error <= -1:
            raise ConfigError(f"depth_scale_error must be > -1 (a positive scale), got {scale_error}")
        if not 0 <= holes < 1:
            raise ConfigError(f"depth holes must be in [0, 1), got {holes}")
        self.noise, self.scale_error, self.scale_jitter, self.holes = noise, scale_error, scale_jitter, holes
        self.noise_cells, self.seed = int(noise_cells), int(seed)

    def _depth(self, index: int, intrinsics: Intrinsics | None, image: np.ndarray | None) -> np.ndarray:
        d = _sequence_depth(self.sequence, index).astype(np.float32).copy()
        rng = np.random.default_rng([self.seed, index])
        H, W = d.shape
        jitter = float(np.exp(self.scale_jitter * rng.standard_normal()))
        field = smooth_field(rng, H, W, self.noise_cells)
        d *= np.float32((1.0 + self.scale_error) * jitter)
        if self.noise > 0:
            d *= np.exp(np.float32(self.noise) * field)
        if self.holes > 0:
            blobs = smooth_field(rng, H, W, 2 * self.noise_cells)
            d[blobs > np.quantile(blobs, 1.0 - self.holes)] = np.nan
        return d

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "noise": self.noise, "scale_error": self.scale_error,
                "scale_jitter": self.scale_jitter, "holes": self.holes, "noise_cells": self.noise_cells,
                "seed": self.seed}


class FileDepth(DepthProvider):
    """``depth=file``: the sequence's ``depth/`` (.npy, metres), or ``folder`` + ``pattern``."""

    name = "file"

    def __init__(self, sequence: Sequence, *, folder: str | Path | None = None, pattern: str | None = None,
                 png_scale: float = 0.001, png_invalid: int = 65535, **kw: Any):
        super().__init__(sequence, **kw)
        self.folder = Path(folder) if folder else None
        if self.folder is None and not sequence.has("depth"):
            raise InputError(sequence.root / "depth", "depth=file: the sequence has no depth/ folder (give folder=)")
        if self.folder is not None and not self.folder.is_dir():
            raise InputError(self.folder, "depth=file: depth folder does not exist")
        self.pattern = pattern or "{stem}.npy"
        self.png_scale, self.png_invalid = float(png_scale), int(png_invalid)

    def path(self, index: int) -> Path:
        frame = self.sequence.frames[index]
        return (self.folder or self.sequence.root / "depth") / self.pattern.format(
            stem=frame.stem, index=index, name=Path(frame.image).name)

    def _depth(self, index: int, intrinsics: Intrinsics | None, image: np.ndarray | None) -> np.ndarray:
        if self.folder is None and self.pattern == "{stem}.npy":
            return _sequence_depth(self.sequence, index)
        import cv2

        path = self.path(index)
        if not path.is_file():
            raise PriorFileError(path, "missing depth file", frame=index)
        if path.suffix == ".npy":
            try:
                d = np.load(path, allow_pickle=False).astype(np.float32)
            except (OSError, ValueError) as exc:
                raise PriorFileError(path, f"unreadable depth ({exc})", frame=index) from None
        else:
            raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if raw is None or raw.ndim != 2:
                raise PriorFileError(path, "unreadable depth image (expected one 16-bit channel)", frame=index)
            d = raw.astype(np.float32) * np.float32(self.png_scale)
            d[(raw == self.png_invalid) | (raw == 0)] = np.nan
        if d.shape != (self.sequence.height, self.sequence.width):
            raise PriorFileError(path, f"depth is {d.shape}, expected ({self.sequence.height}, {self.sequence.width})",
                                 frame=index)
        return d

    @property
    def source(self) -> dict[str, Any] | None:
        """The folder's :data:`DEPTH_SOURCE_FILE` record (maps imported from a model), or None."""
        return depth_folder_source(self.folder or self.sequence.root / "depth")

    def describe(self) -> dict[str, Any]:
        out = {**super().describe(), "folder": str(self.folder or self.sequence.root / "depth"),
               "pattern": self.pattern}
        if self.source is not None:
            out["source"] = self.source
        return out


class LearnedDepth(DepthProvider):
    """``depth=learned``: Depth Anything V2 (``AutoModelForDepthEstimation``) from a local folder or a
    Hugging Face hub id (``org/name[@revision]``, resolved through the hub cache: :mod:`.models`).

    ``kind`` says what the model predicts (``auto`` reads the config's
    ``depth_estimation_type``, Depth Anything's own field, default relative):

    - ``relative`` (Depth Anything V2 base checkpoints): an affine-invariant
      disparity (larger = nearer).  It is turned into depth as ``1 / disparity``,
      ignoring the unknown shift, pixels with disparity below ``min_disparity``
      of the frame's maximum (sky, far background) become unknown, and the
      map is divided by its median: the result has median 1 and an unknown
      scale, which the BA's per-frame alignment (:mod:`reconstructors.priors.scale`)
      absorbs.  It is not metric; use it with alignment only.
    - ``metric`` (the Depth Anything V2 metric checkpoints): metres.  The model
      never sees the intrinsics; with ``reference_focal`` set (the focal, in
      pixels at this image size, of the camera the model was trained for) the
      output is rescaled by ``f / reference_focal`` as a canonical-camera model
      (Metric3D) would be.

    Without a ``preprocessor_config.json`` the image is resized to
    ``input_size`` (518) on its longer side, a multiple of 14, ImageNet-normalised.

    ``cache`` (``on``, ``off``/None, a folder, or a :class:`~.cache.PredictionCache`) keeps the model's
    prediction of each frame, at the model's resolution, for later runs (:mod:`.cache`); a frame read
    from it gives exactly the depth a fresh prediction gives.
    """

    name = "learned"

    def __init__(self, sequence: Sequence, *, model: str | Path, kind: Literal["auto", "relative", "metric"] = "auto",
                 input_size: int = 518, min_disparity: float = 0.01, reference_focal: float | None = None,
                 device: str = "cpu", cache: "str | Path | PredictionCache | None" = None, **kw: Any):
        super().__init__(sequence, **kw)
        from reconstructors.priors.inference import load_local_model
        from reconstructors.priors.models import resolve_model

        self.source = resolve_model(model, "depth_model")
        self.model_path = self.source.path
        self.model, self.processor = load_local_model(self.model_path, "AutoModelForDepthEstimation")
        self.device = device
        self.model.to(device)
        if kind == "auto":
            kind = "metric" if getattr(self.model.config, "depth_estimation_type", "relative") == "metric" \
                else "relative"
        if kind not in ("relative", "metric"):
            raise ConfigError(f"depth kind {kind!r} is not one of auto, relative, metric")
        self.kind, self.input_size = kind, int(input_size)
        self.min_disparity, self.reference_focal = float(min_disparity), reference_focal
        self.cache = self._make_cache(cache)

    def _make_cache(self, cache: "str | Path | PredictionCache | None") -> "PredictionCache | None":
        from reconstructors.priors.cache import PredictionCache, make_cache

        if cache is None or isinstance(cache, PredictionCache):
            return cache
        return make_cache(str(cache), self.sequence, "depth", self.cache_fields())

    def cache_fields(self) -> dict[str, Any]:
        """What the stored prediction depends on (the cache key, :mod:`.cache`)."""
        from reconstructors.priors.models import prediction_key

        return prediction_key("predicted_depth at the model's resolution, float32", self.source, self.model_path,
                              self.processor, self.input_size, self.device)

    def infer(self, image: np.ndarray) -> np.ndarray:
        """The model's raw output at its own resolution (h, w) float32 (what the cache stores)."""
        import torch

        from reconstructors.priors.inference import preprocess

        x = preprocess(image, self.processor, self.input_size, 14).to(self.device)
        with torch.inference_mode():
            pred = self.model(pixel_values=x).predicted_depth
        return pred[0].float().cpu().numpy()

    @staticmethod
    def upsample(raw: np.ndarray, height: int, width: int) -> np.ndarray:
        """A raw (h, w) prediction bilinearly resized to (height, width), float32."""
        import torch

        with torch.inference_mode():
            pred = torch.nn.functional.interpolate(torch.from_numpy(np.ascontiguousarray(raw))[None, None],
                                                   size=(height, width), mode="bilinear", align_corners=False)
        return pred[0, 0].numpy().astype(np.float32)

    def predict(self, image: np.ndarray) -> np.ndarray:
        """The model's raw output at image resolution (H, W) float32 (never cached)."""
        H, W = image.shape[:2]
        return self.upsample(self.infer(image), H, W)

    def prediction(self, index: int, image: np.ndarray | None = None) -> np.ndarray:
        """:meth:`predict` of frame ``index``, from the cache when it has it."""
        if self.cache is None:
            return self.predict(self.sequence.read_image(index) if image is None else image)
        raw = self.cache.get(index, lambda: self.infer(self.sequence.read_image(index) if image is None else image),
                             check=lambda a: a.ndim == 2 and a.dtype == np.float32 and min(a.shape) > 0)
        return self.upsample(raw, self.sequence.height, self.sequence.width)

    def _depth(self, index: int, intrinsics: Intrinsics | None, image: np.ndarray | None) -> np.ndarray:
        pred = self.prediction(index, image)
        if self.kind == "metric":
            if self.reference_focal:
                camera = intrinsics or self.sequence.intrinsics
                if camera is None:
                    raise ConfigError("depth reference_focal needs intrinsics (from calibration or the sequence)")
                pred = pred * np.float32(camera.focal / self.reference_focal)
            return pred
        peak = float(np.nanmax(pred)) if np.isfinite(pred).any() else 0.0
        if peak <= 0:
            return np.full(pred.shape, np.nan, np.float32)
        disp = np.where(pred >= self.min_disparity * peak, pred, np.nan)
        d = 1.0 / disp
        return (d / np.nanmedian(d)).astype(np.float32)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "model": str(self.model_path), "kind": self.kind,
                "input_size": self.input_size, "reference_focal": self.reference_focal,
                "model_source": self.source.record(),
                "cache": self.cache.stats if self.cache is not None else {"enabled": False}}


DEPTH_PROVIDERS: dict[str, type[DepthProvider]] = {"oracle": OracleDepth, "file": FileDepth, "learned": LearnedDepth}


def make_depth_provider(name: str, sequence: Sequence, **options: Any) -> DepthProvider | None:
    """The provider for config value ``depth=name`` (off -> ``None``, oracle, file, learned).

    ``options``: ``outlier_factor`` for all; ``noise``, ``scale_error``,
    ``scale_jitter``, ``holes``, ``noise_cells``, ``seed`` (oracle); ``folder``,
    ``pattern``, ``png_scale``, ``png_invalid`` (file); ``model``, ``kind``,
    ``input_size``, ``min_disparity``, ``reference_focal``, ``device``, ``cache`` (learned).
    """
    if name == "off":
        return None
    if name not in DEPTH_PROVIDERS:
        raise ConfigError(f"depth={name!r} is not one of off, {', '.join(DEPTH_PROVIDERS)}")
    try:
        return DEPTH_PROVIDERS[name](sequence, **options)
    except TypeError as exc:
        raise ConfigError(f"depth={name}: {exc}") from None
