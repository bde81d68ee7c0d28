"""Priors any reconstructor can use: keep-masks (:mod:`.masks`), depth maps (:mod:`.depth`)
and the per-frame scale alignment of a depth map to a reconstruction (:mod:`.scale`)."""

from reconstructors.priors.depth import (
    ORACLE_LEARNED_LIKE,
    DepthProvider,
    FileDepth,
    LearnedDepth,
    OracleDepth,
    make_depth_provider,
)
from reconstructors.priors.errors import FrameSkippedWarning, FrameUnusable, PriorFileError
from reconstructors.priors.masks import (
    ClassicalMasks,
    FileMasks,
    LearnedMasks,
    MaskProvider,
    NoMask,
    OracleMasks,
    make_mask_provider,
    patch_keep_mask,
    sample_patch_centres,
    segment_sky,
)
from reconstructors.priors.scale import (
    ScaleAlignment,
    align_scale_median,
    align_scale_pairs,
    prior_inverse_depths,
    sample_depth,
)
from reconstructors.priors.settings import PriorSettings, Priors, is_synthetic, resolve_priors

__all__ = [
    "ORACLE_LEARNED_LIKE", "DepthProvider", "FileDepth", "LearnedDepth", "OracleDepth", "make_depth_provider",
    "FrameSkippedWarning", "FrameUnusable", "PriorFileError",
    "ClassicalMasks", "FileMasks", "LearnedMasks", "MaskProvider", "NoMask", "OracleMasks", "make_mask_provider",
    "patch_keep_mask", "sample_patch_centres", "segment_sky",
    "ScaleAlignment", "align_scale_median", "align_scale_pairs", "prior_inverse_depths", "sample_depth",
    "PriorSettings", "Priors", "is_synthetic", "resolve_priors",
]
