"""``glomap``: the global mapper of COLMAP 4 (GLOMAP) through ``pycolmap.global_mapping``.

Same features and matches as ``colmap`` (:mod:`reconstructors.colmap.common`),
then rotation averaging, global positioning and bundle adjustment.

Focal-length prior, made explicit because GLOMAP's view-graph calibration
needs it and it warns when fewer than half the cameras have one:

* the sequence has intrinsics and ``known_intrinsics=true``: the camera starts
  from them, is flagged as having a focal prior, and bundle adjustment keeps
  focal, principal point and distortion fixed;
* otherwise the focal starts at COLMAP's default ``1.2 max(W, H)`` *without*
  a prior flag and is refined (GLOMAP prints its warning; the run records
  ``focal_prior.has_prior_focal_length = false``, GLOMAP's warning in
  ``focal_prior.mapper_warning``, and the final focal in ``models``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2  # noqa: F401  - load before pycolmap (see reconstructors.colmap.common)

from reconstructors.base import ReconstructionFailed, ReconstructionOutput
from reconstructors.colmap.common import SfmConfig, _seed, models_summary, plain, Prepared, SfmReconstructor
from reconstructors.colmap.log import ColmapLog, log_reason_lines
from wildbench.core.progress import Progress
from wildbench.core.timing import Stopwatch


#: What GLOMAP logs when too few cameras have a focal-length prior.
FOCAL_PRIOR_WARNING = "cameras have prior focal lengths"


@dataclass(kw_only=True)
class GlomapConfig(SfmConfig):
    """The shared extraction/matching options; the global mapper runs with pycolmap's defaults."""


def global_options(cfg: GlomapConfig, seed: int, fixed_intrinsics: bool):
    """``pycolmap.GlobalPipelineOptions`` for ``cfg`` (CPU only, seeded, intrinsics fixed when known)."""
    import pycolmap

    options = pycolmap.GlobalPipelineOptions()
    s = _seed(seed)
    options.num_threads = cfg.threads
    options.random_seed = s
    options.min_num_matches = cfg.min_num_inliers
    mapper = options.mapper
    mapper.num_threads = cfg.threads
    mapper.random_seed = s
    mapper.rotation_averaging.random_seed = s
    mapper.global_positioning.random_seed = s
    mapper.global_positioning.use_gpu = False
    mapper.retriangulation.random_seed = s
    ba = mapper.bundle_adjustment
    ba.ceres.use_gpu = False
    if fixed_intrinsics:
        ba.refine_focal_length = False
        ba.refine_principal_point = False
        ba.refine_extra_params = False
    return options


class GlomapReconstructor(SfmReconstructor):
    """GLOMAP global SfM (pycolmap 4), the paper's second baseline."""

    name = "glomap"
    Config = GlomapConfig

    def mapper_details(self) -> dict[str, Any]:
        return {"mapper": "global"}

    def map_prepared(self, prepared: Prepared, workdir: Path, seed: int, progress: Progress, timer: Stopwatch,
                     log: ColmapLog, details: dict[str, Any]) -> ReconstructionOutput:
        """The ``map`` stage on an extracted and matched database."""
        import pycolmap

        cfg: GlomapConfig = self.config  # type: ignore[assignment]
        options = global_options(cfg, seed, prepared.fixed_intrinsics)
        details["mapper_options"] = plain(options.todict())
        n = len(prepared.names)
        out = workdir / "sparse"
        out.mkdir(exist_ok=True)
        progress("map", 0, n)  # global_mapping offers no per-image callback
        with timer.stage("map"), log.capture("map"):
            results = pycolmap.global_mapping(prepared.database, prepared.image_root, out, options)
        reconstructions = sorted(results.values(), key=lambda r: r.num_reg_images(), reverse=True)
        details["models"] = models_summary(reconstructions)
        map_log = log.text("map")
        details["focal_prior"]["mapper_warning"] = next(
            (line.split("]", 1)[-1].strip() for line in map_log.splitlines() if FOCAL_PRIOR_WARNING in line), None)
        if not reconstructions or not any(r.num_reg_images() for r in reconstructions):
            reasons = log_reason_lines(map_log)
            pairs = details["pairs"]
            reason = (f"GLOMAP global mapping produced no model ({pairs['verified']} verified pairs of "
                      f"{pairs['total']}, two-view types {details['two_view_configurations']})")
            reason += ": " + "; ".join(reasons) if reasons else ": the view graph had no usable component"
            details["colmap_log_tail"] = log.tail(40)
            raise ReconstructionFailed(reason, details=details, stages=timer.stages)
        progress("map", reconstructions[0].num_reg_images(), n)
        return ReconstructionOutput(reconstructions=reconstructions, stages=timer.stages, details=details,
                                    log=log.tail())
