"""Geometry of the synthetic mitsuba world: conventions, markers, depth, dynamics, sky, feature matching."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wildbench.core.geometry import invert, look_at_w2c, mitsuba_c2w_to_w2c, w2c_to_mitsuba_c2w
from wildbench.core.labels import LABEL_IDS
from wildbench.core.sequence import Sequence

pytestmark = pytest.mark.slow
DYNAMIC = [LABEL_IDS[k] for k in ("pedestrian", "vehicle")]


def _project(K, R, t, X):
    x = (R @ X.T).T + t
    return x[:, :2] / x[:, 2:3] @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2], x[:, 2]


def _backproject(K, R, t, depth, pixels):
    """World points of integer pixel indices (N, 2: col, row) with their z-depth."""
    z = depth[pixels[:, 1], pixels[:, 0]].astype(np.float64)
    uv = pixels + 0.5
    cam = np.stack([(uv[:, 0] - K[0, 2]) / K[0, 0] * z, (uv[:, 1] - K[1, 2]) / K[1, 1] * z, z], 1)
    R_c2w, C = invert(R, t)
    return cam @ R_c2w[0].T + C[0]


def _reprojection(seq: Sequence, i: int, j: int):
    """Reproject every finite-depth pixel of frame i into j.

    Returns, for pixels landing inside frame j: label and instance in i, predicted z in j, depth of j there
    (bilinear), instance and label of j there.
    """
    K = seq.intrinsics.K()
    gt = seq.groundtruth()
    di, dj = seq.read_depth(i), seq.read_depth(j)
    li, ii, ij, lj = seq.read_semantics(i), seq.read_instances(i), seq.read_instances(j), seq.read_semantics(j)
    rows, cols = np.nonzero(np.isfinite(di))
    X = _backproject(K, gt.R[i], gt.t[i], di, np.stack([cols, rows], 1))
    uv, z = _project(K, gt.R[j], gt.t[j], X)
    c, r = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (z > 0) & (c >= 0) & (r >= 0) & (c < seq.width) & (r < seq.height)
    sel = np.flatnonzero(inside)
    # bilinear depth of frame j at the projected point (nearest where a neighbour has no depth)
    x, y = uv[sel, 0] - 0.5, uv[sel, 1] - 0.5
    x0 = np.clip(np.floor(x).astype(int), 0, seq.width - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, seq.height - 2)
    fx, fy = np.clip(x - x0, 0, 1), np.clip(y - y0, 0, 1)
    quad = np.stack([dj[y0, x0], dj[y0, x0 + 1], dj[y0 + 1, x0], dj[y0 + 1, x0 + 1]], 1).astype(np.float64)
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], 1)
    bilinear = np.where(np.isfinite(quad).all(1), (np.nan_to_num(quad, posinf=0.0) * w).sum(1), np.inf)
    nearest = dj[r[sel], c[sel]]
    z_j = np.where(np.isfinite(bilinear), bilinear, nearest)
    return (li[rows[sel], cols[sel]], ii[rows[sel], cols[sel]], z[sel], z_j, ij[r[sel], c[sel]], lj[r[sel], c[sel]])


def test_mitsuba_look_at_to_opencv_w2c():
    """mitsuba's look_at frame (+X left, +Y up, +Z forward) converts to the OpenCV world-to-camera pose."""
    from wildbench.data.synth.renderer import load_mitsuba

    mi = load_mitsuba()
    rng = np.random.default_rng(0)
    for _ in range(5):
        eye, target = rng.normal(size=3) * 5, rng.normal(size=3) * 5
        T = np.array(mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=target.tolist(),
                                                     up=[0.0, 0.0, 1.0]).matrix, dtype=np.float64)
        R, t = mitsuba_c2w_to_w2c(T)
        R_ref, t_ref = look_at_w2c(eye, target, up=(0.0, 0.0, 1.0))
        np.testing.assert_allclose(R, R_ref, atol=1e-5)
        np.testing.assert_allclose(t, t_ref, atol=1e-4)
        np.testing.assert_allclose(w2c_to_mitsuba_c2w(R, t)[0], T, atol=1e-5)
        # a point to mitsuba's +X (left) projects left of the principal point, +Y (up) above it
        left_up = T[:3, :3] @ np.array([1.0, 1.0, 4.0]) + T[:3, 3]
        cam = R[0] @ left_up + t[0]
        assert cam[0] < 0 and cam[1] < 0 and cam[2] > 0


def test_markers_land_at_projected_pixels():
    """Small spheres at known points, isolated by a white-minus-black render, sit < 1 px from their projection."""
    from wildbench.data.synth.paths import build_path, frame_poses
    from wildbench.data.synth.scene import SceneRenderer
    from wildbench.data.synth.world import build_world

    w, h = 320, 180
    path = build_path("forward", frames=10, fps=10, seed=2)
    R, t, _ = frame_poses(path, 10, seed=2)
    k = 3
    from wildbench.data.synth.scene import intrinsics_for

    K = intrinsics_for(w, h, 70.0).K()
    targets = np.array([[60, 50], [250, 40], [160, 95], [40, 140], [280, 150], [120, 30], [200, 120]], float)
    depths = np.array([4.0, 6.0, 5.0, 3.5, 4.5, 7.0, 5.5])
    R_c2w, C = invert(R[k], t[k])
    cam = np.stack([(targets[:, 0] - K[0, 2]) / K[0, 0], (targets[:, 1] - K[1, 2]) / K[1, 1], np.ones(7)], 1)
    X = (cam * depths[:, None]) @ R_c2w[0].T + C[0] + np.array([0.013, -0.021, 0.017])  # off pixel centres
    world = build_world(path, 2, markers=[(x, 0.06) for x in X])
    world.actors = []
    renderer = SceneRenderer(world, w, h, spp=8)
    renderer.set_frame(R[k], t[k], 0.0)
    for m in range(len(X)):
        renderer.set_marker_reflectance(m, 1.0)
    white = renderer.render(seed=5).astype(np.float64).sum(2)
    for m in range(len(X)):
        renderer.set_marker_reflectance(m, 0.0)
    black = renderer.render(seed=5).astype(np.float64).sum(2)
    diff = np.clip(white - black, 0, None)
    expected, _ = _project(K, R[k], t[k], X)
    errors = []
    for (u, v) in expected:
        c0, r0 = int(u) - 8, int(v) - 8
        win = diff[max(r0, 0):r0 + 17, max(c0, 0):c0 + 17]
        assert win.sum() > 100, f"marker near ({u:.1f}, {v:.1f}) not visible"
        rr, cc = np.mgrid[max(r0, 0):r0 + 17, max(c0, 0):c0 + 17]
        centroid = np.array([(cc * win).sum() / win.sum() + 0.5, (rr * win).sum() / win.sum() + 0.5])
        errors.append(np.linalg.norm(centroid - np.array([u, v])))
    assert max(errors) < 1.0, errors
    assert np.mean(errors) < 0.3, errors
    # the ray-cast ground truth sees the same markers at the same place
    truth = renderer.cast()
    for m, (u, v) in enumerate(expected):
        rr, cc = np.nonzero(truth.instances == 60000 + m)
        assert len(rr) and np.hypot(cc.mean() + 0.5 - u, rr.mean() + 0.5 - v) < 1.0
        z = truth.depth[int(v), int(u)]
        assert abs(z - (R[k] @ X[m] + t[k])[2]) < 0.07  # sphere radius


def test_depth_reprojects_between_frames(synth_sequence):
    seq = Sequence.load(synth_sequence("forward", frames=40, size=(320, 180)))
    for i, j in ((2, 3), (10, 12), (30, 33)):
        li, _, z_pred, z_j, _, _ = _reprojection(seq, i, j)
        static = ~np.isin(li, DYNAMIC) & np.isfinite(z_j)
        assert static.sum() > 0.5 * seq.width * seq.height
        rel = np.abs(z_pred[static] - z_j[static]) / z_j[static]
        assert np.median(rel) < 0.01, (i, j, np.median(rel))


def test_dynamic_objects_move_while_static_pixels_reproject(synth_sequence):
    seq = Sequence.load(synth_sequence("crowd", frames=40, size=(160, 90)))
    moved_frac, static_frac, n_dynamic = [], [], 0
    for i in range(0, 30, 5):
        li, ii, z_pred, z_j, ij, lj = _reprojection(seq, i, i + 4)
        ok = np.isfinite(z_j) & (np.abs(z_pred - z_j) < 0.01 * z_j) & (ii == ij)
        dyn = np.isin(li, DYNAMIC)
        static = ~dyn & ~np.isin(lj, DYNAMIC)  # static in i and not hidden behind a moving object in j
        n_dynamic += dyn.sum()
        moved_frac.append(1 - ok[dyn].mean() if dyn.any() else np.nan)
        static_frac.append(ok[static].mean())
    assert n_dynamic > 300
    assert np.nanmean(moved_frac) > 0.8, moved_frac  # dynamic pixels do not reproject: they moved
    assert np.mean(static_frac) > 0.85 and min(static_frac) > 0.8, static_frac  # the rest: edges, disocclusions
    # the labelled dynamic pixels differ between frames
    a, b = seq.read_semantics(0), seq.read_semantics(4)
    assert (np.isin(a, DYNAMIC) != np.isin(b, DYNAMIC)).sum() > 50


def test_sky_label_depth_and_masks(synth_sequence):
    folder = synth_sequence("forward", frames=40, size=(320, 180))
    seq = Sequence.load(folder)
    extra = json.loads((folder / "sequence.json").read_text())["extra"]
    assert extra["depth"]["sky"] == "inf" and extra["depth"]["kind"] == "z"
    assert seq.info.ground_truth == {"intrinsics": True, "depth": True, "semantics": True, "instances": True,
                                     "masks": True, "poses": True}
    n_sky = 0
    for i in range(len(seq)):
        labels, depth, mask = seq.read_semantics(i), seq.read_depth(i), seq.read_mask(i)
        sky = labels == LABEL_IDS["sky"]
        n_sky += sky.sum()
        assert np.all(np.isposinf(depth[sky])) and np.all(np.isfinite(depth[~sky])) and np.all(depth[~sky] > 0)
        assert not mask[sky].any() and not mask[np.isin(labels, DYNAMIC)].any()
        assert mask[labels == LABEL_IDS["building"]].all()
    assert n_sky > 100


def test_sift_matches_between_neighbouring_frames_are_clean(synth_sequence):
    """OpenCV SIFT, ratio test 0.75, RANSAC fundamental matrix (1 px): median inlier ratio of neighbours >= 0.8.

    Measured (seed 0, 320x180, 4 spp, 0.5 m per frame): median 0.86, minimum 0.82 (field notes: path tracing
    at 16 spp gave ~0.1).
    """
    import cv2

    seq = Sequence.load(synth_sequence("forward", frames=40, size=(320, 180)))
    sift = cv2.SIFT_create()
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    ratios = []
    for i in range(0, 12):
        kp1, d1 = sift.detectAndCompute(seq.read_image(i, gray=True), None)
        kp2, d2 = sift.detectAndCompute(seq.read_image(i + 1, gray=True), None)
        good = [m for m, n in matcher.knnMatch(d1, d2, k=2) if m.distance < 0.75 * n.distance]
        p1 = np.float32([kp1[m.queryIdx].pt for m in good])
        p2 = np.float32([kp2[m.trainIdx].pt for m in good])
        assert len(good) > 100
        _, inl = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, 1.0, 0.999)
        ratios.append(inl.mean())
    assert np.median(ratios) >= 0.8 and min(ratios) > 0.6, ratios
