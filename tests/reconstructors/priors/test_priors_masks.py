"""Mask providers: oracle, file, classical (HOG + sky), learned (tiny random SegFormer), bad input."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from reconstructors.priors import (
    FrameSkippedWarning,
    FrameUnusable,
    PriorFileError,
    make_mask_provider,
    patch_keep_mask,
    sample_patch_centres,
    segment_sky,
)
from reconstructors.priors.masks import boxes_to_keep, detect_people, model_ids_for_classes, parse_classes
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.labels import LABEL_IDS
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter
from tests.helpers.street import PEDESTRIAN, SKY, VEHICLE, make_street_sequence, street_frame
from tests.helpers.synth import synth_or_skip

@pytest.fixture(scope="module")
def street(tmp_path_factory) -> Sequence:
    return make_street_sequence(tmp_path_factory.mktemp("street") / "street")


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


# -- oracle -------------------------------------------------------------------
def test_oracle_keeps_no_dynamic_or_sky_pixel(street):
    provider = make_mask_provider("oracle", street)
    for i in range(len(street)):
        labels = street.read_semantics(i)
        keep = provider.keep_mask(i)
        assert keep.dtype == bool and keep.shape == (street.height, street.width)
        dynamic = np.isin(labels, [PEDESTRIAN, VEHICLE, SKY])
        assert dynamic.any()
        assert not keep[dynamic].any()
        assert keep[~dynamic].all()


@pytest.mark.slow
def test_oracle_masks_every_pedestrian_of_the_synthetic_crowd(request):
    seq = synth_or_skip(request, "crowd")
    provider = make_mask_provider("oracle", seq)
    masked_people = 0
    for i in range(len(seq)):
        labels = seq.read_semantics(i)
        keep = provider.keep_mask(i)
        dynamic = np.isin(labels, [LABEL_IDS[c] for c in ("pedestrian", "rider", "vehicle", "animal", "sky")])
        assert not keep[dynamic].any()
        assert np.array_equal(keep, seq.read_mask(i))  # the world's own keep-masks agree
        masked_people += int((labels == PEDESTRIAN).sum())
    assert masked_people > 0


def test_oracle_classes_are_configurable_and_dilation_grows_the_mask(street):
    only_people = make_mask_provider("oracle", street, classes="person")
    labels = street.read_semantics(0)
    keep = only_people.keep_mask(0)
    assert not keep[labels == PEDESTRIAN].any() and keep[labels == SKY].all()
    dilated = make_mask_provider("oracle", street, classes=["pedestrian"], dilate=3).keep_mask(0)
    assert (~dilated).sum() > (~keep).sum() and not (dilated & ~keep).any()
    assert only_people.describe()["classes"] == ["pedestrian"]
    with pytest.raises(ConfigError, match="unknown mask class"):
        parse_classes("person,dragon")


def test_oracle_needs_semantics(tiny_sequence_dir):
    with pytest.raises(InputError, match="semantics"):
        make_mask_provider("oracle", Sequence.load(tiny_sequence_dir))


# -- file ---------------------------------------------------------------------
def test_file_masks_match_the_written_masks(street, tmp_path):
    provider = make_mask_provider("file", street)
    for i in range(len(street)):
        assert np.array_equal(provider.keep_mask(i), street.read_mask(i))
    # a separate folder in COLMAP's naming (<image name>.png), 0 = drop, any nonzero = keep
    import cv2

    folder = tmp_path / "colmap_masks"
    folder.mkdir()
    for i in range(len(street)):
        mask = np.where(street.read_mask(i), 7, 0).astype(np.uint8)
        cv2.imwrite(str(folder / f"{Path(street.frames[i].image).name}.png"), mask)
    other = make_mask_provider("file", street, folder=folder)
    assert np.array_equal(other.keep_mask(2), street.read_mask(2))


def test_file_masks_bad_input(street, tmp_path):
    import shutil

    import cv2

    copy = tmp_path / "seq"
    shutil.copytree(street.root, copy)
    seq = Sequence.load(copy)
    (copy / "masks" / f"{seq.frames[1].stem}.png").unlink()
    cv2.imwrite(str(copy / "masks" / f"{seq.frames[2].stem}.png"), np.ones((10, 12), np.uint8))
    cv2.imwrite(str(copy / "masks" / f"{seq.frames[3].stem}.png"), np.zeros((seq.height, seq.width), np.uint8))
    provider = make_mask_provider("file", seq)
    with pytest.raises(PriorFileError, match=r"000001\.png.*missing mask file") as missing:
        provider.keep_mask(1)
    assert missing.value.frame == 1 and isinstance(missing.value, InputError)
    with pytest.raises(PriorFileError, match=r"000002\.png.*12x10"):
        provider.keep_mask(2)
    with pytest.raises(FrameUnusable, match="frame 3"):
        provider.keep_mask(3)
    with pytest.warns(FrameSkippedWarning, match="frame 3"):
        assert provider.keep_mask_or_none(3) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert provider.keep_mask_or_none(0) is not None
    with pytest.raises(InputError, match="does not exist"):
        make_mask_provider("file", seq, folder=tmp_path / "nope")
    with pytest.raises(ConfigError, match="not one of"):
        make_mask_provider("magic", seq)
    with pytest.raises(ConfigError, match="unexpected keyword"):
        make_mask_provider("file", seq, colour="red")


def test_min_keep_fraction_skips_nearly_masked_frames(street):
    provider = make_mask_provider("oracle", street, min_keep_fraction=0.99)
    with pytest.warns(FrameSkippedWarning):
        assert provider.keep_mask_or_none(0) is None


# -- classical ----------------------------------------------------------------
def test_sky_segmenter_finds_the_sky(street):
    scores = []
    for i in range(len(street)):
        truth = street.read_semantics(i) == SKY
        scores.append(iou(segment_sky(street.read_image(i)), truth))
    print(f"classical sky IoU on {len(scores)} street frames: mean {np.mean(scores):.3f}, min {np.min(scores):.3f}")
    assert np.min(scores) > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["forward", "crowd"])
def test_sky_segmenter_on_the_synthetic_world(request, preset):
    """Pooled IoU over all frames (the streets show little sky: per-frame IoU of a few pixels is noise)."""
    seq = synth_or_skip(request, preset)
    inter = union = 0
    for i in range(len(seq)):
        truth = seq.read_semantics(i) == SKY
        pred = segment_sky(seq.read_image(i))
        inter += int((truth & pred).sum())
        union += int((truth | pred).sum())
    score = inter / max(union, 1)
    print(f"classical sky IoU on synthetic {preset} ({len(seq)} frames): pooled {score:.3f}")
    assert union > 0 and score > 0.75


def test_sky_segmenter_finds_no_sky_indoors(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    fractions = [segment_sky(seq.read_image(i)).mean() for i in range(0, len(seq), 6)]
    assert max(fractions) < 0.05


def test_classical_provider_masks_sky(street):
    provider = make_mask_provider("classical", street)
    keep = provider.keep_mask(0)
    truth_sky = street.read_semantics(0) == SKY
    assert iou(~keep & truth_sky, truth_sky) > 0.9
    assert provider.describe()["mask"] == "classical"


def test_classical_provider_masks_people_on_real_frames(street, shared_real):
    # real frames of a girl jumping on a bed: the HOG detector must mask her torso
    frames = shared_real / "sam2_bedroom" / "frames"
    import cv2

    bedroom = make_mask_provider("classical", street, sky=False, min_person_height=128)
    for name, (x, y) in (("00050.jpg", (360, 250)), ("00150.jpg", (390, 300))):
        image = cv2.imread(str(frames / name))[:, :, ::-1].copy()
        boxes, weights = detect_people(image, min_height=128)
        assert len(boxes) >= 1
        keep = bedroom._keep(0, image)  # the street's size does not matter for _keep
        assert not keep[y, x], f"{name}: the person at ({x}, {y}) is not masked"
        assert keep.mean() > 0.5


def _pan_sequence(out: Path, shifts: list[int], width: int = 192, height: int = 144) -> Sequence:
    """Frames cut from one wide street picture, frame i starting ``shifts[i]`` pixels right of the first (a pan;
    the image content moves left by that much); a shift of None is an unrelated picture (a cut)."""
    rng = np.random.default_rng(7)
    wide, _ = street_frame(rng, height, width + max(s for s in shifts if s is not None), walker_x=0.5 * width)
    f = 0.8 * width
    intr = Intrinsics.pinhole(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)
    with SequenceWriter(out, name="pan", source="tests", fps=10.0, width=width, height=height,
                        intrinsics=intr) as writer:
        for i, shift in enumerate(shifts):
            rgb = street_frame(rng, height, width, walker_x=0.3 * width)[0] if shift is None else \
                np.ascontiguousarray(wide[:, shift:shift + width])
            writer.add_frame(timestamp=i / 10.0, image=rgb)
    return Sequence.load(out)


def test_classical_people_detected_every_nth_frame_follow_the_image_between(tmp_path, monkeypatch):
    """With detect_every=3 and between=shift a frame between detection frames masks the boxes of both, each
    moved by the image's shift since its detection frame; a detection frame across a cut lends it no boxes."""
    import reconstructors.priors.classical_masks as masks_module

    pan = [0, 6, 12, 18, 24, 30, 36]
    seq = _pan_sequence(tmp_path / "pan", pan + [None])  # 8 frames: detection frames 0, 3, 6 and the last, 7
    person = np.array([[100.0, 30.0, 124.0, 110.0]])  # where the person stands in frame 0

    calls: list[int] = []

    def fake_detect(image, **_):  # finds the person where the pan has moved them (none after the cut)
        i = calls.append(1) or len(calls) - 1
        frame = [0, 3, 6, 7][i] if len(calls) <= 4 else -1
        if frame == 7:
            return np.zeros((0, 4)), np.zeros(0)
        return person - np.array([pan[frame], 0, pan[frame], 0]), np.ones(1)

    monkeypatch.setattr(masks_module, "detect_people", fake_detect)
    masks = make_mask_provider("classical", seq, sky=False, detect_every=3, between="shift")
    assert [masks.detection_frames(i) for i in range(8)] == [(0,), (0, 3), (0, 3), (3,), (3, 6), (3, 6), (6,), (7,)]
    for f in (0, 3, 6, 7):  # detection order fixed for the stand-in detector
        masks.keep_mask(f)
    assert len(calls) == 4
    for i in (1, 2, 4, 5):
        boxes = np.concatenate([masks.moved_boxes(f, i, seq.read_image(i)) for f in masks.detection_frames(i)])
        expected = person - np.array([pan[i], 0, pan[i], 0])
        assert len(boxes) == 2 and np.abs(boxes - expected).max() < 1.5, (i, boxes, expected)
        keep = masks.keep_mask(i)
        x0, y0, x1, y1 = expected[0].astype(int)
        assert not keep[y0 + 2:y1 - 2, x0 + 2:x1 - 2].any()
    assert len(masks.moved_boxes(6, 7, seq.read_image(7))) == 0  # across the cut: nothing to shift by
    assert len(calls) == 4  # each detection frame once
    assert masks.describe()["detect_every"] == 3
    with pytest.raises(ConfigError, match="detect_every"):
        make_mask_provider("classical", seq, detect_every=0)


def test_classical_people_probes_detect_a_frame_next_to_someone_and_skip_the_empty_stretches(tmp_path, monkeypatch):
    """between=detect: every 3rd frame is a probe; a frame between two probes that found nobody is not
    detected and masks nobody, a frame next to a probe that found someone is detected and masks its own boxes."""
    import reconstructors.priors.classical_masks as masks_module

    seq = _pan_sequence(tmp_path / "pan", [0, 2, 4, 6, 8, 10, 12, 14, 16, 18])  # probes 0, 3, 6, 9 (the last)
    person = np.array([[100.0, 30.0, 124.0, 110.0]])
    present = {5, 6, 7}  # the frames the stand-in detector finds the person on
    detected: list[int] = []

    def fake_detect(image, **_):  # tells the frames apart by the pan: frame i starts 2 i pixels right
        frame = next(i for i in range(len(seq)) if np.array_equal(image, seq.read_image(i)))
        detected.append(frame)
        return (person.copy(), np.ones(1)) if frame in present else (np.zeros((0, 4)), np.zeros(0))

    monkeypatch.setattr(masks_module, "detect_people", fake_detect)
    masks = make_mask_provider("classical", seq, sky=False, detect_every=3, between="detect")
    keeps = [masks.keep_mask(i) for i in range(len(seq))]
    assert sorted(detected) == [0, 3, 4, 5, 6, 7, 8, 9]  # 1 and 2 lie between two empty probes
    assert masks.people_frames() == sorted(detected)
    assert [masks.detection_frames(i) for i in range(len(seq))] == \
        [(0,), (), (), (3,), (4,), (5,), (6,), (7,), (8,), (9,)]
    x0, y0, x1, y1 = person[0].astype(int)
    for i, keep in enumerate(keeps):
        assert keep[y0 + 2:y1 - 2, x0 + 2:x1 - 2].any() != (i in present), i
    assert masks.describe()["between"] == "detect"
    with pytest.raises(ConfigError, match="between"):
        make_mask_provider("classical", seq, detect_every=3, between="nearest")


def _silhouettes(people: list[tuple[float, float, float]], height: int = 288, width: int = 512) -> np.ndarray:
    """An RGB frame: a grey ramp with a dark standing figure (head, body, arms, legs) per (centre x, top, height),
    which OpenCV's HOG people detector finds."""
    import cv2

    image = np.ascontiguousarray(np.broadcast_to(np.linspace(120, 220, width).astype(np.uint8)[None, :, None],
                                                 (height, width, 3)))
    for cx, top, tall in people:
        u, c = tall / 8, (30, 30, 40)
        cv2.ellipse(image, (int(cx), int(top + 0.6 * u)), (int(0.45 * u), int(0.6 * u)), 0, 0, 360, c, -1)
        for x0, y0, x1, y1 in [(-0.9, 1.2, 0.9, 4.3), (-1.2, 1.3, -0.9, 4.0), (0.9, 1.3, 1.2, 4.0),
                               (-0.8, 4.3, -0.1, 8.0), (0.1, 4.3, 0.8, 8.0)]:
            cv2.rectangle(image, (int(cx + x0 * u), int(top + y0 * u)), (int(cx + x1 * u), int(top + y1 * u)), c, -1)
    return image


def test_people_near_a_box_are_found_where_they_moved_and_nobody_else(monkeypatch):
    """detect_people_near looks only around the given boxes: a person who moved a little is found as the whole
    frame's detector finds them, a person far from every box is not, no box finds nobody, and regions costing
    more than the whole frame fall back to the whole frame's detection."""
    import reconstructors.priors.classical_masks as masks_module
    from reconstructors.priors.classical_masks import detect_people_near

    before, _ = detect_people(_silhouettes([(100, 60, 150)]), min_height=96)
    assert len(before) == 1
    now = _silhouettes([(112, 64, 150), (400, 40, 200)])  # the first moved 12 px; a second one far away
    whole, _ = detect_people(now, min_height=96)
    assert len(whole) == 2
    near, weights = detect_people_near(now, before, min_height=96)
    assert len(near) == 1 and len(weights) == 1
    box_mask = lambda box: ~boxes_to_keep(box, 288, 512, pad=0.0)
    assert iou(box_mask(near[0]), box_mask(whole[np.argmin(whole[:, 0])])) > 0.8
    assert len(detect_people_near(now, np.zeros((0, 4)), min_height=96)[0]) == 0
    calls = []
    monkeypatch.setattr(masks_module, "detect_people", lambda image, **kw: calls.append(kw) or (whole, np.ones(2)))
    everywhere = np.array([[x, y, x + 48.0, y + 96.0] for x in range(0, 512, 40) for y in (0, 150)])  # small people
    assert np.array_equal(detect_people_near(now, everywhere, min_height=96)[0], whole) and len(calls) == 1


def test_search_regions_join_overlapping_boxes_and_hold_the_detector_window():
    from reconstructors.priors.classical_masks import search_regions

    boxes = np.array([[100.0, 100, 164, 228], [150, 110, 214, 238], [500, 10, 628, 266]])  # two overlap
    regions = search_regions(boxes, 683, 384, margin=0.5, shrink=1.22, scale_step=1.05)
    assert len(regions) == 2
    (x0, y0, x1, y1, f), (_, _, _, _, g) = sorted(regions)
    assert (x0, y0, x1, y1) == (36, 36, 278, 302) and f == 1.0  # 128-pixel people: no shrink
    assert g == pytest.approx(1.05 ** 10)  # 256-pixel people: the largest power of 1.05 below 256 / 128 / 1.22
    tiny = search_regions(np.array([[0.0, 0, 10, 10]]), 683, 384, margin=0.5, shrink=1.22, scale_step=1.05)
    assert tiny[0][2] - tiny[0][0] >= 64 and tiny[0][3] - tiny[0][1] >= 128 and min(tiny[0][:2]) >= 0


def test_classical_people_near_search_around_the_probes_boxes(tmp_path, monkeypatch):
    """between=near: probes are detected on the whole frame, a frame next to a probe that found someone is
    searched around the boxes of both probes around it, a frame between empty probes is not searched."""
    import reconstructors.priors.classical_masks as masks_module

    seq = _pan_sequence(tmp_path / "pan", [0, 2, 4, 6, 8, 10, 12, 14, 16, 18])  # probes 0, 3, 6, 9 (the last)
    person = np.array([[100.0, 30.0, 124.0, 110.0]])
    frame_of = lambda image: next(i for i in range(len(seq)) if np.array_equal(image, seq.read_image(i)))
    whole, near = [], {}

    def fake_detect(image, **_):
        whole.append(frame_of(image))
        return (person.copy(), np.ones(1)) if whole[-1] == 6 else (np.zeros((0, 4)), np.zeros(0))

    def fake_near(image, boxes, **_):
        near[frame_of(image)] = boxes
        return person.copy() + 1, np.ones(1)

    monkeypatch.setattr(masks_module, "detect_people", fake_detect)
    monkeypatch.setattr(masks_module, "detect_people_near", fake_near)
    masks = make_mask_provider("classical", seq, sky=False, detect_every=3, between="near")
    keeps = [masks.keep_mask(i) for i in range(len(seq))]
    assert sorted(whole) == [0, 3, 6, 9] and sorted(near) == [4, 5, 7, 8]
    for frame, boxes in near.items():
        assert np.array_equal(boxes, person)  # the union of both probes' boxes: only probe 6 found someone
    assert [bool((~keep).any()) for keep in keeps] == [False, False, False, False, True, True, True, True, True,
                                                        False]
    assert "around the boxes" in masks.describe()["boxes_between_detections"]


def test_boxes_to_keep_and_patch_sampling():
    keep = boxes_to_keep(np.array([[10, 20, 30, 60]]), 80, 100, pad=0.0)
    assert not keep[20:60, 10:30].any() and keep.sum() == 80 * 100 - 40 * 20
    centres = sample_patch_centres(keep, 200, patch_size=7, seed=3)
    assert len(centres) == 200
    ok = patch_keep_mask(keep, 7)
    xs, ys = centres[:, 0].astype(int), centres[:, 1].astype(int)
    assert ok[ys, xs].all()
    for x, y in zip(xs, ys):  # every pixel of every 7x7 patch is kept and inside
        assert keep[y - 3:y + 4, x - 3:x + 4].all() and 3 <= x < 97 and 3 <= y < 77
    assert np.array_equal(sample_patch_centres(keep, 200, 7, seed=3), centres)
    assert sample_patch_centres(np.zeros((20, 20), bool), 5, 3, seed=0).shape == (0, 2)


# -- learned ------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_segformer(tmp_path_factory) -> Path:
    """A tiny randomly initialised SegFormer saved to a local folder (no download)."""
    import torch

    from tests.helpers.hub_mirror import save_tiny_segformer

    torch.set_num_threads(1)
    return save_tiny_segformer(tmp_path_factory.mktemp("segformer") / "tiny-segformer", keep_all=False)


def test_learned_masks_follow_the_model(street, tiny_segformer):
    import torch

    torch.set_num_threads(1)
    provider = make_mask_provider("learned", street, model=tiny_segformer, input_size=128)
    assert provider.id2class == {1: "sky", 2: "pedestrian", 3: "vehicle"}
    image = street.read_image(0)
    labels = provider.predict_labels(image)
    assert labels.shape == image.shape[:2] and set(np.unique(labels)) <= set(range(5))
    keep = provider.keep_mask(0, image)
    assert np.array_equal(keep, ~np.isin(labels, [1, 2, 3]))
    assert np.array_equal(provider.keep_mask(0), keep)  # reads the frame itself, deterministic
    # an explicit mapping: only model class 4 ("building") masked
    only = make_mask_provider("learned", street, model=tiny_segformer, input_size=128,
                              classes="pedestrian", id2class={4: "person"})
    assert only.id2class == {4: "pedestrian"}
    assert np.array_equal(only.keep_mask(0, image), labels != 4)
    assert json.dumps(only.describe())


def test_learned_masks_with_saved_processor_and_bad_folders(street, tiny_segformer, tmp_path):
    import shutil

    from transformers import SegformerImageProcessor

    folder = tmp_path / "with-processor"
    shutil.copytree(tiny_segformer, folder)
    SegformerImageProcessor(size={"height": 64, "width": 64}).save_pretrained(folder)
    provider = make_mask_provider("learned", street, model=folder)
    assert provider.processor is not None
    assert provider.keep_mask(1).shape == (street.height, street.width)
    with pytest.raises(InputError, match="no config.json"):
        make_mask_provider("learned", street, model=tmp_path / "empty")
    with pytest.raises(ConfigError, match="no class"):
        make_mask_provider("learned", street, model=tiny_segformer, classes="animal")


def test_model_label_synonyms():
    ids = model_ids_for_classes({0: "Person", 1: "sky", 2: "truck", 3: "tree", 4: "dog"}, parse_classes(None))
    assert ids == {0: "pedestrian", 1: "sky", 2: "vehicle", 4: "animal"}


def test_learned_masks_with_a_mask2former_model(street, tmp_path):
    """Mask2Former's class and mask queries give the same labels as transformers' own post-processing."""
    import torch
    from transformers import (Mask2FormerConfig, Mask2FormerForUniversalSegmentation, Mask2FormerImageProcessor,
                              SwinConfig)

    from reconstructors.priors.masks import preprocess

    torch.set_num_threads(1)
    torch.manual_seed(0)
    labels = {0: "road", 1: "sky", 2: "person", 3: "car", 4: "building"}
    backbone = SwinConfig(embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4, image_size=64,
                          out_features=["stage1", "stage2", "stage3", "stage4"])
    config = Mask2FormerConfig(backbone_config=backbone, hidden_dim=16, num_queries=8, encoder_layers=1,
                               decoder_layers=2, encoder_feedforward_dim=32, dim_feedforward=32, mask_feature_size=16,
                               num_attention_heads=2, num_labels=5, id2label=labels,
                               label2id={v: k for k, v in labels.items()})
    folder = tmp_path / "tiny-mask2former"
    Mask2FormerForUniversalSegmentation(config).save_pretrained(folder)
    provider = make_mask_provider("learned", street, model=folder, input_size=96)
    assert type(provider.model).__name__ == "Mask2FormerForUniversalSegmentation"
    image = street.read_image(0)
    ours = provider.predict_labels(image)
    with torch.inference_mode():
        outputs = provider.model(pixel_values=preprocess(image, None, 96, 32))
    theirs = Mask2FormerImageProcessor().post_process_semantic_segmentation(
        outputs, target_sizes=[image.shape[:2]])[0].numpy()
    assert ours.shape == theirs.shape
    assert (ours == theirs).mean() > 0.9
    present, counts = np.unique(ours, return_counts=True)
    rare = int(present[np.argmin(counts)])  # mask one class the random model predicts
    only = make_mask_provider("learned", street, model=folder, input_size=96, classes="pedestrian",
                              id2class={rare: "person"})
    if len(present) > 1:
        assert np.array_equal(only.keep_mask(0, image), ours != rare)
    else:  # the random model predicts one class everywhere: the frame is wholly masked
        with pytest.raises(FrameUnusable):
            only.keep_mask(0, image)


def test_mask_cache_computes_each_frame_once(tmp_path):
    from reconstructors.priors.masks import MaskCache

    calls = []
    keep = np.zeros((6, 8), bool)
    keep[2:, 3:] = True

    def compute(index):
        calls.append(index)
        return None if index == 1 else keep

    cache = MaskCache(compute, tmp_path / "cache")
    for _ in range(2):
        assert np.array_equal(cache(0), keep) and cache(1) is None
    assert calls == [0, 1]
    # a provider's contract for whoever asks for a mask that must exist (the self-calibration)
    assert np.array_equal(cache.keep_mask(0), keep)
    with pytest.raises(FrameUnusable):
        cache.keep_mask(1)
    assert calls == [0, 1]
