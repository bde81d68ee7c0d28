"""The learned priors' prediction cache: a second provider (a second run, another seed) reads every frame
instead of running the model and gives identical priors; the key follows the model and its input size; a
corrupt or stale file is computed again; and two wildslam runs on the tiny room through the CLI."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from reconstructors.priors import make_depth_provider, make_mask_provider
from reconstructors.priors.masks import dilate_masked
from tests.conftest import run_cli
from tests.helpers.hub_mirror import COMMIT, mirror_model, offline_hub, save_tiny_depth_anything, save_tiny_segformer
from wildbench.core.sequence import Sequence

FRAMES = (0, 5, 11, 23)


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    import torch
    from transformers import DPTImageProcessor, SegformerImageProcessor

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("cached-models")
    depth = save_tiny_depth_anything(root / "depth", "relative")
    metric = save_tiny_depth_anything(root / "metric", "metric")
    mask = save_tiny_segformer(root / "mask", keep_all=False)
    run_depth = save_tiny_depth_anything(root / "run-depth", "metric")
    DPTImageProcessor(size={"height": 70, "width": 70}, keep_aspect_ratio=True, ensure_multiple_of=14,
                      do_pad=False).save_pretrained(run_depth)
    run_mask = save_tiny_segformer(root / "run-mask", keep_all=True)
    SegformerImageProcessor(size={"height": 64, "width": 64}).save_pretrained(run_mask)
    return {"depth": depth, "metric": metric, "mask": mask, "run-depth": run_depth, "run-mask": run_mask}


@pytest.fixture
def tiny(tiny_sequence_dir) -> Sequence:
    return Sequence.load(tiny_sequence_dir)


def _counted(provider, method: str) -> list[int]:
    """Count the calls of ``provider.<method>`` (the model's forward pass)."""
    calls: list[int] = []
    inner = getattr(provider, method)

    def wrapper(*args, **kwargs):
        calls.append(1)
        return inner(*args, **kwargs)

    setattr(provider, method, wrapper)
    return calls


def test_a_second_depth_provider_reads_the_cache_and_gives_identical_depth(tiny, models, tmp_path):
    folder = tmp_path / "cache"
    uncached = make_depth_provider("learned", tiny, model=models["depth"], input_size=70)
    first = make_depth_provider("learned", tiny, model=models["depth"], input_size=70, cache=folder)
    calls = _counted(first, "infer")
    a = {i: first.depth(i) for i in FRAMES}
    assert len(calls) == len(FRAMES) and first.cache.stats["computed"] == len(FRAMES)
    second = make_depth_provider("learned", tiny, model=models["depth"], input_size=70, cache=folder)
    calls = _counted(second, "infer")
    b = {i: second.depth(i) for i in FRAMES}
    assert calls == [] and second.cache.stats["hits"] == len(FRAMES) and second.cache.stats["computed"] == 0
    for i in FRAMES:  # bit for bit, and the same as without a cache
        assert np.array_equal(a[i], b[i], equal_nan=True) and np.array_equal(a[i], uncached.depth(i), equal_nan=True)
    files = sorted(second.cache.folder.glob("*.npz"))
    assert len(files) == len(FRAMES) and files[0].name.startswith(tiny.frames[0].stem + ".")
    assert second.cache.folder.parent == folder / tiny.name
    key = json.loads((second.cache.folder / "key.json").read_text())
    assert key["kind"] == "depth" and key["input_size"] == 70 and key["model"] == second.source.key
    assert second.describe()["cache"]["hits"] == len(FRAMES)


def test_the_key_follows_the_model_and_its_input_size(tiny, models, tmp_path):
    folder = tmp_path / "cache"
    base = make_depth_provider("learned", tiny, model=models["depth"], input_size=70, cache=folder)
    other_size = make_depth_provider("learned", tiny, model=models["depth"], input_size=56, cache=folder)
    other_model = make_depth_provider("learned", tiny, model=models["metric"], input_size=70, cache=folder)
    assert len({base.cache.folder, other_size.cache.folder, other_model.cache.folder}) == 3
    # settings applied after the model share the stored predictions
    clipped = make_depth_provider("learned", tiny, model=models["depth"], input_size=70, cache=folder,
                                  outlier_factor=2.0, min_disparity=0.2)
    assert clipped.cache.folder == base.cache.folder
    base.depth(3)
    calls = _counted(clipped, "infer")
    d = clipped.depth(3)
    assert calls == [] and np.nanmax(d) <= 2.0 * np.nanmedian(d) + 1e-6
    # a changed model file is a new model
    changed = tmp_path / "changed"
    shutil.copytree(models["depth"], changed)
    config = json.loads((changed / "config.json").read_text())
    config["max_depth"] = 21
    (changed / "config.json").write_text(json.dumps(config))
    assert make_depth_provider("learned", tiny, model=changed, input_size=70, cache=folder).cache.folder \
        != base.cache.folder
    off = make_depth_provider("learned", tiny, model=models["depth"], input_size=70, cache="off")
    assert off.cache is None and off.describe()["cache"] == {"enabled": False}


def test_corrupt_and_stale_cache_files_are_computed_again(tiny_copy, models, tmp_path):
    seq = Sequence.load(tiny_copy)
    folder = tmp_path / "cache"
    first = make_depth_provider("learned", seq, model=models["depth"], input_size=70, cache=folder)
    want = {i: first.depth(i) for i in FRAMES}
    paths = {i: first.cache.path(i) for i in FRAMES}
    data = paths[0].read_bytes()
    paths[0].write_bytes(data[: len(data) // 2])  # truncated
    paths[5].write_bytes(b"not a zip file")  # garbage
    flipped = bytearray(paths[11].read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF  # a flipped byte inside the array: the zip's CRC catches it
    paths[11].write_bytes(bytes(flipped))
    np.savez(paths[23], prediction=np.zeros((3, 3), np.float64))  # a readable file of the wrong type
    second = make_depth_provider("learned", seq, model=models["depth"], input_size=70, cache=folder)
    calls = _counted(second, "infer")
    for i in FRAMES:
        assert np.array_equal(second.depth(i), want[i], equal_nan=True)
    assert len(calls) == 4 and second.cache.stats["corrupt"] == 4 and second.cache.stats["computed"] == 4
    for i in FRAMES:  # replaced by good files
        with zipfile.ZipFile(paths[i]) as z:
            assert z.testzip() is None
    # a frame whose image changed is a new entry, not the old prediction
    import cv2

    image = seq.read_image(5)
    image[:20] = 255
    cv2.imwrite(str(seq.image_path(5)), image[:, :, ::-1])
    third = make_depth_provider("learned", seq, model=models["depth"], input_size=70, cache=folder)
    calls = _counted(third, "infer")
    third.depth(5), third.depth(0)
    assert len(calls) == 1 and third.cache.path(5) != paths[5]


def test_learned_masks_are_cached_as_labels(tiny, models, tmp_path):
    folder = tmp_path / "cache"
    first = make_mask_provider("learned", tiny, model=models["mask"], input_size=64, cache=folder)
    labels = {i: first.predict_labels(tiny.read_image(i)) for i in FRAMES}
    masks = {i: first.keep_mask_or_none(i) for i in FRAMES}
    assert first.cache.stats["computed"] == len(FRAMES)
    second = make_mask_provider("learned", tiny, model=models["mask"], input_size=64, cache=folder, dilate=1,
                                classes="sky")
    assert second.cache.folder == first.cache.folder  # classes and dilation are applied after the cache
    calls = _counted(second, "predict_labels")
    for i in FRAMES:
        assert np.array_equal(second.labels(i), labels[i])
        got = second.keep_mask_or_none(i)  # only model class 1 (sky) masked, grown by a pixel
        assert got is None or np.array_equal(got, dilate_masked(labels[i] != 1, 1))
    assert calls == [] and second.cache.stats["hits"] == 2 * len(FRAMES)
    again = make_mask_provider("learned", tiny, model=models["mask"], input_size=64, cache=folder)
    for i in FRAMES:
        m = again.keep_mask_or_none(i)
        assert (m is None and masks[i] is None) or np.array_equal(m, masks[i])


def test_a_second_wildslam_run_reads_the_cached_priors(tmp_path, monkeypatch, models):
    """Two CLI runs with the tiny models served as hub ids: the first computes every frame's depth and mask,
    the second (another seed) none, and both record the same commit, cache folder and priors."""
    hub = offline_hub(monkeypatch, tmp_path / "hub")
    mirror_model(hub, "org/tiny-depth", models["run-depth"])
    mirror_model(hub, "org/tiny-mask", models["run-mask"])
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    cache = tmp_path / "priors"
    records = []
    for seed in (0, 1):
        out = tmp_path / f"run{seed}"
        result = run_cli("run", "wildslam", "tiny", "--out", str(out), "--seed", str(seed),
                         "--set", "depth=learned", "--set", "depth_model=org/tiny-depth",
                         "--set", "mask=learned", "--set", "mask_model=org/tiny-mask",
                         "--set", f"prior_cache={cache}", "--set", "refine=off", "--set", "loop=off")
        assert result.returncode == 0, result.stderr[-2000:]
        records.append(json.loads((out / "result.json").read_text())["details"]["priors"])
    first, second = records
    n = 24
    assert first["input"] == "learned-depth"
    assert (first["depth"]["cache"]["computed"], first["depth"]["cache"]["hits"]) == (n, 0)
    assert (second["depth"]["cache"]["computed"], second["depth"]["cache"]["hits"]) == (0, n)
    assert (second["mask"]["cache"]["computed"], second["mask"]["cache"]["hits"]) == (0, n)
    for kind in ("depth", "mask"):
        source = second[kind]["model_source"]
        assert source["commit"] == COMMIT and source["id"] == f"org/tiny-{kind}" and source["sha256"]
        assert first[kind]["cache"]["folder"] == second[kind]["cache"]["folder"]
        assert Path(second[kind]["cache"]["folder"]).parent == cache / "tiny"
