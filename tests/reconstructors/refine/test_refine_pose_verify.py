"""Verification of matches by known poses (reconstructors/refine/pose_verify.py) and its epipolar geometry."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from reconstructors.refine.pose_verify import pose_inliers, transfer_distance
from wildbench.core.geometry import compose, fundamental_from_pose, invert, sampson_distance

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])


def project(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = (X @ R.T + t) @ K.T
    return x[:, :2] / x[:, 2:3]


def two_views(rng: np.random.Generator, baseline: float) -> tuple[np.ndarray, ...]:
    X = rng.uniform([-2, -1.5, 4], [2, 1.5, 8], size=(200, 3))
    R1, t1 = np.eye(3), np.zeros(3)
    R2 = Rotation.from_rotvec([0.02, -0.1, 0.01]).as_matrix()
    t2 = -R2 @ np.array([baseline, 0.05 * baseline, 0.0])
    return R1, t1, R2, t2, project(R1, t1, X), project(R2, t2, X)


def test_sampson_distance_is_zero_on_true_matches_and_the_line_distance_off_them():
    rng = np.random.default_rng(0)
    R1, t1, R2, t2, p1, p2 = two_views(rng, 0.5)
    R, t = compose(R2, t2, *invert(R1, t1))
    F = fundamental_from_pose(K, K, R, t)[0]
    assert np.max(sampson_distance(F, p1, p2)) < 1e-6
    # moved perpendicular to its epipolar line by 3 px, a match is about 3 px / sqrt(2) off (both images share it)
    line = np.concatenate([p1, np.ones((len(p1), 1))], axis=1) @ F.T
    normal = line[:, :2] / np.linalg.norm(line[:, :2], axis=1, keepdims=True)
    d = sampson_distance(F, p1, p2 + 3.0 * normal)
    assert np.allclose(d, 3.0 / np.sqrt(2.0), rtol=0.1), d[:5]
    assert np.all(np.isinf(sampson_distance(np.zeros((3, 3)), p1, p2)))


def test_pose_inliers_keep_true_matches_and_drop_wrong_ones():
    rng = np.random.default_rng(1)
    R1, t1, R2, t2, p1, p2 = two_views(rng, 0.5)
    wrong = rng.permutation(len(p2))[:50]
    shuffled = p2.copy()
    shuffled[wrong] = rng.uniform([0, 0], [320, 240], size=(50, 2))
    good, model = pose_inliers(K, R1, t1, R2, t2, p1, shuffled, max_error=2.0)
    assert not model.rotation
    truth = np.ones(len(p1), bool)
    truth[wrong] = False
    assert np.all(good[truth])
    assert good[wrong].mean() < 0.2  # a random point is rarely within 2 px of its epipolar line


def test_a_pose_far_off_across_the_epipolar_lines_keeps_few_matches():
    """A 10 deg tilt or roll error of the second pose moves the points across the (horizontal) epipolar lines
    of a sideways baseline: most matches fail.  A pan error moves them along the lines, which an epipolar test
    cannot see (nor can RANSAC's): the triangulation's reprojection test over more views is what catches it."""
    rng = np.random.default_rng(2)
    R1, t1, R2, t2, p1, p2 = two_views(rng, 0.5)
    share = {}
    for name, axis in (("tilt", [1.0, 0.0, 0.0]), ("roll", [0.0, 0.0, 1.0]), ("pan", [0.0, 1.0, 0.0])):
        off = Rotation.from_rotvec(np.deg2rad(10.0) * np.array(axis)).as_matrix()
        good, _ = pose_inliers(K, R1, t1, off @ R2, off @ t2, p1, p2, max_error=4.0)
        share[name] = good.mean()
    assert share["tilt"] < 0.05 and share["roll"] < 0.5, share
    assert share["pan"] > 0.5, share


def test_a_pure_rotation_is_held_to_its_homography():
    rng = np.random.default_rng(3)
    R1, t1, R2, _, p1, _ = two_views(rng, 0.5)
    X = np.concatenate([p1, np.ones((len(p1), 1))], axis=1) @ np.linalg.inv(K).T * 5.0  # any depth
    p2 = project(R2, np.zeros(3), X)
    good, model = pose_inliers(K, R1, t1, R2, np.zeros(3), p1, p2, max_error=1.0)
    assert model.rotation and good.all()
    H = K @ R2 @ np.linalg.inv(K)
    assert np.allclose(transfer_distance(H, p1, p2 + [[2.0, 0.0]]), 2.0)
    good, _ = pose_inliers(K, R1, t1, R2, np.zeros(3), p1, p2 + [[2.0, 0.0]], max_error=1.0)
    assert not good.any()
