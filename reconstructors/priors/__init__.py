"""Priors any reconstructor can use: keep-masks (:mod:`.masks`), depth maps (:mod:`.depth`)
and the per-frame scale alignment of a depth map to a reconstruction (:mod:`.scale`).

The learned providers load a local model folder or a Hugging Face hub id through the hub cache
(:mod:`.models`, ``wildbench models list|pull|verify``) and keep their predictions per sequence for
later runs (:mod:`.cache`); :mod:`.external` imports an external predictor's depth maps for ``depth=file``.

:mod:`.settings` holds the config keys (``mask=``, ``depth=`` ...) and their
resolution: by default (``auto``) what a real video would have on every
sequence (classical masks, no depth prior); ground truth (``oracle``) and a
sensor ``depth/`` folder (``file``) only when asked for, and every run records
its input condition (``monocular``, ``rgbd``, ``simulated-depth``,
``learned-depth``).
"""

from reconstructors.priors.depth import (
    ORACLE_LEARNED_LIKE,
    DepthProvider,
    FileDepth,
    LearnedDepth,
    OracleDepth,
    make_depth_provider,
)
from reconstructors.priors.cache import PredictionCache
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
from reconstructors.priors.models import MODEL_PRESETS, ModelUnavailable, check_models, resolve_model
from reconstructors.priors.scale import (
    ScaleAlignment,
    align_scale_median,
    align_scale_pairs,
    prior_inverse_depths,
    sample_depth,
)
from reconstructors.priors.settings import INPUT_CONDITIONS, PriorSettings, Priors, is_synthetic, resolve_priors

__all__ = [
    "ORACLE_LEARNED_LIKE", "DepthProvider", "FileDepth", "LearnedDepth", "OracleDepth", "make_depth_provider",
    "FrameSkippedWarning", "FrameUnusable", "PriorFileError",
    "ClassicalMasks", "FileMasks", "LearnedMasks", "MaskProvider", "NoMask", "OracleMasks", "make_mask_provider",
    "patch_keep_mask", "sample_patch_centres", "segment_sky",
    "ScaleAlignment", "align_scale_median", "align_scale_pairs", "prior_inverse_depths", "sample_depth",
    "INPUT_CONDITIONS", "PriorSettings", "Priors", "is_synthetic", "resolve_priors",
    "PredictionCache", "MODEL_PRESETS", "ModelUnavailable", "check_models", "resolve_model",
]
