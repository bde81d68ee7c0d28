"""Camera travel over scene depth (metrics.robustness.travel_over_depth) and its note in the run metrics."""

from __future__ import annotations

import numpy as np
import pytest

from metrics import robustness
from metrics.evaluate import evaluate_models
from wildbench.core.colmap_model import ModelPoses
from wildbench.core.geometry import look_at_w2c


def _model(centres: np.ndarray, points: np.ndarray | None) -> ModelPoses:
    R, t = look_at_w2c(centres, centres + [0.0, 1.0, 0.0])
    return ModelPoses(frame_indices=np.arange(len(centres)), R=R, t=t, intrinsics=[], points=points)


def _room(rng: np.random.Generator) -> np.ndarray:
    """Points on the walls of a room about 3 m from its centre."""
    d = rng.normal(size=(2000, 3))
    return 3.0 * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_travel_over_depth_is_scale_free_and_small_for_a_still_camera():
    rng = np.random.default_rng(0)
    still = rng.normal(0, 0.005, (100, 3))  # 5 mm of jitter
    walk = np.c_[np.zeros(100), np.linspace(0, 2, 100), np.zeros(100)]  # 2 m across the same room
    room = _room(rng)
    low, high = robustness.travel_over_depth(still, room), robustness.travel_over_depth(walk, room)
    assert low < 0.02 < robustness.LOW_TRAVEL < high
    assert high == pytest.approx(2.0 / 3.0, rel=0.1)
    assert robustness.travel_over_depth(7 * walk, 7 * room) == pytest.approx(high)
    assert robustness.travel_over_depth(walk, None) is None
    assert robustness.travel_over_depth(walk, np.zeros((0, 3))) is None


def test_a_still_cameras_breaks_come_with_a_note():
    rng = np.random.default_rng(1)
    room = _room(rng)
    still = evaluate_models([_model(rng.normal(0, 0.005, (60, 3)), room)], n_frames=60)
    assert still.travel_over_depth < robustness.LOW_TRAVEL
    assert any("jitter" in note for note in still.notes)
    assert still.to_flat()["travel_over_depth"] == still.travel_over_depth
    walk = evaluate_models([_model(np.c_[np.zeros(60), np.linspace(0, 2, 60), np.zeros(60)], room)], n_frames=60)
    assert walk.travel_over_depth > robustness.LOW_TRAVEL and not any("jitter" in n for n in walk.notes)
    no_points = evaluate_models([_model(np.c_[np.zeros(60), np.linspace(0, 2, 60), np.zeros(60)], None)],
                                n_frames=60)
    assert no_points.travel_over_depth is None
