"""Post-refinement of a SLAM model: SIFT re-triangulation with the SLAM poses, optional full BA.

The pipeline is :func:`~reconstructors.refine.refine.refine_reconstruction` (:mod:`.refine`); its jobs:
the pairs to match (:mod:`.pairs`) and their check by the poses (:mod:`.pose_verify`), the weak frames'
rescue (:mod:`.weak`), the full BA in the SLAM's gauge (:mod:`.gauge_ba`); settings in :mod:`.config`, what
it returns in :mod:`.result`.
"""

from reconstructors.refine.config import REFINE_MODES, RefineConfig, RefineMode
from reconstructors.refine.refine import refine_reconstruction
from reconstructors.refine.result import LostFrame, RefineResult

__all__ = ["REFINE_MODES", "LostFrame", "RefineConfig", "RefineMode", "RefineResult", "refine_reconstruction"]
