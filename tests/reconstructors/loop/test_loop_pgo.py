"""Sim(3) algebra and the scale-aware pose-graph optimisation."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from reconstructors.loop import sim3
from reconstructors.loop.pgo import PoseGraph, odometry_edges, optimize, relative, residuals, se3_from_sim3


def _random_xi(rng, n, scale=1.0):
    xi = rng.normal(size=(n, 7)) * scale
    xi[:3] = 0  # include special cases: pure rotation/scale ...
    xi[3, 3:6] = 0  # no rotation
    xi[4, 6] = 0  # no scale
    xi[5, 3:] = 0  # pure translation
    return xi


def test_exp_matches_matrix_exponential():
    rng = np.random.default_rng(0)
    xi = _random_xi(rng, 12)
    xi[:3] = rng.normal(size=(3, 7)) * 1e-10  # near zero
    S = sim3.exp(xi)
    for k in range(len(xi)):
        G = np.zeros((4, 4))
        G[:3, :3] = sim3.hat(xi[k, 3:6])[0] + xi[k, 6] * np.eye(3)
        G[:3, 3] = xi[k, :3]
        np.testing.assert_allclose(S.matrix()[k], expm(G), atol=1e-9)


def test_log_inverts_exp():
    rng = np.random.default_rng(1)
    xi = _random_xi(rng, 20, 0.8)
    np.testing.assert_allclose(sim3.exp(xi).log(), xi, atol=1e-9)


def test_group_laws():
    rng = np.random.default_rng(2)
    a, b = sim3.exp(rng.normal(size=(5, 7))), sim3.exp(rng.normal(size=(5, 7)))
    x = rng.normal(size=(5, 3))
    np.testing.assert_allclose(a.compose(b).apply(x), a.apply(b.apply(x)), atol=1e-9)
    np.testing.assert_allclose(a.inverse().apply(a.apply(x)), x, atol=1e-9)
    np.testing.assert_allclose(a.compose(b).matrix(), a.matrix() @ b.matrix(), atol=1e-9)


def _circle(n, radius=10.0):
    """World-to-camera poses on a circle, looking tangentially."""
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    C = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)
    R_c2w = Rotation.from_euler("z", (angles + np.pi / 2)[:, None]).as_matrix()
    R = np.transpose(R_c2w, (0, 2, 1))
    return sim3.Sim3.from_se3(R, -np.einsum("nij,nj->ni", R, C))


def test_pgo_recovers_a_drifting_loop():
    n = 60
    truth = _circle(n)
    true_rel = relative(truth, np.arange(n - 1), np.arange(1, n))
    # drift: each odometry step is corrupted by a small rotation, translation and scale error
    rng = np.random.default_rng(4)
    noise = sim3.exp(np.concatenate([rng.normal(0, 0.01, (n - 1, 3)), rng.normal(0, 0.003, (n - 1, 3)),
                                     np.full((n - 1, 1), 0.01)], axis=1))
    measured_rel = noise.compose(true_rel)
    # chain the drifting odometry from the first (fixed) pose
    drifted = [truth[0]]
    for k in range(n - 1):
        drifted.append(measured_rel[k].inverse().compose(drifted[-1]))
    drifted = sim3.concat(drifted)
    centers = lambda S: S.inverse().t  # noqa: E731 - camera centres of world-to-camera similarities
    drift_before = np.linalg.norm(centers(drifted)[-1] - centers(truth)[-1])
    assert drift_before > 1.0
    odometry = odometry_edges(drifted)
    loop = PoseGraph(i=[n - 1], j=[0], measurement=relative(truth, np.array([n - 1]), np.array([0])),
                     information=[100.0], is_loop=[True])
    graph = PoseGraph.concat([odometry, loop])
    result = optimize(drifted, graph, fixed=[0])
    assert result.converged and result.final_cost < result.initial_cost * 1e-2
    np.testing.assert_allclose(result.poses[0].matrix(), drifted[0].matrix(), atol=1e-12)  # gauge fixed
    error_after = np.linalg.norm(centers(result.poses) - centers(truth), axis=1).max()
    error_before = np.linalg.norm(centers(drifted) - centers(truth), axis=1).max()
    assert error_after < 0.2 * error_before
    # the loop edge is satisfied, scale drift is spread along the chain
    np.testing.assert_allclose(residuals(result.poses, loop), 0.0, atol=0.05)
    assert np.ptp(np.log(result.poses.s)) < np.ptp(np.log(drifted.s))


def test_pgo_exact_graph_is_a_fixed_point():
    truth = _circle(20)
    graph = odometry_edges(truth)
    result = optimize(truth, graph, fixed=[0])
    np.testing.assert_allclose(result.poses.matrix(), truth.matrix(), atol=1e-9)


def test_gauge_required():
    truth = _circle(5)
    with pytest.raises(ValueError, match="gauge"):
        optimize(truth, odometry_edges(truth), fixed=[])


def test_se3_from_sim3_scales_depths():
    rng = np.random.default_rng(5)
    S = sim3.exp(rng.normal(size=(4, 7)))
    R, t, depth_scale = se3_from_sim3(S)
    x_w = rng.normal(size=(4, 3))
    x_c_sim = S.apply(x_w)
    x_c_rigid = np.einsum("nij,nj->ni", R, x_w) + t
    np.testing.assert_allclose(x_c_rigid, x_c_sim * depth_scale[:, None], atol=1e-9)
