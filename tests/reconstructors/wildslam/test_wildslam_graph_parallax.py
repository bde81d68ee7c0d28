"""PatchGraph.rotation_parallax: how far observations are from what a rotation alone predicts."""

from __future__ import annotations

import numpy as np

from reconstructors.wildslam.graph import Edges, PatchGraph
from wildbench.core.geometry import look_at_w2c


def _graph(eyes: np.ndarray, targets_at: np.ndarray) -> tuple[PatchGraph, np.ndarray]:
    """Frame 0's patches at 5 m, observed (exactly) in the other frames of cameras at ``eyes``."""
    K = np.array([[200.0, 0, 128], [0, 200.0, 72], [0, 0, 1]])
    g = PatchGraph(n_frames=len(eyes), n_patches=20, patch_size=3, appearance_size=7, K=K, width=256, height=144)
    R, t = look_at_w2c(eyes, targets_at, up=(0.0, -1.0, 0.0))
    rng = np.random.default_rng(0)
    centres = np.stack([rng.uniform(60, 196, 20), rng.uniform(40, 104, 20)], axis=1)
    image = np.zeros((144, 256), dtype=np.uint8)
    for f in range(len(eyes)):
        g.add_frame(f, R[f], t[f], image, centres, 1.0 / 5.0, np.zeros((20, 7, 7)), None)
    ids = g.patch_ids([0])
    for f in range(1, len(eyes)):
        uv, _ = g.reproject(ids, np.full(len(ids), f))
        g.add_edges(Edges(patch=ids, frame=np.full(len(ids), f)), uv, np.ones(len(ids)))
    return g, ids


def test_a_turn_in_place_has_no_parallax_and_a_step_sideways_has():
    eye = np.zeros((3, 3))
    turn, _ = _graph(eye, np.array([[0, 0, 1.0], [0.3, 0, 1.0], [0.6, 0.1, 1.0]]))
    assert turn.rotation_parallax(turn.patch_ids([0])).max() < 1e-6
    eyes = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    walk, ids = _graph(eyes, eyes + np.array([0, 0, 1.0]))
    par = walk.rotation_parallax(ids)
    np.testing.assert_allclose(par, 200.0 * 0.2 / 5.0, rtol=0.25)  # f * baseline / depth, the farthest frame
