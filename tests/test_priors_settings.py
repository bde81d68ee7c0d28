"""The prior switches (mask=, depth=, depth_noise=, depth_scale_error=, calib=) and their defaults."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from reconstructors.base import ReconstructorConfig
from reconstructors.priors import ORACLE_LEARNED_LIKE, PriorSettings, is_synthetic, resolve_priors
from wildbench.errors import ConfigError
from wildbench.sequence import Sequence


@dataclass(kw_only=True)
class DemoConfig(ReconstructorConfig, PriorSettings):
    """A reconstructor config that mixes the prior switches in."""

    window: int = 10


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


def test_synthetic_defaults_are_corrupted_oracle_depth(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir)
    assert is_synthetic(seq)
    priors = resolve_priors(seq, DemoConfig(), seed=3)
    assert priors.mask.name == "off"  # the tiny room has no semantics/
    assert priors.depth.name == "oracle"
    levels = {k: priors.depth.describe()[k] for k in ORACLE_LEARNED_LIKE}
    assert levels == ORACLE_LEARNED_LIKE and priors.depth.seed == 3
    exact = resolve_priors(seq, DemoConfig(depth_noise=0.0, depth_scale_error=0.0, depth_scale_jitter=0.0,
                                           depth_holes=0.0))
    assert (exact.depth.depth(5) == seq.read_depth(5)).all()
    off = resolve_priors(seq, DemoConfig(depth="off", mask="off"))
    assert off.depth is None and off.record["depth"] == {"depth": "off"}
    assert json.dumps(priors.record)


def test_real_defaults_are_classical_masks_and_file_depth(tiny_copy):
    data = json.loads((tiny_copy / "sequence.json").read_text())
    data["extra"] = {}
    (tiny_copy / "sequence.json").write_text(json.dumps(data))
    seq = Sequence.load(tiny_copy)
    assert not is_synthetic(seq)
    priors = resolve_priors(seq, DemoConfig())
    assert priors.mask.name == "classical" and priors.depth.name == "file"
    assert priors.record["requested"] == {"mask": "auto", "depth": "auto"}
    with pytest.raises(ConfigError, match="mask_model"):
        resolve_priors(seq, DemoConfig(mask="learned"))
    with pytest.raises(ConfigError, match="depth_model"):
        resolve_priors(seq, DemoConfig(depth="learned"))


@pytest.mark.slow
def test_synthetic_world_defaults_use_oracle_masks(request):
    from tests.test_priors_masks import synth_or_skip

    seq = synth_or_skip(request, "crowd")
    priors = resolve_priors(seq, DemoConfig(mask_classes="person", mask_dilate=2))
    assert priors.mask.name == "oracle" and priors.mask.classes == ("pedestrian",) and priors.mask.dilate == 2
    assert priors.depth.name == "oracle"
