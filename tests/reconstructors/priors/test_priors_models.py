"""Learned priors by hub id: folder-or-id parsing, resolution from a local mirror of the hub cache (offline),
the recorded commit and hashes, the one-line refusal of a model that is neither cached nor fetchable, and
``wildbench models list | pull | verify``."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from reconstructors.priors import make_depth_provider
from reconstructors.priors.models import (
    MODEL_PRESETS,
    ModelUnavailable,
    check_model,
    file_hashes,
    parse_model_spec,
    resolve_model,
)
from tests.conftest import run_cli
from tests.helpers.hub_mirror import COMMIT, mirror_model, offline_hub, save_tiny_depth_anything, save_tiny_segformer
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Sequence

DA_SMALL = "depth-anything/Depth-Anything-V2-Small-hf"


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory) -> dict[str, Path]:
    import torch

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("tiny-models")
    return {"depth": save_tiny_depth_anything(root / "depth", "metric"), "mask": save_tiny_segformer(root / "mask")}


@pytest.fixture
def hub(tmp_path, monkeypatch) -> Path:
    """An empty hub cache in tmp_path, offline."""
    return offline_hub(monkeypatch, tmp_path / "hub")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_values_are_folders_or_hub_ids(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "org" / "local").mkdir(parents=True)
    assert parse_model_spec("org/local").source == "folder"  # an existing folder wins
    assert parse_model_spec(tmp_path / "missing").source == "folder"
    for value in ("./org/name", "/models/dav2", "~/dav2", "just-a-name", "a/b/c"):
        assert parse_model_spec(value).source == "folder", value
    plain = parse_model_spec("org/name")
    assert (plain.source, plain.repo_id, plain.revision, plain.pull_id) == ("hub", "org/name", "main", "org/name@main")
    pinned = parse_model_spec("org/name@0123abc")
    assert (pinned.repo_id, pinned.revision, pinned.pull_id) == ("org/name", "0123abc", "org/name@0123abc")
    preset = parse_model_spec(DA_SMALL)
    assert preset.revision == MODEL_PRESETS[DA_SMALL].revision and preset.pull_id == DA_SMALL
    assert parse_model_spec(f"{DA_SMALL}@main").revision == "main"
    for p in MODEL_PRESETS.values():  # every preset is pinned to a full commit hash
        assert len(p.revision) == 40 and int(p.revision, 16) >= 0 and p.task in ("depth", "mask")
        assert p.licence and p.size_mb > 0 and p.predicts


def test_a_hub_id_resolves_from_the_cache_offline_with_its_commit_and_hashes(hub, tiny_models, tiny_sequence_dir):
    snapshot = mirror_model(hub, "org/tiny-da", tiny_models["depth"])
    originals = {p.name: _sha(p) for p in tiny_models["depth"].iterdir()}
    for value in ("org/tiny-da", "org/tiny-da@main", f"org/tiny-da@{COMMIT}", f"org/tiny-da@{COMMIT[:7]}"):
        resolved = resolve_model(value)
        assert resolved.path == snapshot and resolved.commit == COMMIT and not resolved.downloaded
        assert resolved.files == originals  # config.json and model.safetensors, through the blob links
    assert check_model("org/tiny-da", "depth_model").repo_id == "org/tiny-da"
    provider = make_depth_provider("learned", Sequence.load(tiny_sequence_dir), model="org/tiny-da",
                                   input_size=70)
    d = provider.depth(0)
    assert d.shape == (120, 160) and np.isfinite(d).any()
    record = provider.describe()["model_source"]
    assert record["source"] == "hub" and record["id"] == "org/tiny-da" and record["commit"] == COMMIT
    assert record["revision"] == "main" and record["sha256"] == originals
    assert json.dumps(provider.describe())
    # a local folder records the hashes of its files as well
    local = resolve_model(tiny_models["depth"])
    assert local.spec.source == "folder" and local.files == originals and local.record()["sha256"] == originals
    assert local.key != resolve_model("org/tiny-da").key  # the id and commit are part of the model's identity


def test_a_model_neither_cached_nor_fetchable_is_refused_in_one_line(hub, monkeypatch):
    import huggingface_hub

    def no_network(*args, **kwargs):
        raise AssertionError("offline: the hub must not be called")

    monkeypatch.setattr(huggingface_hub.HfApi, "model_info", no_network)
    for value, command in ((DA_SMALL, f"wildbench models pull {DA_SMALL}"),
                           ("org/other@v2", "wildbench models pull org/other@v2"),
                           ("org/other", "wildbench models pull org/other@main")):
        with pytest.raises(ModelUnavailable) as exc:
            check_model(value, "depth_model")
        message = str(exc.value)
        assert "\n" not in message and message.endswith(command), message
        assert message.startswith(f"depth_model={value}:") and "HF_HUB_OFFLINE=1" in message
    with pytest.raises(ConfigError, match="no config.json"):
        check_model("./not-here", "mask_model")


def test_the_config_is_refused_before_any_run(hub, tiny_models):
    from reconstructors.wildslam.config import WildSlamConfig

    with pytest.raises(ConfigError, match=f"wildbench models pull {DA_SMALL}$"):
        WildSlamConfig.from_overrides({"depth": "learned", "depth_model": DA_SMALL})
    with pytest.raises(ConfigError, match="wildbench models pull org/seg@main$"):
        WildSlamConfig.from_overrides({"mask": "learned", "mask_model": "org/seg"})
    mirror_model(hub, "org/seg", tiny_models["mask"])
    config = WildSlamConfig.from_overrides({"mask": "learned", "mask_model": "org/seg", "prior_cache": "off"})
    assert config.mask_model == "org/seg" and config.prior_cache == "off"
    WildSlamConfig.from_overrides({"depth": "learned", "depth_model": str(tiny_models["depth"])})  # folders as before


def test_an_unreachable_hub_is_detected_by_a_failed_call(hub, monkeypatch):
    import huggingface_hub
    from huggingface_hub.errors import RepositoryNotFoundError

    from reconstructors.priors import models

    monkeypatch.delenv("HF_HUB_OFFLINE")
    calls = []

    def unreachable(self, repo_id, *, revision=None, timeout=None, **kw):
        calls.append(timeout)
        raise OSError("Name or service not known")

    monkeypatch.setattr(huggingface_hub.HfApi, "model_info", unreachable)
    with pytest.raises(ModelUnavailable, match=r"the hub cannot be reached \(OSError\).*pull org/gone@main$"):
        check_model("org/gone", "depth_model")
    assert calls == [models.HUB_TIMEOUT_S] and models.HUB_TIMEOUT_S <= 10

    class Response:
        status_code, headers, url, request = 404, {}, "https://huggingface.co", None

    def missing(self, repo_id, **kw):
        raise RepositoryNotFoundError("404", response=Response())

    monkeypatch.setattr(huggingface_hub.HfApi, "model_info", missing)
    with pytest.raises(ModelUnavailable, match="the hub has no model org/typo"):
        check_model("org/typo", "depth_model")


@pytest.mark.parametrize("key", ["depth_model", "depth.model"])
def test_cli_run_offline_exits_2_before_any_work(hub, tmp_path, key):
    out = tmp_path / "run"
    result = run_cli("run", "wildslam", "tiny", "--out", str(out), "--set", "depth=learned",
                     "--set", f"{key}={DA_SMALL}")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: depth_model=") and result.stdout == ""
    assert lines[0].endswith(f"wildbench models pull {DA_SMALL}") and MODEL_PRESETS[DA_SMALL].revision in lines[0]
    assert not out.exists() and list(hub.iterdir()) == []


def _cli(*args: str):
    from click.testing import CliRunner

    from wildbench.app.cli import main

    return CliRunner().invoke(main, list(args))


def test_models_list_and_verify_work_offline(hub, tiny_models):
    empty = _cli("models", "verify")
    assert empty.exit_code == 0 and "no model pulled" in empty.output
    mirror_model(hub, DA_SMALL, tiny_models["depth"], commit=MODEL_PRESETS[DA_SMALL].revision)
    listed = _cli("models", "list")
    assert listed.exit_code == 0, listed.output
    rows = {line.split()[0]: line for line in listed.output.splitlines()[1:-1]}
    assert set(rows) == set(MODEL_PRESETS)
    for preset in MODEL_PRESETS.values():
        row = rows[preset.id]
        assert preset.revision in row and preset.task in row and preset.licence in row and " MB" in row
    assert " yes " in rows[DA_SMALL] and all(" no " in rows[i] for i in MODEL_PRESETS if i != DA_SMALL)
    named = _cli("models", "verify", DA_SMALL, "org/absent")
    assert named.exit_code == 1
    assert "no pull record" in named.output and "wildbench models pull org/absent@main" in named.output


def test_pull_records_hashes_that_verify_checks(hub, tiny_models, monkeypatch):
    import huggingface_hub

    asked = []
    real = huggingface_hub.snapshot_download

    def fake_snapshot_download(repo_id, *, revision=None, cache_dir=None, allow_patterns=None, **kw):
        if kw.get("local_files_only"):  # a cache look-up
            return real(repo_id, revision=revision, cache_dir=cache_dir, **kw)
        asked.append((repo_id, revision, Path(cache_dir), tuple(allow_patterns)))
        return str(mirror_model(Path(cache_dir), repo_id, tiny_models["depth"], commit=revision))

    monkeypatch.setattr(huggingface_hub, "snapshot_download", fake_snapshot_download)
    pulled = _cli("models", "pull", DA_SMALL)
    assert pulled.exit_code == 0, pulled.output
    revision = MODEL_PRESETS[DA_SMALL].revision
    assert asked == [(DA_SMALL, revision, hub, ("*.json", "*.safetensors"))]
    assert f"{DA_SMALL}@{revision}: 2 files" in pulled.output
    record_file = hub / f"models--{DA_SMALL.replace('/', '--')}" / ".wildbench" / f"{revision}.json"
    record = json.loads(record_file.read_text())
    assert record["commit"] == revision and set(record["files"]) == {"config.json", "model.safetensors"}
    assert record["files"]["config.json"]["sha256"] == _sha(tiny_models["depth"] / "config.json")
    assert _cli("models", "verify").exit_code == 0
    ok = _cli("models", "verify", DA_SMALL)
    assert ok.exit_code == 0 and ok.output.startswith(f"ok      {DA_SMALL}@{revision} (2 files")
    # the hub's own cache scan still reads the repository (the record folder is ignored)
    assert [r.repo_id for r in huggingface_hub.scan_cache_dir(hub).repos] == [DA_SMALL]
    # a changed weight file, then a missing one
    snapshot = hub / f"models--{DA_SMALL.replace('/', '--')}" / "snapshots" / revision
    weights = (snapshot / "model.safetensors").resolve()
    weights.write_bytes(weights.read_bytes()[:-1] + b"\0")
    changed = _cli("models", "verify")
    assert changed.exit_code == 1 and "FAILED" in changed.output and "model.safetensors: sha256" in changed.output
    (snapshot / "config.json").unlink()
    gone = _cli("models", "verify", DA_SMALL)
    assert gone.exit_code == 1 and "config.json: missing" in gone.output
    # an offline pull says why, in one line
    monkeypatch.undo()
    offline_hub(monkeypatch, hub)
    refused = _cli("models", "pull", "org/new")
    assert refused.exit_code == 2 and "cannot pull org/new@main" in refused.output


def test_model_files_are_the_configs_and_the_loaded_weights(tmp_path):
    for name in ("config.json", "preprocessor_config.json", "model.safetensors", "pytorch_model.bin", "README.md"):
        (tmp_path / name).write_text(name)
    assert list(file_hashes(tmp_path)) == ["config.json", "model.safetensors", "preprocessor_config.json"]
    (tmp_path / "model.safetensors").unlink()
    assert "pytorch_model.bin" in file_hashes(tmp_path)


def test_two_missing_models_are_named_in_one_line_with_one_pull_command(hub):
    from reconstructors.wildslam.config import WildSlamConfig

    seg = "nvidia/segformer-b0-finetuned-cityscapes-1024-1024"
    with pytest.raises(ModelUnavailable) as exc:
        WildSlamConfig.from_overrides({"depth": "learned", "mask": "learned", "mask_model": seg,
                                       "depth_model": f"{DA_SMALL}@{MODEL_PRESETS[DA_SMALL].revision}"})
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"depth_model={DA_SMALL}@")
    assert message.endswith(f"wildbench models pull {DA_SMALL} {seg}")  # pinned presets need no @revision
