"""Procedural world around a camera path: ground, buildings, trees, poles and moving actors.

Everything is plain numpy (no mitsuba here): triangle meshes grouped by
material, with a semantic label and instance id per triangle, plus actor
routes that :mod:`wildbench.data.synth.scene` turns into per-frame vertex
positions.  The world is built *around* the path: a building lot exists only
where it keeps the path's ``clearance`` attribute free, so every preset gets
streets (or a plaza, or a city under a drone) that fit its camera path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wildbench.core.labels import LABEL_IDS
from wildbench.data.synth import textures as tx
from wildbench.data.synth.paths import CameraPath

LOT = 11.0  # building lot pitch, metres
GROUND_CELL = 1.5
GROUND_BANDS = ((1.6, "cobbles"), (3.4, "paving"), (6.2, "asphalt"), (np.inf, "grass"))


@dataclass
class MeshData:
    """Triangles of one material. ``uv`` or ``colour`` per vertex; ``label``/``instance`` per triangle."""

    material: str
    vertices: list = field(default_factory=list)
    uv: list = field(default_factory=list)
    colour: list = field(default_factory=list)
    faces: list = field(default_factory=list)
    label: list = field(default_factory=list)
    instance: list = field(default_factory=list)
    _count: int = 0

    def add(self, verts: np.ndarray, faces: np.ndarray, label: int, instance: int,
            uv: np.ndarray | None = None, colour: np.ndarray | None = None) -> None:
        verts = np.asarray(verts, np.float64).reshape(-1, 3)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        self.vertices.append(verts)
        self.faces.append(faces + self._count)
        self._count += len(verts)
        if uv is not None:
            self.uv.append(np.asarray(uv, np.float64).reshape(-1, 2))
        if colour is not None:
            self.colour.append(np.broadcast_to(np.asarray(colour, np.float64), (len(verts), 3)))
        self.label.append(np.full(len(faces), label, np.uint8))
        self.instance.append(np.full(len(faces), instance, np.uint16))

    def add_quad(self, corners: np.ndarray, label: int, instance: int, uv: np.ndarray | None = None,
                 colour=None) -> None:
        """A planar quad from 4 corners in order (two triangles)."""
        self.add(corners, [[0, 1, 2], [0, 2, 3]], label, instance, uv=uv,
                 colour=None if colour is None else np.asarray(colour))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"vertices": np.concatenate(self.vertices).astype(np.float32),
               "faces": np.concatenate(self.faces).astype(np.uint32),
               "label": np.concatenate(self.label), "instance": np.concatenate(self.instance)}
        if self.uv:
            out["uv"] = np.concatenate(self.uv).astype(np.float32)
        if self.colour:
            out["colour"] = np.concatenate(self.colour).astype(np.float32)
        return out

    def __len__(self) -> int:
        return self._count


def box(centre: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box (bottom centre, size): 24 vertices (flat faces) and 12 triangles."""
    cx, cy, z0 = centre
    sx, sy, sz = np.asarray(size) / 2.0
    sz *= 2.0
    c = np.array([[cx - sx, cy - sy, z0], [cx + sx, cy - sy, z0], [cx + sx, cy + sy, z0], [cx - sx, cy + sy, z0],
                  [cx - sx, cy - sy, z0 + sz], [cx + sx, cy - sy, z0 + sz], [cx + sx, cy + sy, z0 + sz],
                  [cx - sx, cy + sy, z0 + sz]])
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    verts = np.concatenate([c[q] for q in quads])
    faces = np.concatenate([[[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]] for k in range(6)])
    return verts, faces


def icosphere(centre: np.ndarray, radius: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A lumpy once-subdivided icosahedron: vertices, faces and spherical UVs (flat faces)."""
    p = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
                  [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    tris = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    tris /= np.linalg.norm(tris, axis=2, keepdims=True)
    verts = tris.reshape(-1, 3)
    verts = verts * radius * rng.uniform(0.85, 1.15, (len(verts), 1)) * np.array([1.0, 1.0, 0.85]) + centre
    d = (verts - centre) / radius
    uv = np.stack([np.arctan2(d[:, 1], d[:, 0]) / np.pi * 2.0, d[:, 2] * 1.5], 1) + rng.random(2)
    faces = np.arange(len(verts)).reshape(-1, 3)
    return verts, faces, uv


@dataclass
class Actor:
    """A pedestrian or vehicle following a route: position(s) along the path's offset curve."""

    kind: str  # "pedestrian" | "vehicle"
    instance: int
    s0: float
    speed: float  # m/s along the route (signed)
    lateral: float  # metres to the right of the route
    template: np.ndarray  # (V, 3) vertices around the origin, facing +x
    faces: np.ndarray
    colour: np.ndarray  # (V, 3)
    phase: float = 0.0


@dataclass
class World:
    meshes: dict[str, MeshData]
    actors: list[Actor]
    route_s: np.ndarray  # arc length samples of the actor route
    route_xy: np.ndarray  # (R, 2) smoothed path positions
    route_dir: np.ndarray  # (R, 2) unit tangents
    buildings: np.ndarray  # (B, 4) footprints x0, y0, x1, y1
    obstacles: np.ndarray  # (K, 3) x, y, radius of trunks and poles
    sun_direction: np.ndarray
    facade_pages: int
    seed: int
    markers: list[tuple[np.ndarray, float]] = field(default_factory=list)

    def actor_vertices(self, time: float, camera_xy: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Per-kind (V, 3) vertex arrays of every actor at video time ``time``.

        Actors that would be inside a building, a trunk, or within reach of the
        camera (``camera_xy``) are parked far below the ground for this frame.
        """
        out: dict[str, list[np.ndarray]] = {"pedestrian": [], "vehicle": []}
        total = float(self.route_s[-1])
        for a in self.actors:
            s = a.s0 + a.speed * time
            period = 2 * total
            s = np.mod(s, period)
            forward = (s < total) == (a.speed >= 0)
            s = s if s < total else period - s
            xy = np.array([np.interp(s, self.route_s, self.route_xy[:, k]) for k in range(2)])
            d = np.array([np.interp(s, self.route_s, self.route_dir[:, k]) for k in range(2)])
            d /= max(np.linalg.norm(d), 1e-9)
            right = np.array([d[1], -d[0]])
            xy = xy + a.lateral * right
            head = d if forward else -d
            c, si = head
            rot = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]])
            bob = 0.03 * abs(np.sin(2 * np.pi * s / 0.7 + a.phase)) if a.kind == "pedestrian" else 0.0
            verts = a.template @ rot.T + np.array([xy[0], xy[1], bob])
            reach = 0.8 if a.kind == "pedestrian" else 2.6
            hidden = _inside_any(xy, self.buildings, 0.5 if a.kind == "pedestrian" else 1.5)
            if len(self.obstacles):
                hidden |= bool(np.any(np.hypot(*(self.obstacles[:, :2] - xy).T) < self.obstacles[:, 2] + reach / 2))
            if camera_xy is not None:
                hidden |= bool(np.hypot(*(xy - camera_xy)) < reach + 0.6)
            if hidden:
                verts = verts + np.array([0.0, 0.0, -100.0])
            out[a.kind].append(verts)
        return {k: np.concatenate(v).astype(np.float32) for k, v in out.items() if v}


def _inside_any(xy: np.ndarray, rects: np.ndarray, margin: float) -> bool:
    if not len(rects):
        return False
    return bool(np.any((xy[0] > rects[:, 0] - margin) & (xy[0] < rects[:, 2] + margin)
                       & (xy[1] > rects[:, 1] - margin) & (xy[1] < rects[:, 3] + margin)))


def _rect_distance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 2) to each rectangle (M, 4), shape (M, N)."""
    dx = np.maximum(np.maximum(rects[:, None, 0] - points[None, :, 0], points[None, :, 0] - rects[:, None, 2]), 0)
    dy = np.maximum(np.maximum(rects[:, None, 1] - points[None, :, 1], points[None, :, 1] - rects[:, None, 3]), 0)
    return np.hypot(dx, dy)


def _path_points(path: CameraPath, spacing: float = 0.5) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Path samples thinned to ~``spacing`` m (plus every in-place turn once), with their attributes."""
    key = np.floor(path.dist / spacing)
    keep = np.r_[True, (np.diff(key) != 0) | (np.diff(path.attrs["clearance"]) != 0)]
    return path.pos[keep], {k: v[keep] for k, v in path.attrs.items()}


def _route(path: CameraPath, window: float = 4.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smoothed polyline of the path by arc length: (s, xy, tangent)."""
    s_all = path.dist
    s = np.arange(0.0, max(s_all[-1], 1.0) + 0.25, 0.25)
    _, first = np.unique(s_all, return_index=True)
    xy = np.stack([np.interp(s, s_all[first], path.pos[first, k]) for k in range(2)], 1)
    k = max(1, int(window / 0.25))
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    padded = np.pad(xy, ((k, k), (0, 0)), mode="edge")
    smooth = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(2)], 1)
    tangent = np.gradient(smooth, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    fallback = np.stack([np.cos(path.heading[0]), np.sin(path.heading[0])])
    tangent = np.where(norm > 1e-9, tangent / np.maximum(norm, 1e-12), fallback)
    return s, smooth, tangent


def build_world(path: CameraPath, seed: int, *, markers: list[tuple[np.ndarray, float]] | None = None) -> World:
    """The whole static and dynamic world for ``path`` (deterministic in ``seed``)."""
    rng = np.random.default_rng([seed, 31])
    pts, attrs = _path_points(path)
    ground_level = pts[:, 2] < 4.0
    xy = pts[:, :2]
    far = attrs["far"].max() > 0
    margin = 90.0 if far else 55.0
    lo, hi = xy.min(0) - margin, xy.max(0) + margin
    meshes: dict[str, MeshData] = {}

    def mesh(material: str) -> MeshData:
        return meshes.setdefault(material, MeshData(material))

    next_instance = [1]

    def new_instance() -> int:
        next_instance[0] += 1
        return next_instance[0] - 1

    L = LABEL_IDS
    # -- buildings on a lot grid, only where they keep the path clear -------------------------------------
    gx = np.arange(lo[0], hi[0], LOT)
    gy = np.arange(lo[1], hi[1], LOT)
    cx, cy = [a.ravel() for a in np.meshgrid(gx + LOT / 2, gy + LOT / 2)]
    n = len(cx)
    half_w = LOT / 2 - rng.uniform(0.2, 1.6, n)
    half_d = LOT / 2 - rng.uniform(0.2, 1.6, n)
    rects = np.stack([cx - half_w, cy - half_d, cx + half_w, cy + half_d], 1)
    dist = _rect_distance(xy, rects)
    # a lot keeps the clearance of its nearest path sample (a plaza does not clear a street that passes by
    # later), and never comes closer than 4 m to any sample (the clearance itself where that is smaller)
    near = np.argmin(dist, axis=1)
    safety = np.minimum(attrs["clearance"], 4.0)
    ok = (dist[np.arange(n), near] > attrs["clearance"][near]) & np.all(dist > safety[None, :], axis=1)
    ok &= rng.random(n) > 0.08
    cap = np.where(dist < 20.0, attrs["max_height"][None, :], np.inf).min(axis=1)
    heights = np.minimum(rng.uniform(6.0, 23.0, n), np.minimum(cap, tx.TILE_M_H))
    ok &= heights > 4.0
    # textureless walls: many where the path asks for them, a few elsewhere
    textureless_p = np.where(attrs["textureless"][near] > 0, 0.85, 0.08)
    # look-alike lots: every facade shows one of two designs (no textureless wall), see the face loop
    lookalike = attrs["lookalike"][near] > 0
    textureless_p = np.where(lookalike, 0.0, textureless_p)
    rects, heights, textureless_p, lookalike = rects[ok], heights[ok], textureless_p[ok], lookalike[ok]
    n_faces = 4 * len(rects)
    n_tiles = min(max(1, n_faces), 4 * tx.TILES_PER_PAGE)
    pages = int(np.ceil(n_tiles / tx.TILES_PER_PAGE))
    n_tiles = pages * tx.TILES_PER_PAGE
    order = rng.permutation(n_tiles)
    face_k = 0
    inset_u, inset_v = 2.0 / (tx.TILE_W * tx.PAGE_COLS), 2.0 / (tx.TILE_H * tx.PAGE_ROWS)
    for b_index, ((x0, y0, x1, y1), h, p_tl) in enumerate(zip(rects, heights, textureless_p)):
        inst = new_instance()
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])  # counter-clockwise from above
        for e in range(4):
            a, b = corners[e], corners[(e + 1) % 4]
            quad = np.array([[a[0], a[1], 0.0], [b[0], b[1], 0.0], [b[0], b[1], h], [a[0], a[1], h]])
            if rng.random() < p_tl:
                colour = tx._WALL_COLOURS[rng.integers(len(tx._WALL_COLOURS))] * rng.uniform(0.8, 1.1)
                mesh("flat").add_quad(quad, L["building"], inst, colour=np.clip(colour, 0, 1))
                continue
            width = float(np.linalg.norm(b - a))
            tile = order[face_k % n_tiles]
            mirrored = (face_k // n_tiles) % 2 == 1
            if lookalike[b_index]:  # the same design on every face of a building, two designs in all
                tile, mirrored = order[b_index % 2], False
            face_k += 1
            page, k = divmod(int(tile), tx.TILES_PER_PAGE)
            row, col = divmod(k, tx.PAGE_COLS)
            du = min(width / tx.TILE_M_W, 1.0)
            u0 = rng.uniform(0.0, 1.0 - du)
            ua, ub = (u0 + du, u0) if mirrored else (u0, u0 + du)
            dv = h / tx.TILE_M_H
            to_u = lambda u: (col + inset_u * tx.PAGE_COLS + u * (1 - 2 * inset_u * tx.PAGE_COLS)) / tx.PAGE_COLS  # noqa: E731
            to_v = lambda v: (row + inset_v * tx.PAGE_ROWS + v * (1 - 2 * inset_v * tx.PAGE_ROWS)) / tx.PAGE_ROWS  # noqa: E731
            # v = 0 at the image top: the tile's ground floor is its bottom row
            uv = np.array([[to_u(ua), to_v(1.0)], [to_u(ub), to_v(1.0)], [to_u(ub), to_v(1.0 - dv)],
                           [to_u(ua), to_v(1.0 - dv)]])
            mesh(f"facade{page}").add_quad(quad, L["building"], inst, uv=uv)
        roof = np.array([[x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h]])
        mesh("roof").add_quad(roof, L["building"], inst, uv=roof[:, :2] / tx.GROUND_PERIOD_M + rng.random(2))
    # -- ground: cells textured by distance to the path --------------------------------------------------
    gxs = np.arange(lo[0], hi[0], GROUND_CELL)
    gys = np.arange(lo[1], hi[1], GROUND_CELL)
    ux, uy = [a.ravel() for a in np.meshgrid(gxs, gys)]
    centres = np.stack([ux + GROUND_CELL / 2, uy + GROUND_CELL / 2], 1)
    ground_xy = xy[ground_level] if ground_level.any() else xy
    d_min = np.full(len(centres), np.inf)
    for start in range(0, len(ground_xy), 256):
        chunk = ground_xy[start:start + 256]
        d = np.sqrt(((centres[:, None, :] - chunk[None, :, :]) ** 2).sum(-1)).min(1)
        d_min = np.minimum(d_min, d)
    if not ground_level.any():  # a drone world: streets where no building stands
        d_min = np.full(len(centres), 5.0)
        in_lot = np.zeros(len(centres), bool)
        for r in rects:
            in_lot |= (centres[:, 0] > r[0] - 1) & (centres[:, 0] < r[2] + 1) & (centres[:, 1] > r[1] - 1) & (
                centres[:, 1] < r[3] + 1)
        d_min[in_lot] = 50.0
        d_min[(np.floor(centres[:, 0] / 3) + np.floor(centres[:, 1] / 3)) % 7 == 0] = 2.5
    band = np.searchsorted(np.array([b[0] for b in GROUND_BANDS]), d_min, side="right")
    quad_offsets = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * GROUND_CELL
    for k, (_, kind) in enumerate(GROUND_BANDS):
        sel = np.flatnonzero(band == k)
        if not len(sel):
            continue
        corners = np.stack([ux[sel], uy[sel]], 1)[:, None, :] + quad_offsets[None]
        verts = np.concatenate([corners, np.zeros(corners.shape[:2] + (1,))], 2).reshape(-1, 3)
        faces = (np.arange(len(sel))[:, None, None] * 4 + np.array([[0, 1, 2], [0, 2, 3]])).reshape(-1, 3)
        offset = np.random.default_rng([seed, 41, k]).random(2)
        mesh(f"ground_{kind}").add(verts, faces, L["ground"], 0, uv=verts[:, :2] / tx.GROUND_PERIOD_M + offset)
    # far ground to the horizon (flat colour: no aliasing at grazing angles)
    big = 3000.0
    ring = np.array([[lo[0] - big, lo[1] - big], [hi[0] + big, lo[1] - big], [hi[0] + big, hi[1] + big],
                     [lo[0] - big, hi[1] + big]])
    inner = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    for e in range(4):
        q = np.array([*ring[[e, (e + 1) % 4]], *inner[[(e + 1) % 4, e]]])
        mesh("flat").add_quad(np.c_[q, np.zeros(4)], L["ground"], 0, colour=[0.22, 0.30, 0.14])
    # -- trees and poles beside the path -------------------------------------------------------------------
    obstacles = []
    route_s, route_xy, route_dir = _route(path)
    spacing = 7.0
    s_marks = np.arange(rng.uniform(0, spacing), route_s[-1], spacing / 2)
    for j, s in enumerate(s_marks):
        i = int(np.searchsorted(route_s, s).clip(0, len(route_s) - 1))
        p, d = route_xy[i], route_dir[i]
        right = np.array([d[1], -d[0]])
        side = 1.0 if j % 2 == 0 else -1.0
        clearance = float(np.interp(s, path.dist, path.attrs["clearance"]))
        is_pole = rng.random() < 0.35
        if clearance < 1.0:  # drone: trees anywhere in the open
            lateral = rng.uniform(-20, 20)
        elif is_pole:
            lateral = side * rng.uniform(3.0, 3.4)
        else:
            lateral = side * (max(5.4, 0.5 * clearance) + rng.uniform(0.0, 1.2))
        q = p + lateral * right
        if _inside_any(q, rects, 1.0):
            continue
        min_gap = 2.4 if is_pole else 4.5
        gd = np.hypot(*(ground_xy - q).T).min() if ground_level.any() else np.inf
        if gd < min_gap:
            continue
        inst = new_instance()
        if is_pole:
            v, f = box(np.array([q[0], q[1], 0.0]), np.array([0.12, 0.12, rng.uniform(3.5, 6.0)]))
            mesh("flat").add(v, f, L["pole"], inst, colour=[0.25, 0.27, 0.3])
            obstacles.append((q[0], q[1], 0.15))
        else:
            trunk_h, r = rng.uniform(2.4, 3.4), rng.uniform(1.4, 2.3)
            v, f = box(np.array([q[0], q[1], 0.0]), np.array([0.3, 0.3, trunk_h + 0.5]))
            mesh("flat").add(v, f, L["vegetation"], inst, colour=[0.30, 0.20, 0.12])
            v, f, uv = icosphere(np.array([q[0], q[1], trunk_h + 0.8 * r]), r, rng)
            mesh("foliage").add(v, f, L["vegetation"], inst, uv=uv)
            obstacles.append((q[0], q[1], 0.3))
    # -- actors ---------------------------------------------------------------------------------------------
    total = float(route_s[-1])
    crowd = np.interp(route_s, path.dist, path.attrs["crowd"]) > 0
    actors: list[Actor] = []
    n_ped = int(min(400, 0.25 * total + 1.2 * crowd.sum() * 0.25))
    n_veh = int(min(120, 0.06 * total)) + 1
    crowd_s = route_s[crowd]
    for j in range(n_ped):
        if len(crowd_s) and j % 3 != 0:
            s0 = float(rng.choice(crowd_s)) + rng.uniform(-3, 3)
            lateral = rng.choice([-1.0, 1.0]) * rng.uniform(0.9, 3.0)
        else:
            s0 = rng.uniform(0, total)
            lateral = rng.choice([-1.0, 1.0]) * rng.uniform(1.4, 3.0)
        actors.append(_pedestrian(rng, new_instance(), s0, lateral))
    for j in range(n_veh):
        speed = rng.uniform(4.0, 9.0) * rng.choice([-1.0, 1.0])
        actors.append(_vehicle(rng, new_instance(), rng.uniform(0, total), speed))
    az, el = rng.uniform(-np.pi, np.pi), np.deg2rad(rng.uniform(35, 55))
    sun = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])  # direction light travels
    return World(meshes=meshes, actors=actors, route_s=route_s, route_xy=route_xy, route_dir=route_dir,
                 buildings=rects, obstacles=np.array(obstacles).reshape(-1, 3), sun_direction=sun,
                 facade_pages=pages, seed=seed, markers=list(markers or []))


def _parts(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    verts, faces, colours, count = [], [], [], 0
    for centre, size, colour in parts:
        v, f = box(np.asarray(centre, float), np.asarray(size, float))
        verts.append(v)
        faces.append(f + count)
        colours.append(np.broadcast_to(colour, v.shape))
        count += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(colours)


def _pedestrian(rng: np.random.Generator, instance: int, s0: float, lateral: float) -> Actor:
    height = rng.uniform(1.55, 1.9)
    legs, torso = 0.47 * height, 0.35 * height
    shirt, trousers = rng.uniform(0.05, 0.9, 3), rng.uniform(0.05, 0.5, 3)
    skin = np.array([0.85, 0.65, 0.5]) * rng.uniform(0.4, 1.05)
    v, f, c = _parts([((0, 0.1, 0), (0.2, 0.16, legs), trousers), ((0, -0.1, 0), (0.2, 0.16, legs), trousers),
                      ((0, 0, legs), (0.28, 0.46, torso), shirt),
                      ((0, 0, legs + torso), (0.2, 0.18, height - legs - torso), skin)])
    speed = rng.uniform(0.8, 1.6) * rng.choice([-1.0, 1.0])
    return Actor(kind="pedestrian", instance=instance, s0=s0, speed=speed, lateral=lateral, template=v, faces=f,
                 colour=c, phase=rng.uniform(0, 6))


def _vehicle(rng: np.random.Generator, instance: int, s0: float, speed: float) -> Actor:
    length, width = rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.95)
    body = rng.uniform(0.05, 0.95, 3)
    glass = np.array([0.08, 0.1, 0.14])
    black = np.array([0.03, 0.03, 0.03])
    parts = [((0, 0, 0.3), (length, width, 0.75), body), ((-0.2, 0, 1.05), (0.55 * length, 0.92 * width, 0.5), glass)]
    for wx in (-0.32 * length, 0.32 * length):
        for wy in (-0.45 * width, 0.45 * width):
            parts.append(((wx, wy, 0.0), (0.6, 0.22, 0.55), black))
    v, f, c = _parts(parts)
    lateral = 4.8 if speed > 0 else -4.8  # right-hand traffic
    return Actor(kind="vehicle", instance=instance, s0=s0, speed=speed, lateral=lateral, template=v, faces=f,
                 colour=c)
