"""The PSNR proxy: the paper's novel-view-synthesis protocol with a CPU radiance field.

Protocol (Sec. IV-A.3 item 4 and Table III/IV of the paper, nerfstudio's rules):

1. The sequence is cut into segments of ``segment_frames`` (500) frames; a
   trailing remainder shorter than ``min_segment_frames`` joins the segment before it.
2. Inside each segment, frames whose segment-local index ``i % eval_interval == 0``
   are held out (nerfstudio's ``--eval-mode interval --eval-interval 8``).
3. Poses come from the run's largest model (the one ``trajectory.txt`` shows);
   every other frame is *unregistered* and gets the identity pose (the paper's
   penalty) or, with ``unregistered="first"``, the pose of the run's first
   registered frame (the alternative in the paper's code).
4. A small radiance field (:mod:`metrics.psnr.field`) is fitted to the training
   frames at reduced resolution with the reconstruction's poses and
   intrinsics, the held-out frames are rendered with *their* reconstructed
   poses, and PSNR/SSIM are measured against the real images.

Results are reported per segment and as avg/min/max over segments.  This is a
**proxy** for Nerfacto PSNR (lower resolution, a voxel grid instead of
hash grids and proposal networks, no appearance embeddings, no distortion
model): compare methods with it, never with the paper's absolute numbers.
For the exact protocol export the run with ``wildbench export nerfstudio``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from metrics.psnr.field import FieldSettings, Normalisation, fit_field, make_rays, render_rays
from metrics.psnr.image_metrics import psnr, ssim
from wildbench.core.config import from_overrides, help_text as _help
from wildbench.core.errors import InputError
from wildbench.core.progress import Progress, null_progress
from wildbench.core.psnr_protocol import FramePoses, Unregistered, holdout_mask, run_frame_poses, segment_bounds
from wildbench.core.sequence import Sequence

#: Label that every report of these numbers must carry.
PROXY_LABEL = "PSNR proxy (CPU voxel radiance field, reduced resolution; not Nerfacto)"


@dataclass(kw_only=True)
class PsnrConfig:
    """Settings of the PSNR proxy; the defaults fit one 500-frame segment in about a minute on 2 cores."""

    segment_frames: int = field(default=500, metadata=_help("frames per segment (the paper: 500)"))
    min_segment_frames: int = field(default=50, metadata=_help("a shorter trailing remainder joins the previous segment"))
    eval_interval: int = field(default=8, metadata=_help("hold out segment-local frames with i % eval_interval == 0"))
    unregistered: Unregistered = field(default="identity",
                                       metadata=_help("pose of unregistered frames: identity (paper) or first registered"))
    width: int = field(default=80, metadata=_help("training/rendering width in pixels (height keeps the aspect)"))
    grid_size: int = field(default=96, metadata=_help("voxels per axis of the contracted grid"))
    samples_per_ray: int = field(default=48, metadata=_help("samples along each ray"))
    iterations: int = field(default=1200, metadata=_help("Adam steps per segment"))
    rays_per_batch: int = field(default=1024, metadata=_help("rays per step"))
    lr: float = field(default=0.1, metadata=_help("initial learning rate (decays exponentially to lr_final)"))
    lr_final: float = field(default=0.01, metadata=_help("final learning rate"))
    tv_weight: float = field(default=0.0, metadata=_help("total-variation weight on the grid"))
    near: float = field(default=0.05, metadata=_help("near plane, in units of the camera extent"))
    threads: int = field(default=1, metadata=_help("torch CPU threads"))
    seed: int = field(default=0, metadata=_help("random seed of ray sampling"))

    def __post_init__(self) -> None:
        if self.unregistered not in ("identity", "first"):
            raise ValueError(f"unregistered={self.unregistered!r} must be 'identity' or 'first'")
        for key in ("segment_frames", "eval_interval", "width", "grid_size", "samples_per_ray", "iterations",
                    "rays_per_batch", "threads"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}={getattr(self, key)} must be positive")
        if self.eval_interval < 2:
            raise ValueError("eval_interval must be at least 2 (some frames must be left for training)")

    def field_settings(self) -> FieldSettings:
        return FieldSettings(grid_size=self.grid_size, samples_per_ray=self.samples_per_ray,
                             iterations=self.iterations, rays_per_batch=self.rays_per_batch, lr=self.lr,
                             lr_final=self.lr_final, tv_weight=self.tv_weight, near=self.near)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PsnrConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None = None) -> "PsnrConfig":
        """A config from ``key=value`` strings (``--set``); unknown keys and bad values raise ConfigError."""
        return from_overrides(cls, overrides, what="PsnrConfig")


#: File the metrics command writes into a run folder.
PSNR_FILE = "psnr.json"


@dataclass(kw_only=True)
class SegmentResult:
    """One segment: frames ``[start, stop)``."""

    start: int
    stop: int
    n_train: int
    n_test: int
    n_unregistered: int
    psnr: float  # mean over held-out frames (nerfstudio's eval convention)
    ssim: float
    psnr_per_frame: list[float] = field(default_factory=list)
    wall_s: float = 0.0


@dataclass(kw_only=True)
class PsnrResult:
    """PSNR proxy of one run: avg/min/max over segments, as in the paper's Table III."""

    psnr_avg: float
    psnr_min: float
    psnr_max: float
    ssim_avg: float
    segments: list[SegmentResult]
    config: dict[str, Any]
    n_frames: int
    n_registered: int
    label: str = PROXY_LABEL
    proxy: bool = True
    note: str = ""
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PsnrResult":
        data = dict(data)
        data["segments"] = [SegmentResult(**s) for s in data.get("segments", [])]
        for key in ("psnr_avg", "psnr_min", "psnr_max", "ssim_avg"):  # JSON stores NaN as null
            data[key] = math.nan if data.get(key) is None else float(data[key])
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def columns(self) -> dict[str, float]:
        """Flat columns for results tables (names say ``proxy``)."""
        return {"psnr_proxy_avg": self.psnr_avg, "psnr_proxy_min": self.psnr_min,
                "psnr_proxy_max": self.psnr_max, "ssim_proxy_avg": self.ssim_avg}


def _load_images(sequence: Sequence, indices: np.ndarray, width: int, height: int) -> torch.Tensor:
    """Frames resized to ``width`` x ``height`` (area filter), float RGB (N, H, W, 3) in [0, 1].

    JPEGs are decoded at a reduced scale (libjpeg DCT scaling) when that still exceeds the target size.
    """
    import cv2

    out = np.empty((len(indices), height, width, 3), dtype=np.float32)
    factor = sequence.width / width
    flag = cv2.IMREAD_COLOR
    for reduce, reduced_flag in ((8, cv2.IMREAD_REDUCED_COLOR_8), (4, cv2.IMREAD_REDUCED_COLOR_4),
                                 (2, cv2.IMREAD_REDUCED_COLOR_2)):
        if factor >= reduce:
            flag = reduced_flag
            break
    for k, i in enumerate(indices):
        path = sequence.image_path(int(i))
        bgr = cv2.imread(str(path), flag)
        if bgr is None:
            raise InputError(path, "unreadable or corrupt image")
        small = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
        out[k] = small[:, :, ::-1].astype(np.float32) / 255.0
    return torch.from_numpy(out)


def evaluate_segment(sequence: Sequence, poses: FramePoses, start: int, stop: int, config: PsnrConfig,
                     generator: torch.Generator, progress: Progress = null_progress) -> SegmentResult:
    """Fit on the training frames of ``[start, stop)`` and score the held-out ones."""
    wall0 = time.perf_counter()
    frames = np.arange(start, stop)
    test = holdout_mask(len(frames), config.eval_interval)
    width = int(config.width)
    height = max(1, int(round(sequence.height * width / sequence.width)))
    K = np.stack([poses.intrinsics[int(i)].scaled(width, height).K() for i in frames])
    norm = Normalisation.from_centers(-np.einsum("nji,nj->ni", poses.R[frames], poses.t[frames]))
    images = _load_images(sequence, frames, width, height)
    settings = config.field_settings()
    train = ~test
    o_tr, d_tr = make_rays(poses.R[frames[train]], poses.t[frames[train]], K[train], width, height, norm)
    field = fit_field(o_tr, d_tr, images[train].reshape(-1, 3), settings, generator,
                      progress=lambda done, total: progress("psnr fit", done, total, segment=start))
    o_te, d_te = make_rays(poses.R[frames[test]], poses.t[frames[test]], K[test], width, height, norm)
    rendered = render_rays(field, o_te, d_te, settings).reshape(int(test.sum()), height, width, 3)
    per_frame = psnr(rendered, images[test])
    return SegmentResult(start=int(start), stop=int(stop), n_train=int(train.sum()), n_test=int(test.sum()),
                         n_unregistered=int((~poses.registered[frames]).sum()),
                         psnr=float(per_frame.mean()), ssim=float(ssim(rendered, images[test]).mean()),
                         psnr_per_frame=[round(float(p), 4) for p in per_frame],
                         wall_s=time.perf_counter() - wall0)


def psnr_for_poses(sequence: Sequence, poses: FramePoses, config: PsnrConfig | None = None,
                   progress: Progress = null_progress) -> PsnrResult:
    """The PSNR proxy for explicit per-frame poses (see the module docstring for the protocol)."""
    config = config or PsnrConfig()
    wall0 = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        generator = torch.Generator().manual_seed(int(config.seed))
        bounds = segment_bounds(len(sequence), config.segment_frames, config.min_segment_frames)
        segments = []
        for k, (start, stop) in enumerate(bounds):
            segments.append(evaluate_segment(sequence, poses, start, stop, config, generator, progress))
            progress("psnr segments", k + 1, len(bounds))
    finally:
        torch.set_num_threads(threads)
    values = np.array([s.psnr for s in segments])
    return PsnrResult(psnr_avg=float(values.mean()), psnr_min=float(values.min()), psnr_max=float(values.max()),
                      ssim_avg=float(np.mean([s.ssim for s in segments])), segments=segments,
                      config=config.to_dict(), n_frames=len(sequence), n_registered=int(poses.registered.sum()),
                      wall_s=time.perf_counter() - wall0)


def psnr_for_run(run_dir: str | Path, sequence: Sequence | str | Path | None = None,
                 config: PsnrConfig | None = None, progress: Progress = null_progress) -> PsnrResult:
    """The PSNR proxy of a run folder on its sequence.

    ``sequence`` defaults to the path recorded in the run's ``result.json``.  A
    run without any registered frame (failed, or empty models) gets NaN values
    and a note, not a fit.
    """
    from wildbench.core.run import RunFolder

    config = config or PsnrConfig()
    run = RunFolder(run_dir)
    if sequence is None:
        path = run.result.sequence.get("path")
        if not path:
            raise InputError(Path(run_dir) / "result.json", "records no sequence path; pass the sequence")
        sequence = path
    if not isinstance(sequence, Sequence):
        sequence = Sequence.load(sequence, check="none")
    poses = run_frame_poses(run_dir, sequence, config.unregistered)
    if poses is None:
        nan = math.nan
        return PsnrResult(psnr_avg=nan, psnr_min=nan, psnr_max=nan, ssim_avg=nan, segments=[],
                          config=config.to_dict(), n_frames=len(sequence), n_registered=0,
                          note=f"run status {run.result.status!r} with no registered frame: not evaluated")
    return psnr_for_poses(sequence, poses, config, progress)


def write_psnr(run_dir: str | Path, result: PsnrResult) -> Path:
    """Write ``RUN_DIR/psnr.json`` (atomically)."""
    from wildbench.core.fsutil import atomic_write_json

    path = Path(run_dir) / PSNR_FILE
    atomic_write_json(path, result.to_dict())
    return path


def read_psnr(run_dir: str | Path) -> PsnrResult | None:
    """``RUN_DIR/psnr.json``, or None when the run has not been scored."""
    import json

    path = Path(run_dir) / PSNR_FILE
    if not path.is_file():
        return None
    try:
        return PsnrResult.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError, KeyError) as exc:
        raise InputError(path, f"malformed PSNR result ({exc})") from None
