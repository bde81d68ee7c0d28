"""What the metrics are computed with (:class:`MetricsConfig`) and what they hold (:class:`ModelMetrics` per
model, :class:`RunMetrics` per run, with its flat columns); :mod:`metrics.evaluate` computes them."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from metrics import robustness
from metrics.unregistered import counts_column
from wildbench.core.config import from_overrides, help_text as _help
from wildbench.core.fsutil import to_jsonable

#: One run's metrics as flat columns (the results table's row).
Flat = dict[str, float | int | str | None]


@dataclass(kw_only=True)
class MetricsConfig:
    """How run folders are scored; ``describe()`` gives the definitions in words."""

    break_k: int = field(default=10, metadata=_help("neighbouring steps on each side for the break test"))
    break_tau: float = field(default=10.0, metadata=_help("a step is a break when step / local mean > tau"))
    break_floor: float = field(default=0.05, metadata=_help("local-mean floor, as a fraction of the model's mean step"))
    outlier_k: int = field(default=3, metadata=_help("neighbours on each side of a frame for the outlier test"))
    outlier_factor: float = field(default=10.0, metadata=_help(
        "a frame is an outlier when its distance from the smoothed path / local step > outlier_factor"))
    rot_tau: float = field(default=10.0, metadata=_help("a rotation step is a jump when angle / local mean > rot_tau"))
    rot_floor_deg: float = field(default=1.0, metadata=_help("local-mean floor for rotation steps (degrees)"))
    alignment: Literal["none", "se3", "sim3"] = field(default="sim3", metadata=_help("alignment before ATE/RPE"))
    rpe_delta: float = field(default=1.0, metadata=_help("RPE pair spacing (frames or metres)"))
    rpe_delta_unit: Literal["frames", "m"] = field(default="frames", metadata=_help("unit of rpe_delta"))
    scale_window: int = field(default=20, metadata=_help("poses per window for the local scale"))
    penalty: float = field(default=1.0, metadata=_help("unregistered-frame error, in RMS radii of the GT path"))
    auc_thresholds_deg: tuple[float, ...] = field(default=(1.0, 5.0, 10.0),
                                                  metadata=_help("AUC thresholds (degrees)"))
    auc_max_pairs: int = field(default=20_000, metadata=_help("most ordered frame pairs for the AUC (seeded sample)"))
    auc_min_baseline: float = field(default=1e-3, metadata=_help("GT baseline below which only rotation counts (m)"))
    seed: int = field(default=0, metadata=_help("seed of the AUC pair sample"))
    gps_horizontal: bool = field(default=False, metadata=_help(
        "GPS ATE from the east/north residuals only (the alignment stays a 3D Sim(3))"))

    def __post_init__(self) -> None:
        if self.break_k < 1 or self.outlier_k < 1:
            raise ValueError(f"break_k={self.break_k} and outlier_k={self.outlier_k} must be at least 1")
        if self.scale_window < 2:
            raise ValueError(f"scale_window={self.scale_window} must be at least 2")
        if self.rpe_delta <= 0:
            raise ValueError(f"rpe_delta={self.rpe_delta} must be positive")
        if not self.auc_thresholds_deg or min(self.auc_thresholds_deg) <= 0:
            raise ValueError("auc_thresholds_deg must be positive")
        self.auc_thresholds_deg = tuple(float(t) for t in self.auc_thresholds_deg)

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(self)

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | None = None) -> "MetricsConfig":
        """Build from ``key=value`` strings (``--set``); unknown keys or bad values raise ConfigError."""
        return from_overrides(cls, overrides, what="the metrics config")

    def describe(self) -> str:
        """The metric definitions with this config's values, for reports."""
        c = self
        auc = ", ".join(f"{t:g}°" for t in c.auc_thresholds_deg)
        return "\n".join([
            "Registered images: frames of the sequence registered in the largest model (most frames).",
            "Models: models with at least one registered frame.",
            "Unregistered reasons: each frame outside the largest model counts once, as in_other_model when "
            "another model registered it, else with the reconstructor's per-frame kind "
            "(details.unregistered_frames), else not_registered (run_failed for every frame of a failed run).",
            f"Breaks: per model, registered frames in frame order, step d_i = ||c_i+1 - c_i|| of camera centres; "
            f"local mean m_i = mean of the up to {2 * c.break_k} steps d_i-{c.break_k}..d_i+{c.break_k} excluding "
            f"d_i; a break when d_i / max(m_i, {c.break_floor:g} * mean step of the model) > {c.break_tau:g} "
            "(the floor keeps a still camera's jitter from counting); repeated with steps already found to be "
            "breaks left out of the local means, so nearby breaks do not hide each other. "
            "Location: the last frame before the jump.",
            f"Outlier frames: per model, frame i with r = min({c.outlier_k}, frames before, frames after) >= 1 "
            f"neighbours on each side; smoothed path s_i = coordinate-wise median of c_i-r..c_i+r without c_i; "
            f"local step q_i = median of the steps within {c.outlier_k} of frame i that do not touch it; an "
            f"outlier when ||c_i - s_i|| > {c.outlier_factor:g} max(q_i, {c.break_floor:g} * mean step) and "
            "> 2x the farthest neighbour's distance from s_i (a frame thrown off the path and back, which the "
            "break ratio can miss; a break's neighbours disagree and do not count).",
            "Camera travel / scene depth: the diagonal of the box around the largest model's camera centres over "
            "the median distance of its 3D points from the median centre; below "
            f"{robustness.LOW_TRAVEL:g} the camera is still or only turns, and its breaks measure jitter.",
            f"Rotation jumps: the same test on angles between consecutive orientations, floor {c.rot_floor_deg:g}°, "
            f"threshold {c.rot_tau:g}.",
            f"ATE: camera-centre error after {c.alignment} Umeyama alignment (evo's -a / -as); RMSE, mean, median, "
            "max, std.",
            f"RPE: evo's relative pose error at delta {c.rpe_delta:g} {c.rpe_delta_unit} (pairs from the "
            "reference path), translation (RMSE) and rotation (degrees, RMSE).",
            f"Scale drift: 100 (max/min - 1) of the local scale (path length ratio) over windows of "
            f"{c.scale_window} poses.",
            "Focal error: |f_est - f_gt| / f_gt in percent, focal normalised by image width.",
            "Completeness: registered frames of the largest model / frames with ground truth.",
            f"Penalised ATE: RMSE over all ground-truth frames; an unregistered frame (or one outside the largest "
            f"model) counts {c.penalty:g} x the RMS radius of the ground-truth path.",
            f"AUC: COLMAP benchmark relative pose error max(dR, dt) over ordered frame pairs (at most "
            f"{c.auc_max_pairs}, seed {c.seed}); 180° when not in one common model; dt = 0 below a "
            f"{c.auc_min_baseline:g} m baseline; area under recall up to {auc}, percent.",
            "GPS ATE (sequences with a GPS track, gps.csv): RMSE in metres of the largest model's camera centres "
            "against the frames' GPS positions (local ENU at the track's first fix, the track interpolated at "
            "each frame's time) after a Sim(3) Umeyama alignment on the frames with both (3D: the model's "
            "frame has no known up or scale; "
            + ("east/north residuals only, gps_horizontal" if c.gps_horizontal else "3D residuals") +
            "); percent of the GPS path length over those frames (GPS noise lengthens that path); "
            "frames used; the track's stated accuracy. GPS noise bounds it from below: a perfect model "
            "scores about the track's own RMS error.",
        ])


@dataclass(kw_only=True)
class ModelMetrics:
    """Per-model figures."""

    index: int
    n_registered: int
    n_breaks: int
    break_frames: list[int]
    n_rotation_jumps: int
    rotation_jump_frames: list[int]
    n_outliers: int = 0
    outlier_frames: list[int] = field(default_factory=list)
    n_gt_matched: int = 0
    ate: dict[str, float] | None = None  # rmse, mean, median, std, min, max, sse, n
    ate_rot_deg: float | None = None
    sim3_scale: float | None = None
    rpe_trans: float | None = None
    rpe_trans_mean: float | None = None
    rpe_rot_deg: float | None = None
    rpe_rot_mean_deg: float | None = None
    scale_drift_pct: float | None = None
    path_length: float | None = None
    travel_over_depth: float | None = None


@dataclass(kw_only=True)
class RunMetrics:
    """Everything :func:`evaluate_run` measures on one run folder."""

    status: str
    error: str | None = None
    method: str | None = None
    label: str | None = None
    seed: int | None = None
    reference: bool = False
    sequence: str | None = None
    n_frames: int | None = None
    n_registered: int = 0
    n_registered_all: int = 0
    n_models: int = 0
    model_sizes: list[int] = field(default_factory=list)
    n_breaks: int | None = None
    break_frames: list[int] = field(default_factory=list)
    n_breaks_all: int | None = None
    n_outliers: int | None = None
    outlier_frames: list[int] = field(default_factory=list)
    n_rotation_jumps: int | None = None
    rotation_jump_frames: list[int] = field(default_factory=list)
    travel_over_depth: float | None = None
    unregistered: dict[str, int] = field(default_factory=dict)  # reason kind -> frames outside the largest model
    unregistered_frames: list[dict[str, Any]] = field(default_factory=list)  # frame, kind, reason
    wall_s: float | None = None
    cpu_s: float | None = None
    peak_rss_mb: float | None = None
    stages: dict[str, tuple[float, float]] = field(default_factory=dict)  # name -> (wall_s, cpu_s)
    has_gt: bool = False
    n_gt_frames: int | None = None
    alignment: str | None = None
    ate_rmse: float | None = None
    ate_mean: float | None = None
    ate_median: float | None = None
    ate_max: float | None = None
    ate_std: float | None = None
    ate_rot_deg: float | None = None
    ate_rmse_pct_path: float | None = None
    ate_rmse_all_models: float | None = None
    sim3_scale: float | None = None
    rpe_trans: float | None = None
    rpe_trans_mean: float | None = None
    rpe_rot_deg: float | None = None
    rpe_rot_mean_deg: float | None = None
    scale_drift_pct: float | None = None
    focal_error_pct: float | None = None
    completeness: float | None = None
    ate_penalised: float | None = None
    auc: dict[float, float] = field(default_factory=dict)  # threshold (deg) -> AUC (percent)
    auc_thresholds_deg: tuple[float, ...] = ()
    path_length: float | None = None
    est_path_length: float | None = None
    gps_ate_m: float | None = None
    gps_ate_pct: float | None = None
    gps_frames: int | None = None
    gps_accuracy_m: float | None = None
    gps_scale: float | None = None  # metres per model unit of the GPS alignment (metrics.json only)
    models: list[ModelMetrics] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return self.status != "ok"

    def to_flat(self) -> Flat:
        """One row of stable columns (see the module docstring)."""
        join = lambda xs: ";".join(str(int(x)) for x in xs)  # noqa: E731
        flat: Flat = {
            "status": self.status, "error": self.error, "method": self.method, "label": self.label,
            "seed": self.seed, "reference": int(self.reference), "sequence": self.sequence,
            "n_frames": self.n_frames, "n_registered": self.n_registered, "n_registered_all": self.n_registered_all,
            "n_models": self.n_models, "model_sizes": join(self.model_sizes), "n_breaks": self.n_breaks,
            "break_frames": join(self.break_frames), "n_breaks_all": self.n_breaks_all,
            "n_outliers": self.n_outliers, "outlier_frames": join(self.outlier_frames),
            "n_rotation_jumps": self.n_rotation_jumps, "rotation_jump_frames": join(self.rotation_jump_frames),
            "travel_over_depth": self.travel_over_depth,
            "unregistered_reasons": counts_column(self.unregistered),
            "wall_s": self.wall_s, "cpu_s": self.cpu_s, "peak_rss_mb": self.peak_rss_mb,
        }
        for name, (wall, cpu) in self.stages.items():
            key = re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_") or "stage"
            flat[f"time_{key}_s"] = wall
            flat[f"cpu_{key}_s"] = cpu
        for key in ("has_gt",):
            flat[key] = int(getattr(self, key))
        for key in ("n_gt_frames", "alignment", "ate_rmse", "ate_mean", "ate_median", "ate_max", "ate_std",
                    "ate_rot_deg", "ate_rmse_pct_path", "ate_rmse_all_models", "sim3_scale", "rpe_trans",
                    "rpe_trans_mean", "rpe_rot_deg", "rpe_rot_mean_deg", "scale_drift_pct", "focal_error_pct",
                    "completeness", "ate_penalised"):
            flat[key] = getattr(self, key)
        for t in self.auc_thresholds_deg:
            flat[auc_key(t)] = self.auc.get(t)
        flat["path_length"] = self.path_length
        flat["est_path_length"] = self.est_path_length
        for key in ("gps_ate_m", "gps_ate_pct", "gps_frames", "gps_accuracy_m"):
            flat[key] = getattr(self, key)
        return flat

    def to_dict(self) -> dict[str, Any]:
        data = to_jsonable(self)
        data["auc"] = {auc_key(t): v for t, v in self.auc.items()}
        return data


def auc_key(threshold_deg: float) -> str:
    """Flat column name of the AUC at ``threshold_deg``: ``auc_5deg``, ``auc_2.5deg``."""
    return f"auc_{float(threshold_deg):g}deg"
