"""End-to-start drift (metrics.drift): the gap between first and last pose, after a Sim(3) alignment."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from metrics.drift import end_to_start_drift


def _circle(n: int = 200, radius: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0.0, 2 * np.pi, n)  # first and last pose at the same place
    C = np.stack([radius * np.cos(a), radius * np.sin(a), 0.1 * np.sin(3 * a)], 1)
    R = Rotation.from_euler("z", (a + np.pi / 2)[:, None]).as_matrix()
    return R, C


def test_closed_estimate_under_any_similarity_has_no_drift():
    R, C = _circle()
    g = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    est_C = 0.37 * C @ g.T + np.array([5.0, -2.0, 1.0])
    est_R = np.einsum("ij,njk->nik", g, R)
    d = end_to_start_drift(R, C, est_R, est_C)
    assert d.error_m < 1e-9 and d.rot_error_deg < 1e-6 and d.ref_gap < 1e-9
    assert d.path_length == pytest.approx(2 * np.pi * 10.0, rel=0.01)


def test_open_gap_is_measured_whole_where_the_ate_halves_it():
    R, C = _circle()
    n = len(C)
    gap = np.array([0.0, 0.0, 0.6])  # a drift that grows linearly to 0.6 m (out of the loop's plane)
    est_C = C + np.linspace(0.0, 1.0, n)[:, None] * gap
    d = end_to_start_drift(R, C, R, est_C)
    assert d.error_m == pytest.approx(0.6, rel=0.05)
    assert d.error_pct == pytest.approx(100 * d.error_m / d.path_length)
    from metrics.accuracy import ate

    # the Sim(3) ATE spreads the same gap: each end only about half of it off
    res = ate(R, C, R, est_C)
    assert res.errors[-1] < 0.4 and res.errors[0] < 0.4


def test_rotation_drift_and_input_checks():
    R, C = _circle()
    est_R = R.copy()
    est_R[-1] = est_R[-1] @ Rotation.from_euler("x", 2.0, degrees=True).as_matrix()
    assert end_to_start_drift(R, C, est_R, C).rot_error_deg == pytest.approx(2.0, abs=1e-6)
    with pytest.raises(ValueError):
        end_to_start_drift(R[:2], C[:2], R[:2], C[:2])
    with pytest.raises(ValueError):
        end_to_start_drift(R, C, R[:-1], C[:-1])
