"""The semantic label table of sequence folders (``semantics/*.png``, uint8).

Labels follow a small Cityscapes-like vocabulary. ``DYNAMIC`` classes and sky
are what masking removes by default (paper Sec. III-B.2): pedestrians,
riders, vehicles, animals and sky.
"""

from __future__ import annotations

import numpy as np

LABELS: dict[int, str] = {
    0: "other",
    1: "sky",
    2: "ground",
    3: "building",
    4: "vegetation",
    5: "pedestrian",
    6: "vehicle",
    7: "rider",
    8: "animal",
    9: "pole",
}
LABEL_IDS: dict[str, int] = {name: i for i, name in LABELS.items()}
#: Classes masked out by default (dynamic objects and sky).
DEFAULT_MASKED_CLASSES: tuple[str, ...] = ("pedestrian", "rider", "vehicle", "animal", "sky")


def keep_mask_from_labels(labels: np.ndarray, masked_classes=DEFAULT_MASKED_CLASSES) -> np.ndarray:
    """Boolean keep-mask (True = usable pixel) from a label image."""
    ids = [LABEL_IDS[name] for name in masked_classes]
    return ~np.isin(labels, ids)
