"""Covisible pair selection of the post-refinement (``reconstructors.refine.pairs``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from reconstructors.refine.pairs import covisible_pairs, pair_gaps

W, H = 320, 240
K = np.array([[250.0, 0, W / 2], [0, 250.0, H / 2], [0, 0, 1]])  # 65 deg across


def _poses(centres: np.ndarray, yaw_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = Rotation.from_euler("y", yaw_deg[:, None], degrees=True).as_matrix().transpose(0, 2, 1)  # world-to-camera
    t = -np.einsum("nij,nj->ni", R, centres)
    return R, t


def test_gaps_are_consecutive_then_grow_to_the_window():
    gaps = pair_gaps(3, 1.5, 60)
    assert gaps[:3].tolist() == [1, 2, 3]
    assert np.all(np.diff(gaps) > 0) and gaps[-1] <= 60 and gaps[-1] > 30
    assert pair_gaps(5, 2.0, 4).tolist() == [1, 2, 3, 4]


def test_a_turn_in_place_pairs_only_overlapping_views():
    """30 deg a frame with a 65 deg field of view: the next frame overlaps, two frames on (60 deg) hardly,
    three frames on (90 deg) not at all; the next frame is always paired."""
    n = 12
    R, t = _poses(np.zeros((n, 3)), 30.0 * np.arange(n))
    pairs, counts = covisible_pairs(R, t, K, W, H, np.full(n, 5.0), near=3, growth=1.5, window=10,
                                    min_overlap=0.3)
    gaps = {j - i for i, j in pairs}
    assert {(i, i + 1) for i in range(n - 1)} <= pairs
    assert 3 not in gaps and max(gaps) <= 2 and counts["kept"] == len(pairs) < counts["tried"]


def test_a_slow_forward_walk_reaches_to_the_window():
    """A camera walking forward 0.05 m a frame in front of a wall 10 m away: every tried gap overlaps."""
    n = 80
    centres = np.c_[np.zeros(n), np.zeros(n), 0.05 * np.arange(n)]
    R, t = _poses(centres, np.zeros(n))
    pairs, _ = covisible_pairs(R, t, K, W, H, np.full(n, 10.0), near=3, growth=1.5, window=60, min_overlap=0.3)
    gaps = pair_gaps(3, 1.5, 60)
    assert pairs == {(i, i + g) for g in gaps.tolist() for i in range(n - g)}
    assert len(pairs) < 20 * n  # the blind sequential window would match 20 a frame


def test_a_fast_sideways_move_stops_where_views_part():
    """1.5 m a frame sideways, 5 m from the scene (the view is 6.4 m wide there): two frames on (3 m) the views
    share 60 % of the samples, three frames on (4.5 m) 20 %, below the 30 % asked."""
    n = 30
    R, t = _poses(np.c_[1.5 * np.arange(n), np.zeros(n), np.zeros(n)], np.zeros(n))
    pairs, _ = covisible_pairs(R, t, K, W, H, np.full(n, 5.0), near=3, growth=1.5, window=20, min_overlap=0.3)
    assert {j - i for i, j in pairs} == {1, 2}
