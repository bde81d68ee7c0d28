"""Tiny randomly initialised depth and segmentation models, and a local folder laid out like the Hugging Face
hub cache (``models--org--name/{blobs,snapshots/<commit>,refs/main}``) to serve them under hub ids offline."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

#: A commit hash for mirrored snapshots (any 40 hex digits).
COMMIT = "0123456789abcdef0123456789abcdef01234567"


def save_tiny_depth_anything(folder: Path, depth_type: str = "metric", *, patch: int = 14,
                             hidden: int = 16) -> Path:
    """A tiny Depth Anything (DINOv2 backbone, DPT head) with a positive output everywhere."""
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

    torch.manual_seed(0)
    backbone = Dinov2Config(hidden_size=hidden, num_hidden_layers=4, num_attention_heads=2,
                            intermediate_size=2 * hidden, patch_size=patch, image_size=70, out_indices=[1, 2, 3, 4],
                            reshape_hidden_states=False)
    config = DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=16, neck_hidden_sizes=[8, 16, 32, 64],
                                 fusion_hidden_size=16, head_hidden_size=8, patch_size=patch,
                                 depth_estimation_type=depth_type, max_depth=20)
    model = DepthAnythingForDepthEstimation(config)
    with torch.no_grad():
        model.head.conv3.bias.fill_(1.0)
    model.save_pretrained(folder)
    return folder


def save_tiny_segformer(folder: Path, *, keep_all: bool = True) -> Path:
    """A tiny SegFormer with Cityscapes-like labels; ``keep_all`` biases it to predict ``road`` everywhere
    (nothing masked, so a SLAM run on any sequence keeps its frames)."""
    import torch
    from transformers import SegformerConfig, SegformerForSemanticSegmentation

    torch.manual_seed(0)
    labels = {0: "road", 1: "sky", 2: "person", 3: "car", 4: "building"}
    config = SegformerConfig(num_channels=3, num_encoder_blocks=2, depths=[1, 1], sr_ratios=[2, 1],
                             hidden_sizes=[8, 16], patch_sizes=[7, 3], strides=[4, 2], num_attention_heads=[1, 1],
                             mlp_ratios=[2, 2], decoder_hidden_size=16, num_labels=5, id2label=labels,
                             label2id={v: k for k, v in labels.items()})
    model = SegformerForSemanticSegmentation(config)
    if keep_all:
        with torch.no_grad():
            model.decode_head.classifier.bias.copy_(torch.tensor([50.0, 0, 0, 0, 0]))
    model.save_pretrained(folder)
    return folder


def mirror_model(cache: Path, repo_id: str, folder: Path, commit: str = COMMIT, ref: str | None = "main") -> Path:
    """Lay ``folder``'s files out in hub cache ``cache`` as ``repo_id`` at ``commit`` (blobs named by their
    SHA-256, snapshot files linking to them, ``refs/<ref>``); returns the snapshot folder."""
    repo = Path(cache) / ("models--" + repo_id.replace("/", "--"))
    snapshot = repo / "snapshots" / commit
    (repo / "blobs").mkdir(parents=True, exist_ok=True)
    snapshot.mkdir(parents=True, exist_ok=True)
    for path in sorted(Path(folder).rglob("*")):
        if not path.is_file():
            continue
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        blob = repo / "blobs" / digest
        if not blob.exists():
            shutil.copyfile(path, blob)
        link = snapshot / path.relative_to(folder)
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.exists() or link.is_symlink():
            link.unlink()
        os.symlink(os.path.relpath(blob, link.parent), link)
    if ref:
        (repo / "refs").mkdir(exist_ok=True)
        (repo / "refs" / ref).write_text(commit)
    return snapshot


def offline_hub(monkeypatch, cache: Path) -> Path:
    """Point the hub cache at ``cache`` and forbid hub calls (tests never wait on the network)."""
    cache.mkdir(parents=True, exist_ok=True)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    monkeypatch.setenv("HF_HOME", str(cache.parent / "hf_home"))
    return cache
