"""The metrics a report shows, in one table: column, label, which direction is better, format.

Columns are those of the compare results table (one row per run; see
``metrics.evaluate.RunMetrics.to_flat``).  A report shows a metric only when
its column exists and has a value for at least one run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(kw_only=True, frozen=True)
class MetricSpec:
    column: str
    label: str
    better: Literal["higher", "lower"]
    fmt: str = "{:.0f}"
    #: Which table the metric belongs to: the paper's robustness table or the accuracy table.
    group: Literal["robustness", "accuracy", "psnr"] = "robustness"
    #: Multiplier applied before formatting (e.g. seconds to minutes).
    scale: float = 1.0
    #: Whether the paper's published values take part in the ranking (not for the PSNR *proxy*, whose
    #: published counterpart is Nerfacto's PSNR: shown beside it, never ranked against it).
    rank_published: bool = True
    #: Rank only differences outside the noise (timings): two values tie when the seeds' ranges
    #: (min..max) overlap, or, where either has a single seed, when they differ by at most this fraction
    #: of the larger one. None: every distinct value (as displayed) ranks.
    noise_tolerance: float | None = None
    #: Whether the metric is ranked at all (False for what describes the input rather than the method, such as
    #: the GPS track's stated accuracy).
    ranked: bool = True


#: Relative tolerance within which single-seed timings tie (machine load alone moves them by several percent).
TIME_TOLERANCE = 0.10


#: The paper's Table II rows, in its order (and the outlier frames beside the breaks).
ROBUSTNESS = (
    MetricSpec(column="n_registered", label="# Registered", better="higher"),
    MetricSpec(column="n_models", label="# Models", better="lower"),
    MetricSpec(column="n_breaks", label="# Breaks", better="lower"),
    # beyond the paper: single frames thrown off the path and back, which its break ratio can miss
    MetricSpec(column="n_outliers", label="# Outlier frames", better="lower"),
    # beyond the paper: how far the camera moved for the scene it saw (near 0: still or turning only, so
    # the breaks above measure jitter); it describes the video more than the method
    MetricSpec(column="travel_over_depth", label="Travel / depth", better="higher", fmt="{:.3f}", ranked=False),
    MetricSpec(column="wall_s", label="Time (min)", better="lower", fmt="{:.2f}", scale=1 / 60,
               noise_tolerance=TIME_TOLERANCE),
)
#: Against the sequence's GPS track (sequences without one have no value, so these rows are not shown):
#: the ATE after the Sim(3) alignment onto the track's ENU positions, the frames it used, and the track's
#: stated accuracy (the floor a perfect model reaches), which describes the track, not the method.
GPS = (
    MetricSpec(column="gps_ate_m", label="GPS ATE (m)", better="lower", fmt="{:.2f}", group="accuracy"),
    MetricSpec(column="gps_ate_pct", label="GPS ATE (% path)", better="lower", fmt="{:.2f}", group="accuracy"),
    MetricSpec(column="gps_frames", label="# GPS frames", better="higher", group="accuracy", ranked=False),
    MetricSpec(column="gps_accuracy_m", label="GPS accuracy (m)", better="lower", fmt="{:.1f}", group="accuracy",
               ranked=False),
)
GPS_COLUMNS = tuple(spec.column for spec in GPS)
ACCURACY = (
    MetricSpec(column="completeness", label="Completeness", better="higher", fmt="{:.3f}", group="accuracy"),
    MetricSpec(column="ate_rmse", label="ATE RMSE (m)", better="lower", fmt="{:.4f}", group="accuracy"),
    MetricSpec(column="ate_rmse_pct_path", label="ATE (% path)", better="lower", fmt="{:.2f}", group="accuracy"),
    MetricSpec(column="ate_penalised", label="ATE penalised (m)", better="lower", fmt="{:.4f}", group="accuracy"),
    MetricSpec(column="rpe_trans", label="RPE trans (m)", better="lower", fmt="{:.4f}", group="accuracy"),
    MetricSpec(column="rpe_rot_deg", label="RPE rot (deg)", better="lower", fmt="{:.3f}", group="accuracy"),
    MetricSpec(column="scale_drift_pct", label="Scale drift (%)", better="lower", fmt="{:.1f}", group="accuracy"),
    MetricSpec(column="auc_1deg", label="AUC@1° (%)", better="higher", fmt="{:.1f}", group="accuracy"),
    MetricSpec(column="auc_5deg", label="AUC@5° (%)", better="higher", fmt="{:.1f}", group="accuracy"),
    MetricSpec(column="auc_10deg", label="AUC@10° (%)", better="higher", fmt="{:.1f}", group="accuracy"),
    MetricSpec(column="n_rotation_jumps", label="# Rotation jumps", better="lower", group="accuracy"),
    MetricSpec(column="focal_error_pct", label="Focal error (%)", better="lower", fmt="{:.2f}", group="accuracy"),
    *GPS,
)
PSNR = (
    MetricSpec(column="psnr_proxy_avg", label="Avg", better="higher", fmt="{:.2f}", group="psnr", rank_published=False),
    MetricSpec(column="psnr_proxy_min", label="min", better="higher", fmt="{:.2f}", group="psnr", rank_published=False),
    MetricSpec(column="psnr_proxy_max", label="max", better="higher", fmt="{:.2f}", group="psnr", rank_published=False),
    MetricSpec(column="ssim_proxy_avg", label="SSIM avg", better="higher", fmt="{:.3f}", group="psnr",
               rank_published=False),
)
ALL = ROBUSTNESS + ACCURACY + PSNR
BY_COLUMN = {spec.column: spec for spec in ALL}
