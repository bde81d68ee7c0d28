"""The embedded ``tiny`` sequence: a textured box room ray-cast in numpy.

It needs no renderer, takes well under a second, and has exact ground truth
(poses, pinhole intrinsics, z-depth), so the harness can be tried and tested
on a fresh machine before the mitsuba world (``wildbench datasets render``)
is set up.  The camera walks forward through the room with a slow pan.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.geometry import invert, look_at_w2c
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter

#: Room planes as (normal, offset, texture axes u, v): points x with n.x = d.
_PLANES = [
    (np.array([0.0, 0.0, 1.0]), 0.0, (0, 1)),    # floor z = 0
    (np.array([0.0, 0.0, 1.0]), 3.0, (0, 1)),    # ceiling z = 3
    (np.array([1.0, 0.0, 0.0]), -3.0, (1, 2)),   # wall x = -3
    (np.array([1.0, 0.0, 0.0]), 3.0, (1, 2)),    # wall x = 3
    (np.array([0.0, 1.0, 0.0]), 12.0, (0, 2)),   # back wall y = 12
    (np.array([0.0, 1.0, 0.0]), -4.0, (0, 2)),   # front wall y = -4
]


def _texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Multi-octave colour value noise, float32 (size, size, 3) in [0, 1]."""
    import cv2

    tex = np.zeros((size, size, 3), np.float32)
    for octave, cells in enumerate((4, 8, 16, 32, 64)):
        grid = rng.random((cells, cells, 3)).astype(np.float32)
        tex += cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC) / (1.6 ** octave)
    tex -= tex.min()
    return tex / tex.max()


def _render(K: np.ndarray, R: np.ndarray, t: np.ndarray, width: int, height: int,
            textures: list[np.ndarray], texel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the room: RGB uint8 and z-depth for one world-to-camera pose."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    R_c2w, C = invert(R, t)
    rays = rays_cam @ R_c2w[0].T
    best = np.full(u.shape, np.inf)
    rgb = np.zeros(u.shape + (3,), np.float32)
    for (normal, offset, axes), tex in zip(_PLANES, textures):
        denom = rays @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (offset - C[0] @ normal) / denom
        hit = (s > 1e-6) & (s < best)
        s = np.where(hit, s, 0.0)
        points = C[0] + rays * s[..., None]
        size = tex.shape[0]
        iu = np.mod((points[..., axes[0]] / texel_m).astype(np.int64), size)
        iv = np.mod((points[..., axes[1]] / texel_m).astype(np.int64), size)
        rgb = np.where(hit[..., None], tex[iv, iu], rgb)
        best = np.where(hit, s, best)
    depth = best.astype(np.float32)  # z-depth: rays_cam has unit z, so the ray parameter is z
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8), depth


def make_tiny_sequence(out: str | Path, *, frames: int = 24, width: int = 160, height: int = 120,
                       fps: float = 10.0, seed: int = 0, overwrite: bool = False,
                       poses: tuple[np.ndarray, np.ndarray] | None = None) -> Sequence:
    """Write the ``tiny`` sequence to ``out`` and return it loaded.

    ``poses``: world-to-camera ``(R (N, 3, 3), t (N, 3))`` of a camera path of one's own inside the room
    (walls at x = +-3, y = -4 and 12, floor z = 0, ceiling z = 3 metres; ``frames`` is then N), instead of the default walk.
    """
    rng = np.random.default_rng(seed)
    textures = [_texture(rng) for _ in _PLANES]
    f = 0.9 * width
    intrinsics = Intrinsics.pinhole(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)
    if poses is None:
        s = np.linspace(0.0, 1.0, frames)
        eye = np.stack([0.8 * np.sin(2.0 * s), -2.0 + 5.0 * s, 1.5 + 0.1 * np.sin(6.0 * s)], axis=1)
        target = eye + np.stack([np.sin(0.6 * s - 0.3), np.ones_like(s), -0.1 * np.ones_like(s)], axis=1)
        R, t = look_at_w2c(eye, target, up=(0.0, 0.0, 1.0))
    else:
        R, t = (np.asarray(a, dtype=np.float64) for a in poses)
        frames = len(R)
    K = intrinsics.K()
    with SequenceWriter(out, name="tiny", source=f"wildbench.data.tiny seed={seed}", fps=fps, width=width, height=height,
                        intrinsics=intrinsics, overwrite=overwrite,
                        extra={"generator": "wildbench.tiny", "seed": seed}) as writer:
        for i in range(frames):
            rgb, depth = _render(K, R[i:i + 1], t[i:i + 1], width, height, textures, texel_m=0.02)
            writer.add_frame(timestamp=i / fps, image=rgb, pose_w2c=(R[i], t[i]), depth=depth)
    return Sequence.load(out)
