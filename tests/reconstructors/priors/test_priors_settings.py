"""The prior switches (mask=, depth=, depth_noise=, depth_scale_error=, calib=), their defaults (what a real
video would have) and the input condition each run is labelled with."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from reconstructors.priors import ORACLE_LEARNED_LIKE, is_synthetic, resolve_priors
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.sequence import Sequence
from tests.helpers.priors import DemoConfig, as_real_import


def test_config_keys_parse_from_set_strings():
    config = DemoConfig.from_overrides({"mask": "off", "depth": "oracle", "depth_noise": "0.2",
                                        "depth_scale_error": "-0.1", "calib": "sequence", "window": "4"})
    assert (config.mask, config.depth, config.depth_noise, config.depth_scale_error, config.calib) == \
        ("off", "oracle", 0.2, -0.1, "sequence")
    assert DemoConfig.from_overrides({}).depth_noise is None
    assert "depth_noise" in DemoConfig.field_help()
    with pytest.raises(ConfigError, match="mask"):
        DemoConfig.from_overrides({"mask": "magic"})
    with pytest.raises(ConfigError, match="calib"):
        DemoConfig.from_overrides({"calib": "guess"})



def test_the_models_also_take_their_dotted_keys():
    config = DemoConfig.from_overrides({"depth.model": "org/depth", "mask.model": "/models/seg"})
    assert (config.depth_model, config.mask_model) == ("org/depth", "/models/seg")
    with pytest.raises(ConfigError, match="depth_model and depth.model set the same key"):
        DemoConfig.from_overrides({"depth_model": "org/a", "depth.model": "org/b"})


def test_synthetic_defaults_are_what_a_real_video_has(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    assert is_synthetic(seq) and seq.has("depth")
    priors = resolve_priors(seq, DemoConfig(), seed=3)
    assert priors.mask.name == "classical" and priors.depth is None
    assert priors.record["input"] == "monocular" and priors.record["depth"] == {"depth": "off"}
    assert priors.record["requested"] == {"mask": "auto", "depth": "auto"}
    keep = priors.mask.keep_mask(5)  # classical masks run on rendered frames
    assert keep.shape == (seq.height, seq.width) and keep.dtype == bool
    assert json.dumps(priors.record)


def test_mask_detect_every_reaches_the_classical_provider_and_its_record(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    priors = resolve_priors(seq, DemoConfig.from_overrides({"mask_detect_every": "3"}))
    assert priors.mask.detect_every == 3 and priors.record["mask"]["detect_every"] == 3
    with pytest.raises(ConfigError, match="detect_every"):
        resolve_priors(seq, DemoConfig.from_overrides({"mask_detect_every": "0"}))


def test_mask_min_height_reaches_the_classical_provider_and_its_record(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    assert resolve_priors(seq, DemoConfig(mask="classical")).mask.min_person_height == 64
    priors = resolve_priors(seq, DemoConfig.from_overrides({"mask": "classical", "mask_min_height": "96"}))
    assert priors.mask.min_person_height == 96 and priors.record["mask"]["min_person_height"] == 96


def test_mask_min_height_share_sets_the_smallest_person_by_the_frame_height(tiny_sequence_dir):
    """The smallest person is the larger of the pixel limit and the share of the frame height."""
    seq = Sequence.load(tiny_sequence_dir)
    share = 0.9 * 64 / seq.height  # below the pixel limit on this small sequence: 64 px
    low = resolve_priors(seq, DemoConfig.from_overrides({"mask": "classical", "mask_min_height_share": str(share)}))
    assert low.mask.min_person_height == 64 and low.record["mask"]["min_person_share"] == pytest.approx(share)
    share = 0.9
    tall = resolve_priors(seq, DemoConfig.from_overrides({"mask": "classical", "mask_min_height_share": "0.9"}))
    assert tall.mask.min_person_height == round(share * seq.height) > 64
    off = resolve_priors(seq, DemoConfig.from_overrides({"mask": "classical", "mask_min_height_share": "0"}))
    assert off.mask.min_person_height == 64


def test_oracle_depth_is_explicit_and_labelled_simulated(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    priors = resolve_priors(seq, DemoConfig(depth="oracle"), seed=3)
    assert priors.depth.name == "oracle" and priors.record["input"] == "simulated-depth"
    levels = {k: priors.depth.describe()[k] for k in ORACLE_LEARNED_LIKE}
    assert levels == ORACLE_LEARNED_LIKE and priors.depth.seed == 3
    exact = resolve_priors(seq, DemoConfig(depth="oracle", depth_noise=0.0, depth_scale_error=0.0,
                                           depth_scale_jitter=0.0, depth_holes=0.0))
    assert (exact.depth.depth(5) == seq.read_depth(5)).all()
    off = resolve_priors(seq, DemoConfig(depth="off", mask="off"))
    assert off.depth is None and off.record["depth"] == {"depth": "off"} and off.mask.name == "off"
    assert off.record["input"] == "monocular"
    with pytest.raises(InputError, match="semantics"):  # the tiny room has no labels to take oracle masks from
        resolve_priors(seq, DemoConfig(mask="oracle"))


def test_real_defaults_are_classical_masks_and_no_depth(tiny_copy):
    seq = as_real_import(tiny_copy)
    assert not is_synthetic(seq)
    priors = resolve_priors(seq, DemoConfig())
    assert priors.mask.name == "classical" and priors.depth is None and priors.record["input"] == "monocular"
    assert priors.record["requested"] == {"mask": "auto", "depth": "auto"}
    with pytest.raises(ConfigError, match="mask_model"):
        resolve_priors(seq, DemoConfig(mask="learned"))
    with pytest.raises(ConfigError, match="depth_model"):
        resolve_priors(seq, DemoConfig(depth="learned"))


def test_sensor_depth_folder_is_used_only_when_asked_and_labelled_rgbd(tiny_copy):
    """A real import with a sensor ``depth/`` (as 7-Scenes and TUM imports write): ``auto`` ignores it,
    ``depth=file`` reads it and the run is labelled RGB-D."""
    shutil.rmtree(tiny_copy / "depth")
    seq = as_real_import(tiny_copy, depth=False)
    with pytest.raises(InputError, match="depth/"):
        resolve_priors(seq, DemoConfig(depth="file"))
    (tiny_copy / "depth").mkdir()
    sensor = {}
    for i, frame in enumerate(seq.frames):
        d = np.full((seq.height, seq.width), 1.5 + 0.01 * i, np.float32)
        d[:, :4] = np.nan  # no reading at the border, as a sensor has
        np.save(tiny_copy / "depth" / f"{frame.stem}.npy", d)
        sensor[i] = d
    seq = as_real_import(tiny_copy, depth=True)
    assert seq.has("depth") and not is_synthetic(seq)
    auto = resolve_priors(seq, DemoConfig())
    assert auto.depth is None and auto.record["input"] == "monocular" and auto.record["depth"] == {"depth": "off"}
    used = resolve_priors(seq, DemoConfig(depth="file"))
    assert used.depth.name == "file" and used.record["input"] == "rgbd"
    assert used.record["depth"]["depth"] == "file" and used.record["requested"]["depth"] == "file"
    np.testing.assert_array_equal(used.depth.depth(3), sensor[3])
    assert json.dumps(used.record)


@pytest.mark.slow
def test_synthetic_world_defaults_use_classical_masks(request):
    from tests.helpers.synth import synth_or_skip

    seq = synth_or_skip(request, "crowd")
    assert seq.has("semantics") and seq.has("depth")
    priors = resolve_priors(seq, DemoConfig())
    assert priors.mask.name == "classical" and priors.depth is None and priors.record["input"] == "monocular"
    for i in (0, len(seq) // 2, len(seq) - 1):  # the classical masks work on rendered frames
        keep = priors.mask.keep_mask(i)
        assert keep.shape == (seq.height, seq.width) and keep.mean() > 0.05
    simulated = resolve_priors(seq, DemoConfig(mask="oracle", depth="oracle", mask_classes="person", mask_dilate=2))
    assert simulated.mask.name == "oracle" and simulated.mask.classes == ("pedestrian",)
    assert simulated.mask.dilate == 2
    assert simulated.depth.name == "oracle" and simulated.record["input"] == "simulated-depth"
