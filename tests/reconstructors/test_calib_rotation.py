"""The focal length of a turning camera from its pairs' homographies (``reconstructors.calib.rotation``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from reconstructors.calib.rotation import focal_from_homographies, rotation_residual

W, H, F = 640, 480, 800.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


def _turns(n: int, seed: int, max_deg: float = 8.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return Rotation.from_rotvec(np.radians(max_deg) * rng.uniform(-1, 1, (n, 3)) / np.sqrt(3)).as_matrix()


def test_a_turning_cameras_homographies_give_its_focal_length():
    """``H = K R K^-1`` for 12 turns of a few degrees, scaled arbitrarily and slightly noisy: the focal length
    comes back within 1 %, with a small residual against large ones at the ends of the range."""
    rng = np.random.default_rng(0)
    Hs = np.einsum("ij,njk,kl->nil", K, _turns(12, 1), np.linalg.inv(K))
    Hs = Hs * rng.uniform(0.5, 2.0, (12, 1, 1)) + 1e-6 * rng.normal(size=(12, 3, 3))
    fit = focal_from_homographies(Hs, np.full(12, 100.0), W, H, min_fov_deg=10.0, max_fov_deg=150.0)
    assert abs(fit.focal - F) / F < 0.01
    assert fit.residual < 1e-3 and min(fit.residual_at_ends) > 20 * fit.residual
    assert fit.pairs == 12


def test_a_plane_seen_from_two_places_is_no_turn():
    """Homographies of a plane between translated cameras (``K (R + t n^T / d) K^-1``, baselines of a tenth of
    the depth): the residual at the best focal length stays large."""
    rng = np.random.default_rng(2)
    R = _turns(12, 3, max_deg=3.0)
    t = 0.1 * rng.normal(size=(12, 3, 1))
    n = np.array([[0.0, 0.0, 1.0]])
    Hs = np.einsum("ij,njk,kl->nil", K, R + t @ n[None] / 1.0, np.linalg.inv(K))
    fit = focal_from_homographies(Hs, np.ones(12), W, H, min_fov_deg=10.0, max_fov_deg=150.0)
    assert fit.residual > 0.01


def test_the_residual_is_zero_only_at_the_true_focal_length():
    Hs = np.einsum("ij,njk,kl->nil", K, _turns(5, 4), np.linalg.inv(K))
    residual = rotation_residual(Hs, np.ones(5), np.array([0.5 * F, F, 2.0 * F]), W, H)
    assert residual[1] < 1e-9 < residual[0] and residual[2] > 1e-9
