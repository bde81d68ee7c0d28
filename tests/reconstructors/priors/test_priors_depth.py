"""Depth providers (oracle corruption, file incl. real 7-Scenes sensor depth, learned tiny Depth Anything),
outlier clipping, bad input, and the per-frame scale alignment."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from reconstructors.priors import (
    ORACLE_LEARNED_LIKE,
    FrameSkippedWarning,
    FrameUnusable,
    PriorFileError,
    align_scale_median,
    align_scale_pairs,
    make_depth_provider,
    prior_inverse_depths,
    sample_depth,
)
from reconstructors.priors.depth import clip_outliers, smooth_field
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter


@pytest.fixture(scope="module")
def tiny(tiny_sequence_dir) -> Sequence:
    return Sequence.load(tiny_sequence_dir)


def _log_ratio(d: np.ndarray, gt: np.ndarray) -> np.ndarray:
    ok = np.isfinite(d) & np.isfinite(gt) & (gt > 0)
    return np.log(d[ok] / gt[ok])


# -- oracle -------------------------------------------------------------------
def test_oracle_without_corruption_is_the_ground_truth(tiny):
    provider = make_depth_provider("oracle", tiny)
    for i in (0, 11, 23):
        d = provider.depth(i)
        assert d.dtype == np.float32 and d.shape == (tiny.height, tiny.width)
        assert np.array_equal(d, tiny.read_depth(i))
    assert make_depth_provider("off", tiny) is None


def test_oracle_global_scale_and_jitter(tiny):
    scaled = make_depth_provider("oracle", tiny, scale_error=0.25)
    for i in (0, 5):
        np.testing.assert_allclose(_log_ratio(scaled.depth(i), tiny.read_depth(i)), np.log(1.25), atol=1e-6)
    jitter = make_depth_provider("oracle", tiny, scale_jitter=0.1, seed=4)
    logs = np.array([np.median(_log_ratio(jitter.depth(i), tiny.read_depth(i))) for i in range(len(tiny))])
    assert np.ptp(_log_ratio(jitter.depth(3), tiny.read_depth(3))) < 1e-5  # one factor per frame
    assert 0.05 < logs.std() < 0.2 and abs(logs.mean()) < 0.08


def test_oracle_smooth_noise_level_and_holes(tiny):
    noisy = make_depth_provider("oracle", tiny, noise=0.1, holes=0.1, seed=1)
    stds, holes = [], []
    for i in (0, 8, 16):
        d, gt = noisy.depth(i), tiny.read_depth(i)
        lr = np.log(d / gt)  # NaN in holes
        stds.append(np.nanstd(lr))
        holes.append(np.isnan(d).mean())
        # smooth: neighbouring pixels' errors differ far less than the error itself
        dx = np.abs(np.diff(lr, axis=1))
        assert np.nanmean(dx) < 0.1 * stds[-1]
    assert np.allclose(stds, 0.1, atol=0.01), stds
    assert np.allclose(holes, 0.1, atol=0.01), holes


def test_oracle_is_seeded_and_order_independent(tiny):
    a = make_depth_provider("oracle", tiny, **ORACLE_LEARNED_LIKE, seed=7)
    b = make_depth_provider("oracle", tiny, **ORACLE_LEARNED_LIKE, seed=7)
    c = make_depth_provider("oracle", tiny, **ORACLE_LEARNED_LIKE, seed=8)
    later = b.depth(9)
    first = a.depth(9)
    np.testing.assert_array_equal(first, later)
    assert not np.array_equal(np.nan_to_num(first), np.nan_to_num(c.depth(9)))
    desc = a.describe()
    assert desc["noise"] == 0.10 and desc["seed"] == 7 and json.dumps(desc)
    with pytest.raises(ConfigError, match="scale_error"):
        make_depth_provider("oracle", tiny, scale_error=-1.0)
    with pytest.raises(ConfigError, match="holes"):
        make_depth_provider("oracle", tiny, holes=1.0)


def test_smooth_field_is_unit_and_seeded():
    f = smooth_field(np.random.default_rng(0), 60, 80, 6)
    assert abs(f.mean()) < 1e-5 and abs(f.std() - 1) < 1e-4
    assert np.array_equal(f, smooth_field(np.random.default_rng(0), 60, 80, 6))


def test_outliers_above_ten_times_the_median_are_dropped():
    d = np.ones((10, 10), np.float32)
    d[0, 0], d[0, 1], d[0, 2], d[0, 3], d[0, 4] = 9.9, 10.5, np.inf, -1.0, 0.0
    out = clip_outliers(d, 10.0)
    assert out[0, 0] == np.float32(9.9) and np.isnan(out[0, 1:5]).all() and np.isfinite(out[1:]).all()
    assert np.isfinite(clip_outliers(d, 0.0)[0, 1])  # 0 = keep all


# -- bad input ----------------------------------------------------------------
def test_depth_bad_input(tiny_copy):
    seq = Sequence.load(tiny_copy)
    stems = [f.stem for f in seq.frames]
    (tiny_copy / "depth" / f"{stems[1]}.npy").unlink()
    np.save(tiny_copy / "depth" / f"{stems[2]}.npy", np.ones((5, 5), np.float32))
    np.save(tiny_copy / "depth" / f"{stems[3]}.npy", np.full((seq.height, seq.width), np.nan, np.float32))
    spike = seq.read_depth(4).copy()
    spike[0, 0] = 100 * np.nanmedian(spike)
    np.save(tiny_copy / "depth" / f"{stems[4]}.npy", spike)
    for name in ("file", "oracle"):
        provider = make_depth_provider(name, seq)
        with pytest.raises(PriorFileError, match=rf"{stems[1]}\.npy.*missing depth file") as exc:
            provider.depth(1)
        assert exc.value.frame == 1 and isinstance(exc.value, InputError)
        with pytest.raises(PriorFileError, match=rf"{stems[2]}\.npy.*\(5, 5\)"):
            provider.depth(2)
        with pytest.raises(FrameUnusable, match="frame 3"):
            provider.depth(3)
        with pytest.warns(FrameSkippedWarning, match="frame 3"):
            assert provider.depth_or_none(3) is None
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert np.isnan(provider.depth_or_none(4)[0, 0])
    with pytest.raises(ConfigError, match="not one of"):
        make_depth_provider("lidar", seq)
    shutil.rmtree(tiny_copy / "depth")
    data = json.loads((tiny_copy / "sequence.json").read_text())
    data["ground_truth"].pop("depth", None)
    (tiny_copy / "sequence.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match="depth"):
        make_depth_provider("oracle", Sequence.load(tiny_copy))
    with pytest.raises(InputError, match="no depth/ folder"):
        make_depth_provider("file", Sequence.load(tiny_copy))


# -- file: real 7-Scenes sensor depth -------------------------------------------
SEVEN = "7scenes_redkitchen_0000_0299"


@pytest.fixture(scope="module")
def seven_scenes(shared_real, tmp_path_factory) -> Sequence:
    """Five 7-Scenes frames as a sequence folder, depth/ converted from the 16-bit mm PNGs."""
    import cv2

    src = shared_real / SEVEN
    out = tmp_path_factory.mktemp("7scenes") / "seq"
    intr = Intrinsics.pinhole(fx=585.0, fy=585.0, cx=320.0, cy=240.0, width=640, height=480)
    with SequenceWriter(out, name="7scenes-slice", source="tests", fps=30.0, width=640, height=480,
                        intrinsics=intr) as writer:
        for k, i in enumerate(range(0, 50, 10)):
            raw = cv2.imread(str(src / "depth" / f"frame-{i:06d}.depth.png"), cv2.IMREAD_UNCHANGED)
            depth = np.where((raw == 0) | (raw == 65535), np.nan, raw / 1000.0).astype(np.float32)
            writer.add_frame(timestamp=k / 3.0, image_file=src / "rgb" / f"frame-{i:06d}.color.jpg", depth=depth)
    return Sequence.load(out)


def test_file_depth_reads_real_sensor_depth(seven_scenes, shared_real):
    provider = make_depth_provider("file", seven_scenes)
    raw_folder = make_depth_provider("file", seven_scenes, folder=shared_real / SEVEN / "depth",
                                     pattern="frame-{index:06d}.depth.png")
    d0 = provider.depth(0)
    valid = np.isfinite(d0)
    assert 0.5 < valid.mean() <= 1.0
    med = float(np.nanmedian(d0))
    assert 0.5 < med < 5.0  # a kitchen, in metres
    assert np.nanmax(d0) <= 10 * med
    # the raw PNG folder (frame index in the name; frames 0 and 10 of the clip are sequence frames 0 and 1)
    np.testing.assert_allclose(raw_folder.depth(0), d0, rtol=1e-6, equal_nan=True)
    assert raw_folder.path(1).name == "frame-000001.depth.png"


# -- learned: tiny random Depth Anything ---------------------------------------
def _save_tiny_depth_anything(folder: Path, depth_type: str) -> Path:
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

    torch.set_num_threads(1)
    torch.manual_seed(0)
    backbone = Dinov2Config(hidden_size=16, num_hidden_layers=4, num_attention_heads=2, intermediate_size=32,
                            patch_size=14, image_size=70, out_indices=[1, 2, 3, 4], reshape_hidden_states=False)
    config = DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=16, neck_hidden_sizes=[8, 16, 32, 64],
                                 fusion_hidden_size=16, head_hidden_size=8, patch_size=14,
                                 depth_estimation_type=depth_type, max_depth=20)
    model = DepthAnythingForDepthEstimation(config)
    with torch.no_grad():  # a positive output everywhere, so the test sees valid depth
        model.head.conv3.bias.fill_(1.0)
    model.save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def tiny_depth_models(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("depth-anything")
    return {kind: _save_tiny_depth_anything(root / kind, kind) for kind in ("relative", "metric")}


def test_learned_relative_depth_is_normalised(tiny, tiny_depth_models):
    import torch

    torch.set_num_threads(1)
    provider = make_depth_provider("learned", tiny, model=tiny_depth_models["relative"], input_size=70)
    assert provider.kind == "relative"
    d = provider.depth(0)
    assert d.dtype == np.float32 and d.shape == (tiny.height, tiny.width)
    assert np.isfinite(d).mean() > 0.5 and np.nanmin(d) > 0
    assert abs(float(np.nanmedian(d)) - 1.0) < 1e-3
    raw = provider.predict(tiny.read_image(0))
    ok = np.isfinite(d)
    np.testing.assert_allclose(d[ok] * raw[ok], np.median(d[ok] * raw[ok]), rtol=1e-4)  # d ~ 1 / disparity
    np.testing.assert_array_equal(provider.depth(0), d)


def test_learned_metric_depth_and_focal_rescale(tiny, tiny_depth_models):
    import torch

    torch.set_num_threads(1)
    metric = make_depth_provider("learned", tiny, model=tiny_depth_models["metric"], input_size=70, outlier_factor=0)
    assert metric.kind == "metric"
    image = tiny.read_image(2)
    np.testing.assert_allclose(metric.depth(2, image=image), metric.predict(image), rtol=1e-6)
    camera = tiny.intrinsics
    rescaled = make_depth_provider("learned", tiny, model=tiny_depth_models["metric"], input_size=70,
                                   outlier_factor=0, reference_focal=camera.focal / 2)
    np.testing.assert_allclose(rescaled.depth(2, camera, image), 2 * metric.depth(2, image=image), rtol=1e-5)
    with pytest.raises(InputError, match="no config.json"):
        make_depth_provider("learned", tiny, model=tiny_depth_models["metric"].parent / "missing")


# -- scale alignment ------------------------------------------------------------
def test_scale_alignment_recovers_the_reconstruction_scale(tiny):
    rng = np.random.default_rng(0)
    s = 0.37  # reconstruction units per metre
    prior = make_depth_provider("oracle", tiny, scale_error=0.25).depth(10)  # the prior is 25% too far
    # patches of the three previous keyframes: reconstruction inverse depths at random pixels
    inv = []
    for k in (7, 8, 9):
        gt = tiny.read_depth(k)
        xy = rng.uniform([0, 0], [tiny.width, tiny.height], size=(96, 2))
        inv.append(1.0 / (s * sample_depth(gt, xy)))
    inv = np.concatenate(inv)
    result = align_scale_median(prior, inv)
    assert result.ok and result.n_reconstruction == 288
    assert abs(result.alpha / (s / 1.25) - 1) < 0.1, result.alpha
    # paired form: exact on noise-free data
    xy = rng.uniform([0, 0], [tiny.width, tiny.height], size=(50, 2))
    paired = align_scale_pairs(sample_depth(prior, xy), 1.0 / (s * sample_depth(tiny.read_depth(10), xy)))
    assert abs(paired.alpha - s / 1.25) < 1e-6
    # the paper's formula taken literally (median(D) / median(P[d])) is far off
    assert abs(np.nanmedian(prior) / np.median(inv) / (s / 1.25) - 1) > 1.0


def test_scale_alignment_rejects_too_few_samples():
    D = np.full((10, 10), np.nan)
    D[0, :3] = 2.0
    r = align_scale_median(D, np.ones(20))
    assert not r.ok and r.alpha is None and "3 prior pixels" in r.reason
    r = align_scale_median(np.ones((10, 10)), np.array([1.0, -1.0, np.nan, 0.0]))
    assert not r.ok and r.n_reconstruction == 1
    keep = np.zeros((10, 10), bool)
    assert not align_scale_median(np.ones((10, 10)), np.ones(20), keep=keep).ok
    with pytest.raises(ValueError):
        align_scale_pairs(np.ones(3), np.ones(4))


def test_sample_depth_uses_colmap_pixel_convention():
    D = np.arange(1, 13, dtype=np.float32).reshape(3, 4)
    D[1, 1] = np.nan
    out = sample_depth(D, np.array([[0.5, 0.5], [3.99, 2.99], [1.2, 1.7], [4.0, 0.0], [-0.1, 1.0], [0.0, 2.0]]))
    assert out[0] == 1 and out[1] == 12 and np.isnan(out[2]) and np.isnan(out[3]) and np.isnan(out[4])
    assert out[5] == 9
    # OpenCV convention: integer coordinates are pixel centres
    cv = sample_depth(D, np.array([[0.0, 0.0], [0.49, 0.0], [0.51, 0.0], [-0.51, 0.0], [3.0, 2.0]]), pixel_centre=0.0)
    assert cv[0] == 1 and cv[1] == 1 and cv[2] == 2 and np.isnan(cv[3]) and cv[4] == 12


def test_prior_inverse_depths_initialise_new_patches():
    D = np.full((4, 5), 2.0, np.float32)
    D[1, 1] = np.nan
    inv, has = prior_inverse_depths(D, np.array([[0.5, 0.5], [1.5, 1.5], [9.0, 9.0]]), alpha=0.5, fallback=0.3)
    np.testing.assert_allclose(inv, [1.0, 0.3, 0.3])
    assert has.tolist() == [True, False, False]
    with pytest.raises(ValueError, match="alpha"):
        prior_inverse_depths(D, np.zeros((1, 2)), alpha=float("nan"), fallback=1.0)
