"""A small synthetic street (sky, facades, trees, road, a car and a pedestrian) with its labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.labels import LABEL_IDS
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter

SKY, GROUND, BUILDING, VEGETATION, PEDESTRIAN, VEHICLE = (LABEL_IDS[n] for n in (
    "sky", "ground", "building", "vegetation", "pedestrian", "vehicle"))


def _noise(rng: np.random.Generator, h: int, w: int, cells: int) -> np.ndarray:
    """Smooth value noise in [0, 1], (h, w)."""
    import cv2

    grid = rng.random((cells, max(2, cells * w // h))).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def street_frame(rng: np.random.Generator, height: int, width: int, walker_x: float) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic street: gradient sky (some frames overcast), textured facades with a random
    skyline, trees, a textured road, a pedestrian and a car. Returns RGB uint8 and labels uint8."""
    H, W = height, width
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    labels = np.full((H, W), SKY, np.uint8)
    overcast = rng.random() < 0.3
    top = np.array([200, 205, 212] if overcast else [60, 120, 210], np.float32)
    low = np.array([235, 236, 238] if overcast else [165, 195, 235], np.float32)
    t = (y / H)[..., None]
    rgb = top * (1 - t) + low * t + rng.normal(0, 1.5, (H, W, 1)).astype(np.float32)
    horizon = int(0.62 * H)
    # skyline: buildings of random widths and heights
    edges = np.cumsum(rng.integers(W // 10, W // 4, size=20))
    heights = rng.uniform(0.15, 0.55, size=20) * H
    col = np.searchsorted(edges, x[0], side="right")
    roof = horizon - heights[np.minimum(col, 19)]
    building = (y >= roof[None, :]) & (y < horizon)
    facade_colour = rng.uniform(60, 200, size=(21, 3)).astype(np.float32)[np.minimum(col, 20)]
    windows = ((np.mod(x, 12) < 6) & (np.mod(y, 14) < 7)).astype(np.float32)[..., None]
    tex = _noise(rng, H, W, 24)[..., None]
    facade = facade_colour[None, :, :] * (0.6 + 0.5 * tex) * (1 - 0.45 * windows)
    rgb = np.where(building[..., None], facade, rgb)
    labels[building] = BUILDING
    # trees: green blobs reaching above some roofs
    for cx in rng.uniform(0, W, size=2):
        r = rng.uniform(0.08, 0.14) * H
        tree = (x - cx) ** 2 + (y - (horizon - 1.2 * r)) ** 2 < r ** 2
        green = np.stack([40 + 60 * tex[..., 0], 90 + 90 * tex[..., 0], 30 + 40 * tex[..., 0]], axis=-1)
        rgb = np.where(tree[..., None], green, rgb)
        labels[tree] = VEGETATION
    # road
    road = y >= horizon
    rgb = np.where(road[..., None], (90 + 80 * _noise(rng, H, W, 40))[..., None] * np.ones(3, np.float32), rgb)
    labels[road] = GROUND
    # a car and a pedestrian (an ellipse body with a head)
    car = (np.abs(x - 0.75 * W) < 0.12 * W) & (y > horizon - 0.08 * H) & (y < horizon + 0.06 * H)
    rgb = np.where(car[..., None], np.array([170, 30, 30], np.float32) * (0.7 + 0.4 * tex), rgb)
    labels[car] = VEHICLE
    body = ((x - walker_x) / (0.035 * W)) ** 2 + ((y - (horizon - 0.02 * H)) / (0.12 * H)) ** 2 < 1
    head = (x - walker_x) ** 2 + (y - (horizon - 0.17 * H)) ** 2 < (0.03 * H) ** 2
    person = body | head
    rgb = np.where(person[..., None], np.array([40, 60, 120], np.float32) * (0.6 + 0.6 * tex), rgb)
    labels[person] = PEDESTRIAN
    return np.clip(rgb, 0, 255).astype(np.uint8), labels


def make_street_sequence(out: Path, *, frames: int = 6, width: int = 192, height: int = 144, seed: int = 0,
                         with_masks: bool = True) -> Sequence:
    """A small street sequence with semantics/ (and masks/ from the labels) and no poses."""
    rng = np.random.default_rng(seed)
    f = 0.8 * width
    intr = Intrinsics.pinhole(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)
    with SequenceWriter(out, name="street", source="tests", fps=10.0, width=width, height=height,
                        intrinsics=intr) as writer:
        for i in range(frames):
            rgb, labels = street_frame(rng, height, width, walker_x=(0.2 + 0.1 * i) * width)
            keep = ~np.isin(labels, [SKY, PEDESTRIAN, VEHICLE])
            writer.add_frame(timestamp=i / 10.0, image=rgb, semantics=labels, mask=keep if with_masks else None)
    return Sequence.load(out)


