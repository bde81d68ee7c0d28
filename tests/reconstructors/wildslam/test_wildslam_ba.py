"""Unit tests of the wildslam Schur-complement bundle adjustment."""

from __future__ import annotations

import numpy as np
import pytest

from reconstructors.wildslam.backend import ba
from reconstructors.wildslam.lie import left_update, se3_exp, se3_log, so3_exp
from wildbench.core.geometry import look_at_w2c

K = (200.0, 200.0, 160.0, 120.0)


def _scene(seed: int = 0, n_frames: int = 6, n_patches: int = 40, noise_px: float = 0.3):
    """Cameras moving along x looking at a cloud of points; every patch seen by every other frame."""
    rng = np.random.default_rng(seed)
    eye = np.stack([np.linspace(0, 1.0, n_frames), np.zeros(n_frames), np.zeros(n_frames)], axis=1)
    eye[:, 1] += rng.normal(0, 0.05, n_frames)
    R, t = look_at_w2c(eye, eye + np.array([0.1, 0.0, 1.0]), up=(0.0, -1.0, 0.0))
    host = np.repeat(np.arange(n_frames), n_patches)
    P = len(host)
    fx, fy, cx, cy = K
    uv = np.stack([rng.uniform(20, 300, P), rng.uniform(20, 220, P)], axis=1)
    bearing = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(P)], axis=1)
    depth = rng.uniform(3.0, 8.0, P)
    Xw = np.einsum("nji,nj->ni", R[host], bearing * depth[:, None] - t[host])
    ep, ef = np.meshgrid(np.arange(P), np.arange(n_frames), indexing="ij")
    ep, ef = ep.ravel(), ef.ravel()
    keep = host[ep] != ef
    ep, ef = ep[keep], ef[keep]
    Xc = np.einsum("nij,nj->ni", R[ef], Xw[ep]) + t[ef]
    obs = np.stack([fx * Xc[:, 0] / Xc[:, 2] + cx, fy * Xc[:, 1] / Xc[:, 2] + cy], axis=1)
    obs += rng.normal(0, noise_px, obs.shape)
    truth = dict(R=R, t=t, inv_depth=1.0 / depth)
    pb = ba.BAProblem(R=R.copy(), t=t.copy(), free=np.arange(n_frames) >= 1, host=host, bearing=bearing,
                      inv_depth=1.0 / depth, edge_patch=ep, edge_frame=ef, target=obs,
                      weight=np.ones(len(ep)), K=K)
    return pb, truth, rng


def _perturb(pb: ba.BAProblem, rng, rot=0.01, trans=0.03, depth=0.2) -> None:
    xi = np.concatenate([rng.normal(0, rot, (len(pb.R), 3)), rng.normal(0, trans, (len(pb.R), 3))], axis=1)
    xi[~pb.free] = 0
    pb.R, pb.t = left_update(pb.R, pb.t, xi)
    pb.inv_depth = pb.inv_depth * np.exp(rng.normal(0, depth, len(pb.inv_depth)))


def test_lie_roundtrip():
    rng = np.random.default_rng(1)
    xi = rng.normal(0, 0.5, (20, 6))
    np.testing.assert_allclose(se3_log(*se3_exp(xi)), xi, atol=1e-9)
    R = so3_exp(rng.normal(0, 1, (5, 3)))
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_converges_to_truth_with_fixed_gauge():
    pb, truth, rng = _scene()
    pb.free = np.arange(len(pb.R)) >= 2  # two fixed poses fix the monocular scale
    _perturb(pb, rng)
    first_R, first_t = pb.R[0].copy(), pb.t[0].copy()
    res = ba.solve(pb, ba.BAOptions(iterations=15))
    at_truth = ba._Linearisation(pb, truth["R"], truth["t"], truth["inv_depth"], jacobians=False)
    assert res.costs[-1] <= ba._cost(pb, at_truth, truth["inv_depth"], ba.BAOptions(), None) < 0.05 * res.costs[0]
    np.testing.assert_array_equal(res.R[0], first_R)
    np.testing.assert_array_equal(res.t[0], first_t)
    C = -np.einsum("nji,nj->ni", res.R, res.t)
    C_true = -np.einsum("nji,nj->ni", truth["R"], truth["t"])
    assert np.abs(C - C_true).max() < 0.01  # path is 1 m long
    rel = np.abs(res.inv_depth / truth["inv_depth"] - 1)
    assert np.median(rel) < 0.01
    assert np.median(res.residual) < 0.6


def test_scale_anchor_fixes_monocular_gauge():
    pb, truth, rng = _scene(seed=2)
    _perturb(pb, rng)
    dist0 = np.linalg.norm(pb.R[1].T @ pb.t[1] - pb.R[0].T @ pb.t[0])
    pb.scale_anchor = (0, 1)
    res = ba.solve(pb, ba.BAOptions(iterations=15))
    dist = np.linalg.norm(res.R[1].T @ res.t[1] - res.R[0].T @ res.t[0])
    assert dist == pytest.approx(dist0, rel=1e-9)
    np.testing.assert_array_equal(res.R[0], pb.R[0])
    # up to the (fixed) scale the shape is the truth: compare scale-free ratios
    C = -np.einsum("nji,nj->ni", res.R, res.t)
    C_true = -np.einsum("nji,nj->ni", truth["R"], truth["t"])
    s = np.linalg.norm(C_true[1] - C_true[0]) / dist
    assert np.abs(s * (C - C[0]) - (C_true - C_true[0])).max() < 0.02
    assert np.median(np.abs(res.inv_depth / s / truth["inv_depth"] - 1)) < 0.02


def test_all_free_is_rejected():
    pb, _, _ = _scene(n_frames=3, n_patches=5)
    pb.free = np.ones(3, dtype=bool)
    with pytest.raises(ValueError, match="gauge"):
        ba.solve(pb)


def test_schur_step_equals_dense_solve():
    pb, _, rng = _scene(seed=3, n_frames=4, n_patches=6)
    _perturb(pb, rng)
    lin = ba._Linearisation(pb, pb.R, pb.t, pb.inv_depth, jacobians=True)
    prior = ba.DepthPrior(patch=np.array([0, 3, 7]), value=np.array([0.2, 0.3, 0.25]), weight=np.array([5.0, 1.0, 2.0]))
    opts = ba.BAOptions()
    Hpp, gp, Hpd, Hdd, gd = ba.normal_equations(pb, lin, pb.inv_depth, opts, prior)
    # dense reference: the full Jacobian built edge by edge (a test may loop)
    m, P = int(pb.free.sum()), len(pb.host)
    var = np.cumsum(pb.free) - 1
    rows, res, wts = [], [], []
    _, irls = ba._robust(np.sum(lin.r**2, axis=1), opts.robust, opts.robust_scale)
    for e in range(len(pb.edge_patch)):
        J = np.zeros((2, 6 * m + P))
        h, j = pb.host[pb.edge_patch[e]], pb.edge_frame[e]
        if pb.free[h]:
            J[:, 6 * var[h]: 6 * var[h] + 6] += lin.Jh[e]
        if pb.free[j]:
            J[:, 6 * var[j]: 6 * var[j] + 6] += lin.Jj[e]
        J[:, 6 * m + pb.edge_patch[e]] = lin.Jd[e]
        rows.append(J); res.append(lin.r[e]); wts += [pb.weight[e] * irls[e]] * 2
    for k in range(len(prior.patch)):
        J = np.zeros((1, 6 * m + P)); J[0, 6 * m + prior.patch[k]] = 1.0
        rows.append(J); res.append([pb.inv_depth[prior.patch[k]] - prior.value[k]]); wts.append(prior.weight[k])
    J = np.concatenate(rows); r = np.concatenate([np.ravel(x) for x in res]); W = np.array(wts)
    H = J.T @ (W[:, None] * J)
    g = -J.T @ (W * r)
    np.testing.assert_allclose(H[:6 * m, :6 * m], Hpp, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(H[:6 * m, 6 * m:], Hpd, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(np.diag(H[6 * m:, 6 * m:]), Hdd, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(H[6 * m:, 6 * m:], np.diag(Hdd), atol=1e-6)  # the depth block is diagonal
    np.testing.assert_allclose(g, np.concatenate([gp, gd]), rtol=1e-9, atol=1e-6)
    dp, dd = ba.solve_step(Hpp, gp, Hpd, Hdd, gd, lam=0.0)
    dense = np.linalg.solve(H + 1e-9 * (1.0 + Hdd.max()) * np.diag(np.r_[np.zeros(6 * m), np.ones(P)])
                            + 1e-9 * (1.0 + np.trace(Hpp) / len(Hpp)) * np.diag(np.r_[np.ones(6 * m), np.zeros(P)]), g)
    np.testing.assert_allclose(np.concatenate([dp, dd]), dense, rtol=1e-6, atol=1e-8)


def test_robust_loss_downweights_outliers():
    pb, truth, rng = _scene(seed=4)
    pb.free = np.arange(len(pb.R)) >= 2
    bad = rng.choice(len(pb.target), size=len(pb.target) // 10, replace=False)
    pb.target[bad] += rng.normal(0, 30, (len(bad), 2))
    _perturb(pb, rng, depth=0.1)
    res = ba.solve(pb, ba.BAOptions(iterations=20, robust="cauchy", robust_scale=1.0))
    C = -np.einsum("nji,nj->ni", res.R, res.t)
    C_true = -np.einsum("nji,nj->ni", truth["R"], truth["t"])
    assert np.abs(C - C_true).max() < 0.02
    good = np.setdiff1d(np.arange(len(pb.target)), bad)
    assert np.median(res.residual[good]) < 0.6 and np.median(res.residual[bad]) > 5


def test_depth_prior_pulls_unconstrained_depths():
    pb, truth, rng = _scene(seed=5, n_frames=4, n_patches=10)
    pb.free = np.arange(len(pb.R)) >= 2
    # patch 0 loses all its observations but one, and that one gets no weight: only the prior decides it
    pb.weight[pb.edge_patch == 0] = 0.0
    prior = ba.DepthPrior(patch=np.array([0]), value=np.array([0.5]), weight=np.array([10.0]))
    res = ba.solve(pb, ba.BAOptions(iterations=5), prior)
    assert res.inv_depth[0] == pytest.approx(0.5, rel=1e-3)
    res_free = ba.solve(pb, ba.BAOptions(iterations=5))
    assert res_free.inv_depth[0] == pytest.approx(pb.inv_depth[0])


def test_rotation_only_poses_keep_their_centre():
    pb, truth, rng = _scene(seed=4)
    _perturb(pb, rng)
    pb.rotation_only = np.zeros(len(pb.R), dtype=bool)
    pb.rotation_only[[2, 4]] = True
    C0 = -np.einsum("nji,nj->ni", pb.R, pb.t)
    res = ba.solve(pb, ba.BAOptions(iterations=10))
    C = -np.einsum("nji,nj->ni", res.R, res.t)
    np.testing.assert_allclose(C[[2, 4]], C0[[2, 4]], atol=1e-9)
    assert np.abs(C[[1, 3, 5]] - C0[[1, 3, 5]]).max() > 1e-4  # the others move
    R_rel = np.einsum("nij,nkj->nik", res.R[[2, 4]], pb.R[[2, 4]])
    assert np.abs(R_rel - np.eye(3)).max() > 1e-5  # and the held ones still turn
    assert res.costs[-1] < res.costs[0]


def test_depth_gauge_fixes_the_scale_of_a_turn_in_place():
    """Fixed poses sharing one centre (here one fixed pose, no anchor) leave the scale free;
    ``gauge_inv_depth`` fixes it at the median inverse depth."""
    pb, truth, rng = _scene(seed=5)
    C = -np.einsum("nji,nj->ni", pb.R, pb.t)
    target = 0.5 * float(np.median(pb.inv_depth))
    pb.gauge_inv_depth = target
    res = ba.solve(pb, ba.BAOptions(iterations=10))
    assert np.median(res.inv_depth) == pytest.approx(target, rel=1e-9)
    # the map is the same one scaled by 2 about the common centre: poses and residuals unchanged up to it
    C_res = -np.einsum("nji,nj->ni", res.R, res.t)
    np.testing.assert_allclose(C_res[1:] - C[0], 2.0 * (C[1:] - C[0]), atol=0.02)
    assert np.median(res.residual) < 0.6


def test_depth_gauge_by_targets_puts_the_chosen_patches_at_their_depths():
    """With ``gauge_targets`` the free scale is the one that puts the patches that have a target at it (the
    median ratio), whatever the other patches' depths: the ground's depths through a turn in place."""
    pb, truth, rng = _scene(seed=5)
    targets = np.full(len(pb.inv_depth), np.nan)
    chosen = np.arange(0, len(targets), 3)
    targets[chosen] = 0.5 * pb.inv_depth[chosen]  # these patches are twice as far: the map is twice as large
    pb.gauge_inv_depth = float(np.median(pb.inv_depth))  # ignored while the targets are given
    pb.gauge_targets = targets
    res = ba.solve(pb, ba.BAOptions(iterations=10))
    assert np.median(res.inv_depth[chosen] / targets[chosen]) == pytest.approx(1.0, rel=1e-9)
    assert np.median(res.inv_depth) == pytest.approx(0.5 * np.median(pb.inv_depth), rel=0.05)
    assert np.median(res.residual) < 0.6
