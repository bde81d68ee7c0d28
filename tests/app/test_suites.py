"""The shipped suites (suites/*.toml) parse and every method config is valid."""

import pytest

from tests.conftest import REPO
from wildbench.app import registry
from wildbench.app.runner.suite import load_suite

SUITES = sorted((REPO / "suites").glob("*.toml"))
MODEL_KEYS = ("depth_model", "mask_model")


@pytest.mark.parametrize("path", SUITES, ids=lambda p: p.name)
def test_suite_configs_are_valid(path, tmp_path, monkeypatch):
    """A suite of learned priors names hub models: without them in the (offline) hub cache its configs are
    refused with the pull command; with them there (tiny stand-ins at the same ids and commits) they build."""
    from reconstructors.priors.models import ModelUnavailable, parse_model_spec

    suite = load_suite(path)
    assert suite.sequences and suite.methods
    hub = {v: parse_model_spec(v) for entry in suite.methods for k, v in entry.config.items() if k in MODEL_KEYS}
    hub = {v: spec for v, spec in hub.items() if spec.source == "hub"}
    if hub:
        from tests.helpers.hub_mirror import mirror_model, offline_hub, save_tiny_depth_anything, save_tiny_segformer

        cache = offline_hub(monkeypatch, tmp_path / "hub")
        for entry in suite.methods:
            if any(entry.config.get(k) in hub for k in MODEL_KEYS):
                with pytest.raises(ModelUnavailable, match="wildbench models pull "):
                    registry.build(entry.method, entry.config)
        folders = {"depth": save_tiny_depth_anything(tmp_path / "depth"),
                   "mask": save_tiny_segformer(tmp_path / "mask")}
        for entry in suite.methods:
            for key in MODEL_KEYS:
                if entry.config.get(key) in hub:
                    spec = hub[entry.config[key]]
                    mirror_model(cache, spec.repo_id, folders[key.split("_")[0]], commit=spec.revision)
    for entry in suite.methods:
        registry.build(entry.method, entry.config)


def test_the_paper_suite_runs_wildslam_with_pinned_learned_priors():
    from reconstructors.priors.models import MODEL_PRESETS, parse_model_spec

    suite = load_suite(REPO / "suites" / "paper.toml")
    (entry,) = suite.methods
    assert entry.method == "wildslam" and entry.config["depth"] == "learned" and entry.config["mask"] == "learned"
    for key, task in (("depth_model", "depth"), ("mask_model", "mask")):
        spec = parse_model_spec(entry.config[key])
        preset = MODEL_PRESETS[spec.repo_id]
        assert preset.task == task and spec.revision == preset.revision
    assert "metric" in MODEL_PRESETS[parse_model_spec(entry.config["depth_model"]).repo_id].predicts
    real = load_suite(REPO / "suites" / "real_clips.toml")
    assert suite.sequences == real.sequences
