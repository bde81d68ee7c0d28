"""Running a local ``transformers`` vision model: loading it from a folder, and its input tensor."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wildbench.core.errors import InputError

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def load_local_model(folder: str | Path, auto_class: str) -> tuple[Any, Any | None]:
    """A ``transformers`` model (and its image processor, when the folder has one) from a local folder only."""
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise InputError(folder, "not a local transformers model folder (no config.json)")
    import transformers

    try:
        model = getattr(transformers, auto_class).from_pretrained(folder, local_files_only=True)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(folder, f"cannot load the model: {exc}") from None
    processor = None
    if (folder / "preprocessor_config.json").is_file():
        processor = transformers.AutoImageProcessor.from_pretrained(folder, local_files_only=True)
    return model.eval(), processor


def preprocess(image: np.ndarray, processor: Any | None, size: int, multiple: int) -> Any:
    """``pixel_values`` (1, 3, h, w) for a model: its processor, or ImageNet normalisation at ``size``."""
    import cv2
    import torch

    if processor is not None:
        return processor(images=image, return_tensors="pt")["pixel_values"]
    H, W = image.shape[:2]
    s = size / max(H, W)
    h = max(multiple, int(round(H * s / multiple)) * multiple)
    w = max(multiple, int(round(W * s / multiple)) * multiple)
    x = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR).astype(np.float32)
    x = (x / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]
