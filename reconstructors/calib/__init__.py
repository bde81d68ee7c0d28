"""Intrinsics initialisation (paper Sec. III-A): frame selection, GLOMAP, fallbacks."""

from reconstructors.calib.init import (
    CalibConfig,
    CalibResult,
    SfmStart,
    fov_prior_intrinsics,
    initialise_intrinsics,
    parse_intrinsics,
    resolve_intrinsics,
    select_init_frames,
    sharpness,
)

__all__ = ["CalibConfig", "CalibResult", "fov_prior_intrinsics", "initialise_intrinsics", "parse_intrinsics",
           "resolve_intrinsics", "SfmStart",
           "select_init_frames", "sharpness"]
