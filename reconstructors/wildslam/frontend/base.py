"""The correspondence-estimator interface and its registry."""

from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from reconstructors.wildslam.graph import Edges, PatchGraph


class CorrespondenceEstimator(Protocol):
    """Estimates where each edge's source patch appears in its target frame."""

    def estimate(self, graph: PatchGraph, edges: Edges) -> tuple[np.ndarray, np.ndarray]:
        """Return ``targets`` (E, 2) pixel centres in the target frames and ``weights`` (E,) >= 0.

        The graph supplies images (``graph.images``), the current poses and depths
        (``graph.reproject`` gives the prediction) and the edges already measured."""
        ...


#: name -> factory(config) of estimators; ``klt`` is registered by :mod:`.klt`.
ESTIMATORS: dict[str, Callable[[Any], CorrespondenceEstimator]] = {}


def make_estimator(name: str, config: Any) -> CorrespondenceEstimator:
    if name not in ESTIMATORS:
        raise ValueError(f"unknown correspondence estimator {name!r}; known: {sorted(ESTIMATORS)}")
    return ESTIMATORS[name](config)
