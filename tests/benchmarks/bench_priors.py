"""CPU cost per frame of the learned priors at 512x288, and of a second pass that reads the prediction cache.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_priors.py --benchmark-enable -s``.  No weights are
downloaded: the models are randomly initialised, with the architectures of the presets (Depth Anything V2
Small: DINOv2 ViT-S/14 and the DPT head, its image processor at 518; SegFormer-B0 with 19 Cityscapes
classes, its processor at 512x512) and of the tests' tiny stand-ins.  Random weights cost the same time as
trained ones.  Eight street frames (``tests/helpers/street.street_frame``) at 512x288; per model it
prints the CPU seconds per frame of the first pass (the model runs and its output is stored) and of a
second provider over the same frames (every frame read from the cache), and the speed-up.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

FRAMES = 8
SIZE = (512, 288)


@pytest.fixture(scope="module")
def street_512(tmp_path_factory):
    from tests.helpers.street import make_street_sequence

    return make_street_sequence(tmp_path_factory.mktemp("street") / "street", frames=FRAMES, width=SIZE[0],
                                height=SIZE[1])


def _depth_anything_small(folder: Path) -> Path:
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config, DPTImageProcessor

    torch.manual_seed(0)
    backbone = Dinov2Config(hidden_size=384, num_hidden_layers=12, num_attention_heads=6, patch_size=14,
                            image_size=518, out_indices=[3, 6, 9, 12], reshape_hidden_states=False)
    config = DepthAnythingConfig(backbone_config=backbone, neck_hidden_sizes=[48, 96, 192, 384], fusion_hidden_size=64,
                                 head_hidden_size=32, depth_estimation_type="metric", max_depth=80)
    DepthAnythingForDepthEstimation(config).save_pretrained(folder)
    DPTImageProcessor(size={"height": 518, "width": 518}, keep_aspect_ratio=True, ensure_multiple_of=14,
                      do_pad=False, image_mean=[0.485, 0.456, 0.406], image_std=[0.229, 0.224, 0.225],
                      resample=3).save_pretrained(folder)
    return folder


def _segformer_b0(folder: Path) -> Path:
    import torch
    from transformers import SegformerConfig, SegformerForSemanticSegmentation, SegformerImageProcessor

    torch.manual_seed(0)
    names = ["road", "sidewalk", "building", "wall", "fence", "pole", "traffic light", "traffic sign", "vegetation",
             "terrain", "sky", "person", "rider", "car", "truck", "bus", "train", "motorcycle", "bicycle"]
    labels = dict(enumerate(names))
    config = SegformerConfig(num_labels=19, id2label=labels, label2id={v: k for k, v in labels.items()})  # B0
    SegformerForSemanticSegmentation(config).save_pretrained(folder)
    SegformerImageProcessor(size={"height": 512, "width": 512}).save_pretrained(folder)
    return folder


def _tiny_depth(folder: Path) -> Path:
    from tests.helpers.hub_mirror import save_tiny_depth_anything

    return save_tiny_depth_anything(folder, "metric")


def _tiny_mask(folder: Path) -> Path:
    from tests.helpers.hub_mirror import save_tiny_segformer

    return save_tiny_segformer(folder, keep_all=False)


MODELS = {"depth-anything-v2-small": ("depth", _depth_anything_small), "segformer-b0": ("mask", _segformer_b0),
          "tiny-depth": ("depth", _tiny_depth), "tiny-segformer": ("mask", _tiny_mask)}


@pytest.mark.benchmark(group="priors")
@pytest.mark.parametrize("name", list(MODELS))
def test_bench_learned_prior_per_frame_and_cached(benchmark, street_512, tmp_path, name):
    import torch

    from reconstructors.priors import make_depth_provider, make_mask_provider

    torch.set_num_threads(1)
    task, build = MODELS[name]
    folder = build(tmp_path / name)
    cache = tmp_path / "cache"

    def provider():
        if task == "depth":
            return make_depth_provider("learned", street_512, model=folder, cache=cache)
        return make_mask_provider("learned", street_512, model=folder, cache=cache, classes="pedestrian,vehicle,sky")

    def one(p, i):
        return p.depth_or_none(i) if task == "depth" else p.keep_mask_or_none(i)

    def passes() -> dict[str, float]:
        first = provider()
        one(first, 0)  # warm-up (first call allocations), not stored: the cache file is removed
        first.cache.path(0).unlink()
        first.cache.stats["computed"] = 0
        start = time.process_time()
        for i in range(FRAMES):
            one(first, i)
        model_s = (time.process_time() - start) / FRAMES
        second = provider()
        start = time.process_time()
        for i in range(FRAMES):
            one(second, i)
        cached_s = (time.process_time() - start) / FRAMES
        assert first.cache.stats["computed"] == FRAMES and second.cache.stats["hits"] == FRAMES
        assert second.cache.stats["computed"] == 0
        return {"model_cpu_s_per_frame": model_s, "cached_cpu_s_per_frame": cached_s}

    out = benchmark.pedantic(passes, rounds=1, iterations=1)
    print(f"\n{name} ({task}, {SIZE[0]}x{SIZE[1]}, 1 torch thread): {1000 * out['model_cpu_s_per_frame']:.0f} CPU ms "
          f"per frame with the model, {1000 * out['cached_cpu_s_per_frame']:.1f} from the cache "
          f"({out['model_cpu_s_per_frame'] / max(out['cached_cpu_s_per_frame'], 1e-9):.0f}x)")
    benchmark.extra_info.update({"model": name, "task": task, **out})
    assert np.isfinite(out["model_cpu_s_per_frame"])
