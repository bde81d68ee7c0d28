import sys
import textwrap

import pytest

from reconstructors.base import parse_set_options
from reconstructors.oracle import OracleConfig
from wildbench.app import registry
from wildbench.core.errors import ConfigError


def test_builtins_are_registered():
    names = registry.available()
    assert {"oracle", "command"} <= set(names)
    assert registry.get("oracle").name == "oracle"


def test_third_party_plugin_through_entry_points(tmp_path, monkeypatch):
    pkg = tmp_path / "myplugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(textwrap.dedent("""
        from dataclasses import dataclass
        from reconstructors.base import Reconstructor, ReconstructorConfig, ReconstructionOutput

        @dataclass(kw_only=True)
        class MyConfig(ReconstructorConfig):
            speed: float = 1.0

        class Mine(Reconstructor):
            name = "mine"
            Config = MyConfig
            def reconstruct(self, sequence, workdir, seed, progress):
                return ReconstructionOutput(reconstructions=[])
    """))
    dist = tmp_path / "myplugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myplugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[wildbench.reconstructors]\nmine = myplugin:Mine\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "mine" in registry.available()
    rec = registry.build("mine", {"speed": "2.5"})
    assert rec.config.speed == 2.5


def test_config_coercion_and_errors():
    cfg = OracleConfig.from_overrides({"jumps": "2", "pose_noise": "0.5", "transform": "true"})
    assert cfg.jumps == 2 and cfg.pose_noise == 0.5 and cfg.transform is True
    with pytest.raises(ConfigError, match="unknown config key"):
        OracleConfig.from_overrides({"jump": "2"})
    with pytest.raises(ConfigError, match="jumps"):
        OracleConfig.from_overrides({"jumps": "2.5"})
    with pytest.raises(ConfigError, match="drop"):
        OracleConfig.from_overrides({"drop": "1.5"})
    assert parse_set_options(["a=1", "b = x=y"]) == {"a": "1", "b": "x=y"}
    with pytest.raises(ConfigError):
        parse_set_options(["novalue"])
