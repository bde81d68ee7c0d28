"""Relocalisation of a lost frame against a model's recent keyframes (reconstructors.wildslam.relocalize)."""

from __future__ import annotations

import numpy as np
import pytest

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend import make_estimator
from reconstructors.wildslam.relocalize import RelocalizeOptions, Relocalizer
from reconstructors.wildslam.vo import PatchVO
from wildbench.core.geometry import rotation_angle
from wildbench.data.tiny import make_tiny_sequence


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    return make_tiny_sequence(tmp_path_factory.mktemp("reloc") / "seq", frames=40, width=160, height=120)


def _vo(seq, upto: int) -> PatchVO:
    cfg = WildSlamConfig()
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    for f in range(upto):
        vo.step(f, seq.read_image(f, gray=True))
    assert vo.initialized
    return vo


def test_a_frame_after_a_jump_is_posed_where_tracking_would_have_put_it(walk):
    """Frames 0-19 tracked, then frame 23 relocalised (three frames skipped): its pose agrees with the pose
    the VO gives frame 23 when it tracks every frame (same start, so the same world and scale)."""
    tracked = _vo(walk, 24)
    R_ref, t_ref = tracked.graph.R[23], tracked.graph.t[23]
    lost = _vo(walk, 20)
    found, why = Relocalizer(RelocalizeOptions())(lost.graph, walk.read_image(23, gray=True))
    assert found is not None, why
    assert found.inliers >= 30 and set(found.keyframes) <= set(lost.graph.keyframes)
    assert rotation_angle(found.R @ R_ref.T) < 1.0
    g = lost.graph
    step = np.linalg.norm(np.diff(np.stack([-g.R[k].T @ g.t[k] for k in g.keyframes[-4:]]), axis=0), axis=1).mean()
    assert np.linalg.norm(-found.R.T @ found.t - (-R_ref.T @ t_ref)) < 0.5 * step


def test_an_unrelated_image_is_not_relocalised(walk):
    lost = _vo(walk, 20)
    noise = np.random.default_rng(0).integers(0, 256, (walk.height, walk.width)).astype(np.uint8)
    found, why = Relocalizer(RelocalizeOptions())(lost.graph, noise)
    assert found is None and ("PnP" in why or "correspondences" in why)
    black = np.zeros((walk.height, walk.width), np.uint8)
    found, why = Relocalizer(RelocalizeOptions())(lost.graph, black)
    assert found is None and "0 2D-3D correspondences" in why
