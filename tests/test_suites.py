"""The shipped suites (suites/*.toml) parse and every method config is valid."""

from pathlib import Path

import pytest

from wildbench import registry
from wildbench.runner.suite import load_suite

SUITES = sorted((Path(__file__).resolve().parents[1] / "suites").glob("*.toml"))


@pytest.mark.parametrize("path", SUITES, ids=lambda p: p.name)
def test_suite_configs_are_valid(path):
    suite = load_suite(path)
    assert suite.sequences and suite.methods
    for entry in suite.methods:
        registry.build(entry.method, entry.config)
