"""Covisible pair selection of the post-refinement (``reconstructors.refine.pairs``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from reconstructors.refine.config import RefineConfig
from reconstructors.refine.pairs import covisible_pairs, keyframe_neighbour_pairs, pair_gaps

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


def test_each_other_frame_meets_its_nearest_keyframes_alternately_before_and_after():
    """Keyframes at 0, 3, 5: frame 1 and 2 meet 0 and 3, frame 4 meets 3 and 5, frames 6 and 7 (none after)
    the two before them; keyframes are never paired here; three partners take the second one before first."""
    is_key = np.array([1, 0, 0, 1, 0, 1, 0, 0], dtype=bool)
    assert keyframe_neighbour_pairs(is_key, 2) == {(0, 1), (1, 3), (0, 2), (2, 3), (3, 4), (4, 5), (5, 6), (3, 6),
                                                   (5, 7), (3, 7)}
    three = keyframe_neighbour_pairs(is_key, 3)
    assert {(0, 4), (3, 4), (4, 5)} <= three and (1, 5) in three
    assert keyframe_neighbour_pairs(np.ones(4, dtype=bool), 2) == set()
    assert keyframe_neighbour_pairs(np.zeros(4, dtype=bool), 2) == set()


def test_the_other_frames_are_extracted_at_a_share_of_the_keyframes_size():
    """Half the keyframes' extracted side: 512x288 frames (not doubled) at 256; 256x144 frames, which the
    keyframes double, at their own 256; a larger share than the frame doubles it."""
    cfg = RefineConfig()
    assert cfg.others_sift(512, 288) == (256, 0)
    assert cfg.others_sift(256, 144) == (256, 0)
    assert cfg.others_sift(1920, 1080) == (960, 0)
    assert RefineConfig(max_image_size=1024).others_sift(1920, 1080) == (512, 0)
    assert RefineConfig(others_scale=0.75).others_sift(256, 144) == (192, -1)
