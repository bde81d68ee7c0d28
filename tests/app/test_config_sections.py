"""Nested config sections: dotted ``--set`` keys, TOML tables, keys a parent sets itself, ``run --describe``."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from reconstructors.wildslam.config import WildSlamConfig
from tests.conftest import run_cli
from wildbench.core.config import config_values, describe_keys, from_overrides, section
from wildbench.core.errors import ConfigError


@dataclass(kw_only=True)
class Inner:
    tries: int = field(default=3, metadata={"help": "how often"})

    def __post_init__(self) -> None:
        if self.tries < 1:
            raise ValueError("tries must be >= 1")


@dataclass(kw_only=True)
class Middle:
    mode: str = field(default="a", metadata={"help": "set by the parent"})
    width: float = field(default=1.0, metadata={"help": "how wide"})
    inner: Inner = field(default_factory=Inner, metadata={"help": "deeper"})


@dataclass(kw_only=True)
class Outer:
    step: str = field(default="a", metadata={"help": "the step, a plain key sharing its name with a section"})
    step_options: Middle = field(default_factory=Middle, metadata=section("step", "the step's settings",
                                                                          set_by={"mode": "step"}))


def test_dotted_keys_reach_nested_sections_and_plain_keys_stay_plain():
    cfg = from_overrides(Outer, {"step": "b", "step.width": "2.5", "step.inner.tries": "7"}, what="Outer")
    assert cfg.step == "b" and cfg.step_options.width == 2.5 and cfg.step_options.inner.tries == 7
    assert cfg.step_options.mode == "a"
    toml_tables = from_overrides(Outer, {"step.inner": {"tries": 4}}, what="Outer")
    assert toml_tables.step_options.inner.tries == 4
    assert config_values(cfg) == {"step": "b", "step.width": 2.5, "step.inner.tries": 7}
    assert [k for k, _, _ in describe_keys(Outer)] == ["step", "step.width", "step.inner.tries"]


@pytest.mark.parametrize("overrides, message", [
    ({"step.mode": "b"}, "step.mode: set by step"),
    ({"step.nope": "1"}, r"unknown config key\(s\) step.nope"),
    ({"step.inner.tries": "x"}, "step.inner.tries: 'x' is not an integer"),
    ({"step.inner.tries": "0"}, "section step.inner: tries must be >= 1"),
    ({"nope.x": "1"}, r"unknown config key\(s\) nope.x .*known: step, step.\*"),
])
def test_bad_nested_keys_name_the_dotted_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        from_overrides(Outer, overrides, what="Outer")


def test_wildslam_sections_are_its_calibration_refinement_and_loop_verification():
    cfg = WildSlamConfig.from_overrides({"calib.mappers": "glomap", "refine.overlap": "10",
                                         "loop.verify.min_inliers": "30", "refine": "ba"})
    assert cfg.calib_options.mappers == ("glomap",) and cfg.refine_options.overlap == 10
    assert cfg.loop_verify.min_inliers == 30 and cfg.refine == "ba"
    keys = {k: h for k, _, h in describe_keys(WildSlamConfig)}
    assert {"calib.n_init", "refine.overlap", "loop.verify.min_inliers"} <= set(keys)
    assert "refine.mode" not in keys and "refine.use_masks" not in keys  # wildslam sets them itself
    assert all(keys.values()), [k for k, h in keys.items() if not h]
    with pytest.raises(ConfigError, match="calib.mappers|unknown mapper"):
        WildSlamConfig.from_overrides({"calib.mappers": "sfm"})
    assert WildSlamConfig().to_dict()["refine_options"]["overlap"] == 20  # result.json records the sections


def test_run_describe_lists_keys_with_the_set_values_and_exits_before_any_work():
    out = run_cli("run", "wildslam", "--describe", "--set", "refine.overlap=10")
    assert out.returncode == 0, out.stderr
    assert "refine.overlap = 10  (default 20)" in out.stdout and "loop.verify.min_inliers = 25" in out.stdout
    bad = run_cli("run", "wildslam", "--describe", "--set", "loop.verify.nope=1")
    assert bad.returncode == 2 and "loop.verify.nope" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    missing = run_cli("run", "wildslam")
    assert missing.returncode == 2 and "--describe" in missing.stderr


@pytest.mark.parametrize("setting, message", [
    ("mask=learned", "mask=learned needs mask_model"), ("depth=learned", "depth=learned needs depth_model"),
    ("estimator=nope", "unknown correspondence estimator 'nope'; known: klt"),
    ("mask_detect_every=0", "mask_detect_every=0 must be >= 1"),
    ("mask_min_height=8", "mask_min_height=8 must be >= 16"),
    ("mask_min_height_share=1.5", "mask_min_height_share=1.5 must be in [0, 1)"),
])
def test_settings_that_cannot_work_exit_2_before_any_work(tiny_sequence_dir, tmp_path, setting, message):
    out = run_cli("run", "wildslam", str(tiny_sequence_dir), "--out", str(tmp_path / "run"), "--set", setting)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()
