"""The ground plane that carries a walk's scale through a turn in place (reconstructors/wildslam/ground.py)."""

from __future__ import annotations

import numpy as np
import pytest

from reconstructors.wildslam.ground import fit_ground_plane, ground_inv_depth
from reconstructors.wildslam.lie import so3_exp
from wildbench.core.geometry import look_at_w2c

HEIGHT = 1.6  # camera above the ground (world z up, ground z = 0)


def _street(rng: np.random.Generator, n_ground: int = 150, n_walls: int = 150) -> np.ndarray:
    """Points on the ground (z = 0) and on two facades (x = +-4) ahead of a camera at (0, 0, HEIGHT)."""
    ground = np.c_[rng.uniform(-4, 4, n_ground), rng.uniform(2, 20, n_ground), np.zeros(n_ground)]
    side = rng.choice([-4.0, 4.0], n_walls)
    walls = np.c_[side, rng.uniform(2, 30, n_walls), rng.uniform(0, 10, n_walls)]
    return np.vstack([ground, walls])


def test_the_ground_is_found_among_facades_and_noise():
    rng = np.random.default_rng(0)
    pts = _street(rng) + rng.normal(0, 0.01, (300, 3))
    centre = np.array([0.0, 0.0, HEIGHT])
    plane = fit_ground_plane(pts, centre, down=np.array([0.0, 0.0, -1.0]), seed=1)
    assert plane is not None
    np.testing.assert_allclose(plane.normal, [0, 0, 1], atol=0.01)
    assert plane.height(centre) == pytest.approx(HEIGHT, abs=0.02)
    assert plane.inliers >= 140  # the ground, and the facades' lowest points only


def test_no_plane_when_nothing_level_is_below_the_camera():
    rng = np.random.default_rng(1)
    centre = np.array([0.0, 0.0, HEIGHT])
    walls = _street(rng, n_ground=0)
    assert fit_ground_plane(walls, centre, down=np.array([0.0, 0.0, -1.0])) is None  # facades only: upright
    assert fit_ground_plane(walls[:10], centre, down=np.array([0.0, 0.0, -1.0])) is None  # too few points
    scattered = rng.uniform(-5, 5, (200, 3)) * [1, 1, 0.3] + [0, 10, 0]
    assert fit_ground_plane(scattered, centre, down=np.array([0.0, 0.0, -1.0])) is None  # no one plane


def test_ground_inverse_depth_is_where_the_ray_meets_the_plane_in_any_heading():
    """A camera turning in place (every heading, looking 10 deg down) sees the ground at the same depths:
    the plane fitted before the turn gives them after it."""
    rng = np.random.default_rng(2)
    plane = fit_ground_plane(_street(rng), np.array([0.0, 0.0, HEIGHT]), down=np.array([0.0, 0.0, -1.0]))
    assert plane is not None
    centre = np.array([0.0, 0.0, HEIGHT])
    bearing = np.array([[0.0, 0.3, 1.0], [0.2, 0.1, 1.0], [0.0, -0.3, 1.0]])  # low, near the axis, above it
    for heading in np.deg2rad([0.0, 70.0, 180.0]):
        ahead = centre + [np.sin(heading), np.cos(heading), -np.tan(np.deg2rad(10))]
        R, t = (a[0] for a in look_at_w2c(centre, ahead, up=np.array([0.0, 0.0, 1.0])))
        inv = ground_inv_depth(plane, np.repeat(R[None], 3, 0), np.repeat(t[None], 3, 0), bearing, 8.0)
        ray = bearing @ R  # world directions at z-depth 1
        z = HEIGHT / -ray[:2, 2]  # exact z-depth of the ground along the two low rays
        np.testing.assert_allclose(1.0 / inv[:2], z, rtol=0.02)
        assert np.isnan(inv[2])  # above the horizon: never on the ground


def test_the_plane_moves_and_scales_with_the_camera_it_was_seen_from():
    """A pose-graph optimisation moves a keyframe and scales its scene: the plane seen from it follows."""
    rng = np.random.default_rng(3)
    centre = np.array([0.0, 0.0, HEIGHT])
    plane = fit_ground_plane(_street(rng), centre, down=np.array([0.0, 0.0, -1.0]))
    assert plane is not None
    R, t = (a[0] for a in look_at_w2c(centre, centre + [0.3, 1.0, -0.2], up=np.array([0.0, 0.0, 1.0])))
    normal_cam, height = plane.in_camera(R, t)
    # the world is turned, shifted and scaled by 1.5; the camera's pose in it follows, its scene is 1.5x deeper
    S, Rw, tw = 1.5, so3_exp(np.array([0.1, -0.2, 0.3]))[0], np.array([2.0, -1.0, 0.5])
    moved_centre = S * Rw @ centre + tw
    R2 = R @ Rw.T
    t2 = -R2 @ moved_centre
    moved = plane.moved_with(R2, t2, normal_cam, height, S)
    ground_point = np.array([1.0, 5.0, 0.0])
    assert moved.height(moved_centre) == pytest.approx(S * HEIGHT, rel=0.02)
    assert moved.normal @ (S * Rw @ ground_point + tw) + moved.offset == pytest.approx(0.0, abs=0.05)
