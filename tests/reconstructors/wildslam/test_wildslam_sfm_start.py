"""The ``sfm`` start: the self-calibration model's poses start the VO, and its own tracks then decide."""

from __future__ import annotations

import numpy as np
import pytest

from metrics.align import umeyama
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend import make_estimator
from reconstructors.wildslam.vo import PatchVO
from wildbench.core.geometry import camera_centers
from wildbench.core.sequence import Sequence
from wildbench.data.tiny import make_tiny_sequence

#: Frames the VO runs over; the model has every second one (the self-calibration selects frames apart).
FRAMES = 24
#: The model misplaces the first kept frame (the BA's fixed pose, so the start's BA cannot move it): its
#: centre 1.8x as far from frame FAR as it is.
BAD, FAR = 0, 8


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Sequence:
    return make_tiny_sequence(tmp_path_factory.mktemp("sfm_start") / "seq", frames=FRAMES + 6, width=160,
                              height=120)


def _model(seq: Sequence, corrupt: bool) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    gt = seq.groundtruth()
    poses = {f: (gt.R[f].copy(), gt.t[f].copy()) for f in range(0, FRAMES, 2)}
    if corrupt:
        C = camera_centers(gt.R, gt.t)
        moved = C[FAR] + 1.8 * (C[BAD] - C[FAR])
        poses[BAD] = (gt.R[BAD].copy(), -gt.R[BAD] @ moved)
    return poses


def _start(seq: Sequence, poses) -> tuple[PatchVO, float]:
    """Run the VO with ``init=sfm`` over FRAMES frames; returns it and the error of BAD's centre after a
    Sim(3) alignment of every frame to the ground truth, in units of the BAD-to-FAR distance."""
    config = WildSlamConfig(init="sfm", loop="off", depth_hold="off")
    vo = PatchVO(config, seq.intrinsics.K(), seq.width, seq.height, FRAMES, make_estimator("klt", config))
    vo.start.sfm_poses, vo.start.sfm_depth = poses, float(np.median(seq.read_depth(0)))
    for f in range(FRAMES):
        vo.step(f, seq.read_image(f, gray=True))
    assert vo.initialized and vo.start.method == "sfm"
    frames, R, t = vo.poses()
    assert frames.tolist() == list(range(FRAMES))
    gt = seq.groundtruth()
    est, ref = camera_centers(R, t), camera_centers(gt.R, gt.t)[frames]
    aligned = umeyama(est, ref, with_scale=True).apply_points(est)
    return vo, float(np.linalg.norm(aligned[BAD] - ref[BAD]) / np.linalg.norm(ref[BAD] - ref[FAR]))


def test_a_misplaced_model_pose_does_not_survive_the_start(walk):
    """Even the first kept frame (the BA's fixed pose) placed 1.8x too far: the start's BA puts the other
    frames where the tracks say, relative to it, so the path stays sound after a similarity alignment."""
    _, sound = _start(walk, _model(walk, corrupt=False))
    _, misplaced = _start(walk, _model(walk, corrupt=True))
    assert sound < 0.05 and misplaced < 0.05
