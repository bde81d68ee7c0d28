"""``colmap``: COLMAP's incremental mapper through pycolmap, run as the paper ran it.

Features and matches come from :mod:`reconstructors.colmap.common` (SIFT on
the CPU, one shared camera, sequential overlap 20 plus retrieval loop
candidates).  Mapping is ``pycolmap.incremental_mapping`` with COLMAP's
defaults, or with ``profile=fast``: the paper's "fast version parameters"
(the COLMAP GitHub thread https://github.com/colmap/colmap/issues/116, on
mapping slowing down beyond ~1000 images because bundle adjustment
dominates).  The fast profile changes exactly these
``IncrementalPipelineOptions`` (default -> fast):

* ``ba_local_max_num_iterations`` -1 (backend default, Ceres 100) -> 20:
  fewer Levenberg-Marquardt iterations per local bundle adjustment;
* ``ba_global_max_num_iterations`` -1 (backend default, Ceres 100) -> 30:
  fewer iterations per global bundle adjustment;
* ``ba_global_frames_ratio`` 1.1 -> 1.4 and ``ba_global_points_ratio``
  1.1 -> 1.4: global BA runs when the model has grown by 40 % instead of
  10 % (larger BA intervals);
* ``ba_global_frames_freq`` 500 -> 1000 and ``ba_global_points_freq``
  250000 -> 500000: the absolute growth that also triggers global BA,
  doubled;
* ``ba_global_max_refinements`` 5 -> 1: one global BA / re-triangulation /
  filtering round instead of up to five;
* ``ba_local_max_refinements`` 2 -> 1 (relaxed local BA): one local BA
  round per registered image instead of up to two.

The paper cites the thread, not numbers, and the thread could not be
consulted offline when this was written: the option names and directions
(fewer BA iterations, larger global-BA intervals, fewer refinement rounds)
are those COLMAP's maintainers recommend for large sequential data, and the
values above are this project's choice within them (a widely used "fast
mapper" command line uses the same iteration counts and ratios).
``details.profile_changes`` records each changed option with its default, so
a run folder states exactly what ran.  Nothing is tuned per sequence.

Incremental mapping produces several models when registration breaks (for
example on in-place turns); every model is returned, the harness writes them
largest first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2  # noqa: F401  - load before pycolmap (see reconstructors.colmap.common)

from reconstructors.base import ReconstructionFailed, ReconstructionOutput
from reconstructors.colmap.common import (SfmConfig, _help, models_summary, plain, Prepared, SfmReconstructor,
                                          seeded_incremental_options)
from reconstructors.colmap.log import ColmapLog, log_reason_lines
from wildbench.core.progress import Progress
from wildbench.core.timing import Stopwatch

#: The ``fast`` profile: option -> (value, why).  Defaults are read from pycolmap at run time.
FAST_PROFILE: dict[str, tuple[Any, str]] = {
    "ba_local_max_num_iterations": (20, "fewer iterations per local bundle adjustment"),
    "ba_global_max_num_iterations": (30, "fewer iterations per global bundle adjustment"),
    "ba_global_frames_ratio": (1.4, "global BA after 40% model growth instead of 10%"),
    "ba_global_points_ratio": (1.4, "global BA after 40% point growth instead of 10%"),
    "ba_global_frames_freq": (1000, "absolute frame growth that triggers global BA, doubled"),
    "ba_global_points_freq": (500000, "absolute point growth that triggers global BA, doubled"),
    "ba_global_max_refinements": (1, "one global BA/retriangulation round instead of up to five"),
    "ba_local_max_refinements": (1, "relaxed local BA: one round per registered image instead of up to two"),
}
PROFILES = ("default", "fast")


@dataclass(kw_only=True)
class ColmapConfig(SfmConfig):
    profile: Literal["default", "fast"] = field(default="default", metadata=_help(
        "mapper settings: default (COLMAP's defaults) or fast (the fast version parameters the paper ran COLMAP "
        "with; see module docs)"))
    min_model_size: int = field(default=10, metadata=_help("smallest model COLMAP keeps (frames)"))


def incremental_options(cfg: ColmapConfig, seed: int, fixed_intrinsics: bool):
    """``pycolmap.IncrementalPipelineOptions`` for ``cfg``, and the profile's changes ``{option: {default, value}}``."""
    options = seeded_incremental_options(cfg.threads, seed, cfg.min_num_inliers)
    changes: dict[str, dict[str, Any]] = {}
    if cfg.profile == "fast":
        for key, (value, why) in FAST_PROFILE.items():
            changes[key] = {"default": plain(getattr(options, key)), "value": value, "why": why}
            setattr(options, key, value)
    options.mapper.num_threads = cfg.threads
    options.min_model_size = cfg.min_model_size
    if fixed_intrinsics:  # field notes: both BA and absolute-pose refinement must keep the camera fixed
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
        options.mapper.abs_pose_refine_focal_length = False
        options.mapper.abs_pose_refine_extra_params = False
    return options, changes


class ColmapReconstructor(SfmReconstructor):
    """COLMAP incremental SfM (pycolmap), the paper's first baseline."""

    name = "colmap"
    Config = ColmapConfig

    def mapper_details(self) -> dict[str, Any]:
        cfg: ColmapConfig = self.config  # type: ignore[assignment]
        return {"mapper": "incremental", "profile": cfg.profile}

    def map_prepared(self, prepared: Prepared, workdir: Path, seed: int, progress: Progress, timer: Stopwatch,
                     log: ColmapLog, details: dict[str, Any]) -> ReconstructionOutput:
        """The ``map`` stage on an extracted and matched database."""
        import pycolmap

        cfg: ColmapConfig = self.config  # type: ignore[assignment]
        options, changes = incremental_options(cfg, seed, prepared.fixed_intrinsics)
        details["profile_changes"] = changes
        details["mapper_options"] = plain(options.todict())
        n = len(prepared.names)
        registered = [0]

        def next_image() -> None:
            registered[0] += 1
            progress("map", registered[0], n)

        out = workdir / "sparse"
        out.mkdir(exist_ok=True)
        progress("map", 0, n)
        with timer.stage("map"), log.capture("map"):
            results = pycolmap.incremental_mapping(prepared.database, prepared.image_root, out, options,
                                                   next_image_callback=next_image)
        reconstructions = sorted(results.values(), key=lambda r: r.num_reg_images(), reverse=True)
        details["models"] = models_summary(reconstructions)
        details["registrations_attempted"] = registered[0]
        if not reconstructions or not any(r.num_reg_images() for r in reconstructions):
            reasons = log_reason_lines(log.text("map"))
            pairs = details["pairs"]
            reason = (f"COLMAP incremental mapping produced no model ({pairs['verified']} verified pairs of "
                      f"{pairs['total']}, two-view types {details['two_view_configurations']})")
            reason += ": " + "; ".join(reasons) if reasons else (
                ": no initial image pair with enough inliers and triangulation angle was found")
            details["colmap_log_tail"] = log.tail(40)
            raise ReconstructionFailed(reason, details=details, stages=timer.stages)
        progress("map", max(r.num_reg_images() for r in reconstructions), n)
        return ReconstructionOutput(reconstructions=reconstructions, stages=timer.stages, details=details,
                                    log=log.tail())
