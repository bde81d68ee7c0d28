"""TurnHold.observe_scale: a scene depth is taken as observed only where the BA's cameras could see it."""

from __future__ import annotations

import numpy as np

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.hold import TurnHold
from reconstructors.wildslam.vo_stats import VOStats


def _cameras(spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Four cameras looking down +z, ``spacing`` apart along x (world-to-camera)."""
    C = np.stack([np.array([spacing * k, 0.0, 0.0]) for k in range(4)])
    return np.tile(np.eye(3), (4, 1, 1)), -C


def _hold(common_depth: float, R: np.ndarray, t: np.ndarray, depth: float) -> TurnHold:
    """The hold of a graph of four keyframes at ``R``, ``t``, their patches at ``depth``."""
    K = np.array([[200.0, 0, 128], [0, 200.0, 72], [0, 0, 1]])
    g = PatchGraph(n_frames=4, n_patches=20, patch_size=3, appearance_size=7, K=K, width=256, height=144)
    centres = np.stack([np.linspace(60, 196, 20), np.linspace(40, 104, 20)], axis=1)
    for f in range(4):
        g.add_frame(f, R[f], t[f], np.zeros((144, 256), dtype=np.uint8), centres, 1.0 / depth,
                    np.zeros((20, 7, 7)), None)
    hold = TurnHold(WildSlamConfig(depth_hold="on"), g, VOStats())
    hold.common_inv = 1.0 / common_depth
    hold.held = np.zeros(20, dtype=bool)  # as the BA's depth_prior left them: nothing held, all with parallax
    hold.low_parallax = np.zeros(20, dtype=bool)
    return hold


def test_a_depth_the_baseline_cannot_show_is_not_taken_as_the_scene_depth():
    """A pan's cameras (a few thousandths of the depth apart) with depths fitted to tracking noise, three
    hundred times the scene's: the common depth stays the scene's."""
    R, t = _cameras(0.003)
    hold = _hold(32.0, R, t, 9000.0)
    hold.observe_scale(np.arange(20), np.full(20, 1.0 / 9000.0), R, t)
    assert hold.common_inv == 1.0 / 32.0


def test_a_walk_observes_the_scene_depth():
    """Cameras half a unit apart looking at a scene 20 units away (15 px of parallax at f = 200 px): its
    depth is the new common depth, near or far from the last one."""
    for depth in (20.0, 400.0):
        R, t = _cameras(0.5 if depth == 20.0 else 10.0)
        hold = _hold(32.0, R, t, depth)
        hold.observe_scale(np.arange(20), np.full(20, 1.0 / depth), R, t)
        assert np.isclose(hold.common_inv, 1.0 / depth)
