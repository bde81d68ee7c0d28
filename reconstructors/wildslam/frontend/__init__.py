"""Frontend: patch selection and correspondence estimators.

A correspondence estimator is any object with
``estimate(graph, edges) -> (targets (E, 2) pixels, weights (E,))`` (weight 0 =
no correspondence); the backend only reads the graph's edges, so a learned
estimator (e.g. a DPVO-style update operator loaded from a local checkpoint)
plugs in by name through :data:`ESTIMATORS` without touching the backend.
"""

from reconstructors.wildslam.frontend.base import ESTIMATORS, CorrespondenceEstimator, make_estimator
from reconstructors.wildslam.frontend.klt import KLTEstimator

__all__ = ["CorrespondenceEstimator", "ESTIMATORS", "KLTEstimator", "make_estimator"]
