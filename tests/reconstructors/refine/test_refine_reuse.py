"""The refinement's SIFT reused from the caller (``features=reuse``): OpenCV's features written in COLMAP's
conventions, the keyframes not extracted again, the other frames described by the same detector."""

from __future__ import annotations

import cv2  # noqa: F401  - before pycolmap: the other order crashes cv2's PNG writer
import numpy as np
import pytest

from reconstructors.colmap.common import colmap_sift_bytes, write_opencv_features
from reconstructors.loop.verify import Features, VerifyConfig
from reconstructors.refine import RefineConfig, refine_reconstruction
from reconstructors.refine.features import ReusedFeatures, other_frame_features
from wildbench.core.colmap_model import build_reconstruction, image_name
from wildbench.core.sequence import Sequence

FRAMES, SIZE = 30, (320, 240)
FAST = dict(overlap=10, max_num_features=1024, threads=2)
#: The loop closer's settings: 240-row frames are upsampled to 480 rows before OpenCV's SIFT doubles them.
LOOP = VerifyConfig()


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Sequence:
    from wildbench.data.tiny import make_tiny_sequence

    return make_tiny_sequence(tmp_path_factory.mktemp("reuse") / "room", frames=FRAMES, width=SIZE[0],
                              height=SIZE[1])


def loop_features(seq: Sequence, frames: list[int]) -> ReusedFeatures:
    """The features the loop closer keeps for ``frames`` (its SIFT on the grey frame), as the SLAM hands them."""
    by_frame = {f: Features.from_gray(seq.read_image(f, gray=True), LOOP) for f in frames}
    return ReusedFeatures(by_frame=by_frame, side=2 * 2 * max(SIZE))


def colmap_sift(seq: Sequence, frame: int, tmp_path) -> np.ndarray:
    """COLMAP's own SIFT keypoints (N, 2) of ``frame``, doubled as the loop closer's are."""
    import pycolmap

    extraction = pycolmap.FeatureExtractionOptions(num_threads=1, max_image_size=1024)
    extraction.sift.first_octave = -1
    db_path = tmp_path / "colmap.db"
    pycolmap.extract_features(db_path, seq.root / "images", image_names=[image_name(seq, frame)],
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    with pycolmap.Database.open(db_path) as db:
        image = db.read_all_images()[0]
        return db.read_keypoints(image.image_id)[:, :2], db.read_descriptors(image.image_id).data


def test_opencv_sift_lands_where_colmap_sift_does_and_its_descriptors_convert(room, tmp_path):
    """The keypoints both detectors find agree to a few hundredths of a pixel once OpenCV's are shifted to
    COLMAP's pixel centres (+0.5; OpenCV's doubling shift is taken out by the loop's SIFT), and the converted
    descriptors point where COLMAP's do."""
    from scipy.spatial import cKDTree

    ours = Features.from_gray(room.read_image(5, gray=True), VerifyConfig(min_side=0))
    theirs, their_descriptors = colmap_sift(room, 5, tmp_path)
    distance, nearest = cKDTree(theirs).query(ours.points + 0.5)
    same = distance < 0.5
    assert same.sum() >= 50
    offset = np.median(theirs[nearest[same]] - (ours.points[same] + 0.5), axis=0)
    assert np.all(np.abs(offset) < 0.05), offset
    converted = colmap_sift_bytes(ours.descriptors).astype(np.float64)[same]
    reference = their_descriptors[nearest[same]].astype(np.float64)
    assert np.allclose(np.linalg.norm(converted, axis=1), 512, rtol=0.02)  # COLMAP's unit vectors times 512
    cosine = (converted * reference).sum(axis=1) / np.linalg.norm(converted, axis=1) / np.linalg.norm(
        reference, axis=1)
    assert np.median(cosine) > 0.95


def test_written_features_drop_masked_points_and_take_colmap_pixel_centres(room, tmp_path):
    import pycolmap

    from wildbench.core.colmap_model import import_in_name_order

    db_path = tmp_path / "d.db"
    import_in_name_order(db_path, room.root / "images", [image_name(room, 0)], pycolmap.ImageReaderOptions())
    points = np.array([[10.0, 20.0], [200.0, 30.0], [300.0, 200.0]])
    descriptors = np.full((3, 128), 40.0, np.float32)
    keep = np.ones((SIZE[1], SIZE[0]), bool)
    keep[:, :SIZE[0] // 2] = False  # the left half masked
    with pycolmap.Database.open(db_path) as db:
        image_id = db.read_all_images()[0].image_id
        assert write_opencv_features(db, image_id, points, descriptors, keep) == 2
        written = db.read_keypoints(image_id)[:, :2]
        stored = db.read_descriptors(image_id).data
    assert np.allclose(written, points[1:] + 0.5)
    assert stored.dtype == np.uint8 and np.all(stored == round(512 / np.sqrt(128)))
    with pytest.raises(ValueError, match="3 points but 2 descriptors"):
        with pycolmap.Database.open(db_path) as db:
            write_opencv_features(db, image_id, points, descriptors[:2])


def test_reused_keyframe_features_replace_the_extraction_and_still_refine_the_focal(room, tmp_path):
    """Every third frame a keyframe with the loop closer's features: nothing is extracted by COLMAP, each
    keyframe keeps its strongest ``reuse_max_features``, the others are described smaller, and a 5 % focal
    error comes back within 1 %, no frame lost."""
    import pycolmap

    frames = list(range(FRAMES))
    gt = room.groundtruth()
    wrong = room.intrinsics.params[0] * 1.05
    from wildbench.core.sequence import Intrinsics

    intr = Intrinsics(model="PINHOLE", width=SIZE[0], height=SIZE[1],
                      params=(wrong, wrong, *room.intrinsics.params[2:]))
    rec = build_reconstruction(intr, [image_name(room, i) for i in frames], gt.R, gt.t)
    keyframes = frames[::3]
    cfg = RefineConfig(**FAST, reuse_max_features=300)
    result = refine_reconstruction(room, rec, tmp_path / "r", config=cfg, keyframes=keyframes,
                                   reused=loop_features(room, keyframes))
    source = result.details["features"]
    assert source["source"] == "reuse" and source["colmap_extracted"] == 0
    assert source["reused_keyframes"] == len(keyframes) and source["reused_max_features"] == 300
    assert source["others_side"] == round(cfg.others_scale * 4 * max(SIZE))
    assert "others_extraction" not in result.details["frames"]
    assert result.lost == [] and result.registered_after == FRAMES
    true_f = room.intrinsics.params[0]
    assert abs(result.focal_after - true_f) / true_f < 0.01
    with pycolmap.Database.open(tmp_path / "r" / "database.db") as db:
        counts = {im.name: db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()}
    assert max(counts[image_name(room, k)] for k in keyframes) <= 300
    assert all(counts[image_name(room, f)] > 0 for f in frames)


def test_keyframes_without_reused_features_are_extracted_and_colmap_extracts_every_frame(room, tmp_path):
    frames = list(range(12))
    gt = room.groundtruth()
    rec = build_reconstruction(room.intrinsics, [image_name(room, i) for i in frames], gt.R[frames], gt.t[frames])
    keyframes = frames[::3]
    half = loop_features(room, keyframes[:2])
    mixed = refine_reconstruction(room, rec, tmp_path / "mixed", config=RefineConfig(**FAST), keyframes=keyframes,
                                  reused=half)
    assert mixed.details["features"]["source"] == "reuse"
    assert mixed.details["features"]["reused_keyframes"] == 2
    assert mixed.details["features"]["colmap_extracted"] == len(keyframes) - 2
    colmap = refine_reconstruction(room, rec, tmp_path / "colmap", config=RefineConfig(**FAST, features="colmap"),
                                   keyframes=keyframes, reused=half)
    assert colmap.details["features"] == {"source": "colmap", "colmap_extracted": len(frames)}
    none = refine_reconstruction(room, rec, tmp_path / "none", config=RefineConfig(**FAST), keyframes=keyframes)
    assert none.details["features"]["source"] == "colmap"
    for result in (mixed, colmap, none):
        assert result.lost == [] and result.registered_after == len(frames)


def test_an_other_frame_is_described_at_the_side_asked_in_its_own_pixels(room):
    small, _ = other_frame_features(room, 3, side=160, max_features=2048)
    own, _ = other_frame_features(room, 3, side=max(SIZE), max_features=2048)
    finer, _ = other_frame_features(room, 3, side=10_000, max_features=2048)  # not enlarged: SIFT's doubling
    assert 0 < len(small) < len(own) < len(finer)
    assert small[:, 0].max() > 0.75 * SIZE[0] and finer[:, 0].max() < SIZE[0]
    few, descriptors = other_frame_features(room, 3, side=max(SIZE), max_features=20)
    assert len(few) == len(descriptors) <= 20


def test_config_validation():
    with pytest.raises(ValueError, match="features="):
        RefineConfig(features="opencv")
    with pytest.raises(ValueError, match="reuse_max_features"):
        RefineConfig(reuse_max_features=0)
