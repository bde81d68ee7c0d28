"""Intrinsics initialisation (paper Sec. III-A): frame selection (:mod:`.select`), GLOMAP and the incremental
mapper with their check and fallbacks (:mod:`.init`), settings (:mod:`.config`)."""

from reconstructors.calib.config import CalibConfig
from reconstructors.calib.init import (
    CalibResult,
    SfmStart,
    fov_prior_intrinsics,
    initialise_intrinsics,
    parse_intrinsics,
    resolve_intrinsics,
)
from reconstructors.calib.select import select_init_frames, sharpness

__all__ = ["CalibConfig", "CalibResult", "fov_prior_intrinsics", "initialise_intrinsics", "parse_intrinsics",
           "resolve_intrinsics", "SfmStart",
           "select_init_frames", "sharpness"]
