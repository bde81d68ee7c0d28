"""Seeded procedural textures (numpy), cached in memory and on disk.

Every texture is returned as a read-only uint8 (H, W, 3) array (linear
reflectance x 255), reproducible from ``(kind, seed, index)`` and
:data:`TEXTURE_VERSION`.  Facade tiles are packed into atlas pages so that
every building face gets its own texture region without one mitsuba bitmap
per face.  The texture library is generated with a fixed seed
(:data:`LIBRARY_SEED`) and shared by all worlds (each world seed shuffles
which tile, sub-window and orientation a face gets), so it is made once per
cache.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

TEXTURE_VERSION = 3
LIBRARY_SEED = 0
#: Facade tile: pixels wide/high and the metres they span.
TILE_W, TILE_H = 256, 512
TILE_M_W, TILE_M_H = 12.0, 24.0
#: Atlas page layout (tiles across, tiles down).
PAGE_COLS, PAGE_ROWS = 8, 4
TILES_PER_PAGE = PAGE_COLS * PAGE_ROWS
#: Ground textures: pixels and metres per repeat.
GROUND_PX, GROUND_PERIOD_M = 1024, 14.0
GROUND_KINDS = ("cobbles", "paving", "asphalt", "grass", "roof")

_WALL_COLOURS = np.array([
    [0.75, 0.68, 0.55], [0.62, 0.32, 0.24], [0.55, 0.55, 0.55], [0.82, 0.80, 0.74], [0.70, 0.55, 0.40],
    [0.50, 0.60, 0.68], [0.78, 0.70, 0.50], [0.45, 0.38, 0.34], [0.66, 0.72, 0.60], [0.85, 0.62, 0.50],
], np.float32)


def _seed(*parts: object) -> int:
    return int.from_bytes(hashlib.sha256(repr(parts).encode()).digest()[:8], "little")


def value_noise(rng: np.random.Generator, h: int, w: int, cells: tuple[int, ...] = (4, 8, 16, 32, 64),
                channels: int = 1, falloff: float = 1.6) -> np.ndarray:
    """Multi-octave value noise in [0, 1], shape (h, w, channels)."""
    import cv2

    out = np.zeros((h, w, channels), np.float32)
    total = 0.0
    for octave, c in enumerate(cells):
        grid = rng.random((max(2, c * h // max(h, w)), c, channels)).astype(np.float32)
        up = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        out += up.reshape(h, w, channels) / falloff ** octave
        total += 1.0 / falloff ** octave
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def _cells(rng: np.random.Generator, h: int, w: int, n: int, jitter: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Jittered-grid Voronoi on a torus (tileable): (cell id, distance-to-edge proxy) per pixel."""
    centres = (np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2)
               + 0.5 + jitter * (rng.random((n * n, 2)) - 0.5))
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    px, py = x / w * n, y / h * n
    best = np.full((h, w), np.inf, np.float32)
    second = np.full((h, w), np.inf, np.float32)
    ident = np.zeros((h, w), np.int64)
    gx, gy = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            cx, cy = (gx + dx) % n, (gy + dy) % n
            k = cy * n + cx
            ox = centres[k, 0] + (gx + dx - cx) - px
            oy = centres[k, 1] + (gy + dy - cy) - py
            d = np.hypot(ox, oy).astype(np.float32)
            closer = d < best
            second = np.where(closer, best, np.minimum(second, d))
            ident = np.where(closer, k, ident)
            best = np.minimum(best, d)
    return ident, second - best


def ground_texture(kind: str, seed: int) -> np.ndarray:
    """A tileable ground texture (``cobbles``, ``paving``, ``asphalt``, ``grass``, ``roof``)."""
    return _cached("ground", kind, seed, lambda: _ground(kind, seed))


def _ground(kind: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(_seed("ground", kind, seed))
    n = GROUND_PX
    fine = value_noise(rng, n, n, cells=(16, 64, 128, 256), channels=1, falloff=1.3)
    if kind == "cobbles":
        ident, edge = _cells(rng, n, n, 96)
        tone = rng.random(96 * 96).astype(np.float32)[ident][..., None]
        base = np.array([0.42, 0.40, 0.37], np.float32) * (0.7 + 0.6 * tone) * (0.8 + 0.4 * fine)
        mortar = np.clip(edge[..., None] * 6.0, 0, 1)
        return np.clip(base * mortar + 0.12 * (1 - mortar), 0, 1)
    if kind == "paving":
        y, x = np.mgrid[0:n, 0:n]
        slab = 48
        row = y // slab
        xs = x + (row % 2) * slab // 2
        ident = (row * 1000 + xs // slab) % 9973
        tone = rng.random(9973).astype(np.float32)[ident][..., None]
        joint = (((y % slab) < 2) | ((xs % slab) < 2))[..., None]
        base = np.array([0.62, 0.60, 0.56], np.float32) * (0.8 + 0.3 * tone) * (0.85 + 0.3 * fine)
        return np.clip(np.where(joint, 0.25, base), 0, 1)
    if kind == "asphalt":
        grain = rng.random((n, n, 1)).astype(np.float32)
        base = 0.18 + 0.10 * fine + 0.10 * grain
        return np.clip(np.repeat(base, 3, axis=2) * np.array([1.0, 1.0, 1.05], np.float32), 0, 1)
    if kind == "grass":
        blades = value_noise(rng, n, n, cells=(128, 256), channels=1, falloff=1.0)
        patches = value_noise(rng, n, n, cells=(4, 8, 16), channels=1)
        g = 0.5 * blades + 0.3 * fine + 0.2 * patches
        dry = np.array([0.45, 0.42, 0.20], np.float32)
        green = np.array([0.16, 0.38, 0.10], np.float32)
        return np.clip((green + (dry - green) * patches * 0.6) * (0.5 + g), 0, 1)
    if kind == "roof":
        y, x = np.mgrid[0:n, 0:n]
        rows = ((y % 32) < 3)[..., None]
        base = np.array([0.45, 0.30, 0.26], np.float32) * (0.7 + 0.5 * fine)
        return np.clip(np.where(rows, base * 0.5, base), 0, 1)
    raise ValueError(f"unknown ground texture {kind!r}")


def facade_tile(seed: int, index: int, textureless: bool = False) -> np.ndarray:
    """One facade, TILE_H x TILE_W: wall colour and grain, floors of windows, a ground floor with doors."""
    rng = np.random.default_rng(_seed("facade", seed, index))
    h, w = TILE_H, TILE_W
    colour = (_WALL_COLOURS[rng.integers(len(_WALL_COLOURS))] * rng.uniform(0.85, 1.1, 3)).astype(np.float32)
    if textureless:
        return np.broadcast_to(np.clip(colour, 0, 1), (h, w, 3)).astype(np.float32).copy()
    px_m = w / TILE_M_W  # pixels per metre
    grain = value_noise(rng, h, w, cells=(8, 32, 128), channels=1, falloff=1.4)
    wall = colour * (0.85 + 0.3 * grain)
    # 1-D coordinates broadcast against each other: masks are outer products, cheap to build
    y = np.arange(h, dtype=np.float32)[:, None]
    x = np.arange(w, dtype=np.float32)[None, :]
    if rng.random() < 0.35:  # brick courses
        course = int(0.25 * px_m)
        yi, xi = y.astype(np.int32), x.astype(np.int32)
        bx = (xi + ((yi // course) % 2) * course) % (2 * course)
        mortar = ((yi % course) == 0) | (bx == 0)
        wall[mortar] = wall[mortar] * 0.6 + 0.3
    floor_h = rng.uniform(2.8, 3.8) * px_m
    bay_w = rng.uniform(2.2, 3.6) * px_m
    win_w, win_h = bay_w * rng.uniform(0.4, 0.7), floor_h * rng.uniform(0.4, 0.65)
    yb = (h - 1) - y  # height above the ground in pixels
    floor = np.floor(yb / floor_h)
    fy = yb - floor * floor_h
    offset = rng.uniform(0, bay_w)
    bay = np.floor((x + offset) / bay_w)
    fx = (x + offset) - bay * bay_w
    sill = floor_h * 0.3
    col_in, col_frame = np.abs(fx - bay_w / 2) < win_w / 2, np.abs(fx - bay_w / 2) < win_w / 2 + 3
    row_in = (fy > sill) & (fy < sill + win_h) & (floor >= 1)
    row_frame = (fy > sill - 3) & (fy < sill + win_h + 3) & (floor >= 1)
    in_win, frame = row_in & col_in, row_frame & col_frame
    glass_tone = rng.random(4096).astype(np.float32)[((floor * 64 + bay) % 4096).astype(np.int64)]
    lit = glass_tone > 0.85
    glass = np.stack([0.10 + 0.15 * glass_tone, 0.14 + 0.15 * glass_tone, 0.20 + 0.18 * glass_tone], -1)
    glass[lit] = np.array([0.75, 0.65, 0.35], np.float32)
    glass += (0.15 * np.clip((fy - sill) / max(win_h, 1), 0, 1))[..., None]  # sky reflection gradient
    frame_colour = np.clip(colour * 0.4 + rng.uniform(0.3, 0.6), 0, 1).astype(np.float32)
    out = wall
    out[frame] = frame_colour
    out[in_win] = glass[in_win]
    cornice = ((np.abs(fy) < 2.5) & (floor >= 1)).ravel()
    out[cornice] *= 0.7
    # ground floor: doors and shop windows
    door_w, door_h = 1.2 * px_m, 2.3 * px_m
    n_doors = rng.integers(1, 4)
    for cx in rng.uniform(door_w, w - door_w, n_doors):
        kind = rng.random()
        dw = door_w * (2.5 if kind < 0.4 else 1.0)
        d = (np.abs(x - cx) < dw / 2) & (yb < door_h)
        dcol = (np.array([0.15, 0.2, 0.25], np.float32) if kind < 0.4
                else rng.uniform(0.1, 0.6, 3).astype(np.float32))
        out[d] = dcol
    if rng.random() < 0.5:  # shop sign band
        band = ((yb > 2.6 * px_m) & (yb < 3.1 * px_m)).ravel()
        out[band] = rng.uniform(0.1, 0.9, 3).astype(np.float32)
    stain = value_noise(rng, h, w, cells=(4, 8), channels=1)
    out *= 0.9 + 0.2 * stain
    return np.clip(out, 0, 1, out=out)


def facade_page(seed: int, page: int, textureless_every: int = 0) -> np.ndarray:
    """Atlas page ``page``: PAGE_ROWS x PAGE_COLS facade tiles (tile k of the page at row k // cols, column k % cols)."""
    def make() -> np.ndarray:
        out = np.zeros((PAGE_ROWS * TILE_H, PAGE_COLS * TILE_W, 3), np.float32)
        for k in range(TILES_PER_PAGE):
            r, c = divmod(k, PAGE_COLS)
            out[r * TILE_H:(r + 1) * TILE_H, c * TILE_W:(c + 1) * TILE_W] = facade_tile(seed, page * TILES_PER_PAGE + k)
        return out
    return _cached("facades", page, seed, make)


def foliage_texture(seed: int) -> np.ndarray:
    """Leafy green noise for tree canopies (256 x 256, tileable enough)."""
    def make() -> np.ndarray:
        rng = np.random.default_rng(_seed("foliage", seed))
        n = value_noise(rng, 256, 256, cells=(8, 32, 64, 128), channels=1, falloff=1.2)
        return np.clip(np.array([0.10, 0.30, 0.08], np.float32) * (0.4 + 1.3 * n), 0, 1)
    return _cached("foliage", 0, seed, make)


_MEM: dict[str, np.ndarray] = {}


def texture_cache_dir() -> Path:
    from wildbench.data.datasets import cache_dir

    return cache_dir() / "textures"


def _cached(kind: str, name: object, seed: int, make) -> np.ndarray:
    """Memory, then disk (8-bit PNG), then ``make()`` (float in [0, 1]); returns a read-only uint8 array."""
    import cv2

    key = f"{kind}-{name}-s{seed}-v{TEXTURE_VERSION}"
    if key in _MEM:
        return _MEM[key]
    path = texture_cache_dir() / f"{key}.png"
    image = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if image is not None:
        arr = np.ascontiguousarray(image[:, :, ::-1])
    else:
        arr = make()
        q = np.round(np.clip(arr, 0, 1) * 255).astype(np.uint8)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{np.random.default_rng().integers(1 << 30)}.tmp.png")
        if cv2.imwrite(str(tmp), np.ascontiguousarray(q[:, :, ::-1])):
            tmp.replace(path)
        arr = q
    arr.setflags(write=False)
    if len(_MEM) > 32:
        _MEM.clear()
    _MEM[key] = arr
    return arr
