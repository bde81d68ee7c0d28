"""End to end on real data: the ingested 7-Scenes slice through colmap, glomap and wildslam, scored by
``wildbench metrics`` against its ground truth (a short slice; the full-slice numbers are in the issue)."""

from __future__ import annotations

import json

import pytest

from tests.conftest import run_cli
from wildbench.app import registry
from wildbench.app.execute import execute
from wildbench.core.sequence import Sequence
from wildbench.data.ingest.readers import READERS, ReaderConfig

#: Small SIFT settings so that three methods fit a unit-test budget on two cores.
SFM = {"max_image_size": 320, "max_num_features": 1024, "threads": 1}


@pytest.fixture(scope="module")
def kitchen_slice(shared_real, tmp_path_factory):
    """12 frames (every 8th of the first 96, 0.48 m of path) with the colour camera's usual pinhole."""
    out = tmp_path_factory.mktemp("kitchen") / "redkitchen12"
    READERS["7scenes"](shared_real / "7scenes_redkitchen_0000_0299", out,
                       ReaderConfig(stride=8, max_frames=12, intrinsics=(525.0, 525.0, 320.0, 240.0)))
    return Sequence.load(out, check="decode")


@pytest.mark.slow
@pytest.mark.parametrize("method, overrides", [("colmap", {**SFM, "min_model_size": 5}), ("glomap", SFM),
                                               ("wildslam", {})])
def test_baseline_on_ingested_7scenes_has_ate(kitchen_slice, tmp_path, method, overrides):
    if method not in registry.available():
        pytest.skip(f"{method} is not registered")
    result = execute(registry.build(method, overrides), kitchen_slice, tmp_path / method)
    assert result.status == "ok", result.error
    cli = run_cli("metrics", str(tmp_path / method), "--sequence", str(kitchen_slice.root), "--json")
    assert cli.returncode == 0, cli.stderr
    metrics = json.loads(cli.stdout)
    assert metrics["n_gt_frames"] == 12 and metrics["completeness"] > 0.9
    # a 0.48 m hand-held path: a working method lands within a few centimetres after Sim(3) alignment
    assert 0 < metrics["ate_rmse"] < 0.05, metrics["ate_rmse"]
