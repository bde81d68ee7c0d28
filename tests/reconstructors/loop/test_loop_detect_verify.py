"""Place-recognition rule and geometric verification with relative Sim(3)."""

import numpy as np
import pytest

from reconstructors.loop.detect import LoopDetector, LoopDetectorConfig
from reconstructors.loop.verify import (
    Features,
    VerifyConfig,
    dense_depth_lookup,
    keypoint_depth_lookup,
    relative_sim3,
    sift_features,
)
from wildbench.core.geometry import compose, invert
from wildbench.core.sequence import Sequence


def _unit(v):
    return v / np.linalg.norm(v)


def _place_descriptors(places, rng, noise=0.05, dim=32):
    """Descriptors of frames that see ``places[i]``; same place -> similar descriptor."""
    centres = {p: _unit(rng.normal(size=dim)) for p in set(places)}
    return [_unit(centres[p] + noise * rng.normal(size=dim)) for p in places]


def test_consecutive_rule_needs_consistent_matches():
    rng = np.random.default_rng(0)
    # frames 0..99 walk through places 0..99; frames 100..109 revisit places 10..19 (a true loop)
    places = list(range(100)) + list(range(10, 20))
    detector = LoopDetector(LoopDetectorConfig(skip=50, min_score=0.8, consecutive=3, match_window=5))
    found = [c for f, d in enumerate(_place_descriptors(places, rng)) if (c := detector.add(f, d))]
    assert found, "the revisit was not detected"
    first = found[0]
    assert first.query_frame in range(100, 103 + 3) and 10 <= first.match_frame <= 19
    assert all(abs((q - 90) - m) <= 1 for q, m in first.support)


def test_inconsistent_matches_are_rejected():
    rng = np.random.default_rng(1)
    # queries 100..105 each resemble a different, far apart old place: the query side is consecutive,
    # the matched side is not, so the paper's query-only rule would fire and ours must not
    places = list(range(100)) + [5, 60, 20, 80, 35, 70]
    detector = LoopDetector(LoopDetectorConfig(skip=30, min_score=0.8, consecutive=3, match_window=5))
    assert not [c for f, d in enumerate(_place_descriptors(places, rng)) if detector.add(f, d)]


def test_skip_window_and_suppression():
    rng = np.random.default_rng(2)
    places = list(range(60)) + list(range(10, 30))
    detector = LoopDetector(LoopDetectorConfig(skip=50, min_score=0.8, consecutive=3, match_window=5, suppress=30))
    accepted = []
    for f, d in enumerate(_place_descriptors(places, rng)):
        candidate = detector.add(f, d)
        if candidate:
            detector.mark_accepted(candidate)
            accepted.append(candidate)
    assert len(accepted) == 1  # the rest of the same revisit is suppressed
    # no match younger than the skip window
    assert all(c.query_frame - c.match_frame >= 50 for c in accepted)


@pytest.mark.parametrize("first_octave", [-1, 0])
def test_relative_sim3_recovers_pose_and_scale(tiny_sequence_dir, first_octave):
    """Also with SIFT from the frame's own size (``first_octave=0``): its keypoints in the frame's pixels."""
    seq = Sequence.load(tiny_sequence_dir)
    gt = seq.groundtruth()
    a, b = 6, 10
    K = seq.intrinsics.K()
    scale_b = 2.5  # frame B's depths live at another (drifted) scale
    config = VerifyConfig()
    fa, fb = (Features.from_gray(seq.read_image(i, gray=True), config, first_octave) for i in (a, b))
    result = relative_sim3(fa, fb, dense_depth_lookup(seq.read_depth(a)),
                           dense_depth_lookup(seq.read_depth(b) * scale_b), K, config=config, seed=0)
    assert result.accepted, result.reason
    # truth: x_a = R_a R_b^T (x_b_true - t_b) + t_a with x_b_true = x_b / scale_b
    R_ab, t_ab = compose(gt.R[a], gt.t[a], *invert(gt.R[b], gt.t[b]))
    S = result.a_from_b
    assert abs(S.s[0] * scale_b - 1.0) < 0.02
    np.testing.assert_allclose(S.R[0], R_ab[0], atol=0.02)
    np.testing.assert_allclose(S.t[0], t_ab[0], atol=0.05 * np.linalg.norm(t_ab[0]) + 0.01)


def test_own_size_sift_keypoints_sit_where_the_doubled_ones_do(tiny_sequence_dir):
    """The keypoints found at both first octaves lie at the same frame pixels (each point of the smaller set
    within 0.5 px of one of the other's, for most of them), and own size finds fewer."""
    gray = Sequence.load(tiny_sequence_dir).read_image(6, gray=True)
    doubled, _, _ = sift_features(gray, VerifyConfig())
    own, _, _ = sift_features(gray, VerifyConfig(), first_octave=0)
    assert 0 < len(own) < len(doubled)
    nearest = np.min(np.linalg.norm(own[:, None] - doubled[None], axis=2), axis=1)
    assert np.median(nearest) < 0.5
    with pytest.raises(ValueError, match="first_octave"):
        sift_features(gray, VerifyConfig(), first_octave=1)


def test_unrelated_frames_are_not_verified(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    noise = np.random.default_rng(0).integers(0, 255, size=(seq.height, seq.width), dtype=np.uint8)
    result = relative_sim3(seq.read_image(0, gray=True), noise, dense_depth_lookup(seq.read_depth(0)),
                           dense_depth_lookup(np.ones((seq.height, seq.width), np.float32)), seq.intrinsics.K())
    assert not result.accepted


def test_stored_features_and_keypoint_depths_verify_like_the_images(tiny_sequence_dir):
    """What the loop closer keeps per keyframe (features, prior depth at the keypoints) gives the same
    verification as the images and dense depth maps it replaces."""
    from reconstructors.priors.scale import sample_depth

    seq = Sequence.load(tiny_sequence_dir)
    a, b, K, config = 6, 10, seq.intrinsics.K(), VerifyConfig()
    gray_a, gray_b = seq.read_image(a, gray=True), seq.read_image(b, gray=True)
    D_a, D_b = seq.read_depth(a), seq.read_depth(b)
    fa, fb = Features.from_gray(gray_a, config), Features.from_gray(gray_b, config)
    pts, des, _response = sift_features(gray_a, config)
    assert fa.descriptors.dtype == np.uint8 and np.array_equal(fa.descriptors.astype(np.float32), des)
    np.testing.assert_array_equal(fa.points, pts)

    def lookup(D, features):
        return keypoint_depth_lookup(features.points, sample_depth(D, features.points, pixel_centre=0.0))

    def dense(D):
        return lambda pixels: sample_depth(D, pixels, pixel_centre=0.0)

    from_images = relative_sim3(gray_a, gray_b, dense(D_a), dense(D_b), K, config, seed=0)
    from_store = relative_sim3(fa, fb, lookup(D_a, fa), lookup(D_b, fb), K, config, seed=0)
    assert from_images.accepted and from_store.accepted, (from_images.reason, from_store.reason)
    assert from_store.reason == from_images.reason
    for part in ("s", "R", "t"):
        np.testing.assert_allclose(getattr(from_store.a_from_b, part), getattr(from_images.a_from_b, part), atol=1e-9)
    # the keypoint lookup knows the keypoints only
    look = lookup(D_a, fa)
    assert np.isfinite(look(fa.points[:5])).all() and np.isnan(look(fa.points[:5] + 0.3)).all()


def test_the_strongest_verification_features_are_the_set_a_smaller_sift_extraction_keeps(tiny_sequence_dir):
    """Place recognition reads the strongest N verification features instead of a second SIFT pass: at a
    frame's own size they are the keypoints OpenCV keeps when asked for N features."""
    import cv2

    seq = Sequence.load(tiny_sequence_dir)
    gray = cv2.resize(seq.read_image(3, gray=True), (512, 288))  # a frame SIFT verifies at its own size
    config = VerifyConfig()
    features = Features.from_gray(gray, config)
    assert len(features.descriptors) > 60
    _kp, direct = cv2.SIFT_create(nfeatures=50).detectAndCompute(gray, None)
    ours = features.strongest(50)
    assert ours.shape == (50, 128)
    as_set = {row.tobytes() for row in ours.astype(np.uint8)}
    same = sum(row.astype(np.uint8).tobytes() in as_set for row in direct)
    assert same >= 0.95 * len(direct)  # ties in response at the cut may swap a few
