"""Post-refinement of a SLAM model: SIFT re-triangulation with the SLAM poses, optional full BA.

See :mod:`reconstructors.refine.refine`; the pipeline calls :func:`refine_reconstruction`.
"""

from reconstructors.refine.refine import (REFINE_MODES, LostFrame, RefineConfig, RefineMode, RefineResult,
                                          refine_reconstruction)

__all__ = ["REFINE_MODES", "LostFrame", "RefineConfig", "RefineMode", "RefineResult", "refine_reconstruction"]
