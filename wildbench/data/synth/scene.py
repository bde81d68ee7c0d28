"""The mitsuba side of the synthetic world: scene construction, per-frame updates, rendering and ray casting.

Lighting is a directional sun (a delta light: sampled exactly, so few
samples per pixel are clean) rendered by mitsuba's ``direct`` integrator,
plus a cheap ambient sky term computed from the albedo and normal AOVs, and a
procedural sky composited where the film's alpha is below one.  Ground truth
(z-depth, labels, instance ids) comes from one ray per pixel centre cast with
the sensor's own ``sample_ray``; shapes are mapped to label tables by
``shape.id()``, triangles by ``prim_index``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wildbench.core.geometry import invert, w2c_to_mitsuba_c2w
from wildbench.core.labels import LABEL_IDS
from wildbench.core.sequence import Intrinsics
from wildbench.data.synth import textures as tx
from wildbench.data.synth.renderer import is_jit, load_mitsuba
from wildbench.data.synth.world import World

SUN_IRRADIANCE = 3.0
AMBIENT = (0.30, 0.12)  # constant, and extra for up-facing surfaces
SKY_TINT = np.array([0.92, 0.97, 1.08], np.float32)
SKY_HORIZON = np.array([0.80, 0.86, 0.93], np.float32)
SKY_ZENITH = np.array([0.30, 0.50, 0.85], np.float32)
#: Depth stored for sky pixels (rays that hit nothing): +inf, i.e. "no depth" for :meth:`Sequence.read_depth`.
SKY_DEPTH = float("inf")


def intrinsics_for(width: int, height: int, fov_x_deg: float) -> Intrinsics:
    """Pinhole intrinsics of mitsuba's ``perspective`` sensor with horizontal ``fov`` (pixel centres at +0.5)."""
    fx = (width / 2.0) / np.tan(np.deg2rad(fov_x_deg) / 2.0)
    return Intrinsics.pinhole(fx=fx, fy=fx, cx=width / 2.0, cy=height / 2.0, width=width, height=height)


_SRGB_LUT = np.round(np.power(np.linspace(0.0, 1.0, 4096), 1.0 / 2.2) * 255.0).astype(np.uint8)


def _to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] to 8-bit display values (gamma 2.2) through a lookup table."""
    return _SRGB_LUT[(np.clip(linear, 0.0, 1.0) * 4095.0 + 0.5).astype(np.int32)]


@dataclass
class FrameTruth:
    depth: np.ndarray  # float32 (H, W) z-depth, SKY_DEPTH where nothing is hit
    labels: np.ndarray  # uint8 (H, W)
    instances: np.ndarray  # uint16 (H, W)


class SceneRenderer:
    """A loaded mitsuba scene for one world; move the camera and actors with :meth:`set_frame`."""

    def __init__(self, world: World, width: int, height: int, fov_x_deg: float = 70.0, spp: int = 4):
        self.mi = mi = load_mitsuba()
        self.world, self.width, self.height, self.spp = world, width, height, spp
        self.intrinsics = intrinsics_for(width, height, fov_x_deg)
        self._tables: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        scene: dict = {
            "type": "scene",
            "integrator": {"type": "aov", "aovs": "alb:albedo,nn:sh_normal",
                           "img": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}},
            "sensor": {"type": "perspective", "fov": fov_x_deg, "fov_axis": "x", "near_clip": 0.05,
                       "far_clip": 1e5,
                       "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgba",
                                "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": spp}},
            "sun": {"type": "directional", "direction": [float(v) for v in world.sun_direction],
                    "irradiance": {"type": "rgb", "value": SUN_IRRADIANCE}},
        }
        textures = self._textures()
        for name, data in world.meshes.items():
            arrays = data.arrays()
            scene[name] = self._mesh(name, arrays, textures.get(data.material))
            self._tables[name] = (arrays["label"], arrays["instance"])
        self._dynamic: dict[str, str] = {}
        for kind in ("pedestrian", "vehicle"):
            actors = [a for a in world.actors if a.kind == kind]
            if not actors:
                continue
            verts = np.concatenate([a.template for a in actors])
            faces, count, labels, inst = [], 0, [], []
            for a in actors:
                faces.append(a.faces + count)
                count += len(a.template)
                labels.append(np.full(len(a.faces), LABEL_IDS[kind], np.uint8))
                inst.append(np.full(len(a.faces), a.instance, np.uint16))
            arrays = {"vertices": verts.astype(np.float32), "faces": np.concatenate(faces).astype(np.uint32),
                      "colour": np.concatenate([a.colour for a in actors]).astype(np.float32)}
            name = f"{kind}s"
            scene[name] = self._mesh(name, arrays, None)
            self._tables[name] = (np.concatenate(labels), np.concatenate(inst))
            self._dynamic[kind] = name
        for k, (centre, radius) in enumerate(world.markers):
            name = f"marker{k}"
            scene[name] = {"type": "sphere", "center": [float(c) for c in centre], "radius": float(radius),
                           # distinct values: mitsuba merges identical BSDFs, and each marker must be switchable
                           "bsdf": {"type": "diffuse",
                                    "reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0 - 1e-4 * k]}}}
            self._tables[name] = (np.array([LABEL_IDS["other"]], np.uint8), np.array([60000 + k], np.uint16))
        self.scene = mi.load_dict(scene)
        self.params = mi.traverse(self.scene)
        self.sensor = self.scene.sensors()[0]
        self._build_lookup()
        self._pixel_rays_cam = self._camera_rays()
        if is_jit(mi):
            u, v = np.meshgrid((np.arange(width) + 0.5) / width, (np.arange(height) + 0.5) / height)
            self._film_pos = mi.Point2f(u.ravel().astype(np.float32), v.ravel().astype(np.float32))
        self.camera_center = np.zeros(3)
        self.R_w2c = np.eye(3)

    # -- construction -----------------------------------------------------------------------------------
    def _textures(self) -> dict[str, dict]:
        mi = self.mi

        def bitmap(array: np.ndarray, wrap: str = "repeat") -> dict:
            # uint8 in, raw (linear) values out: mitsuba scales by 1/255 and keeps them as reflectance
            return {"type": "bitmap", "bitmap": mi.Bitmap(np.array(array, dtype=np.uint8, order="C", copy=True)),
                    "raw": True, "wrap_mode": wrap, "filter_type": "bilinear"}

        seed = tx.LIBRARY_SEED
        out = {f"facade{p}": bitmap(tx.facade_page(seed, p), "clamp") for p in range(self.world.facade_pages)}
        for kind in tx.GROUND_KINDS:
            key = "roof" if kind == "roof" else f"ground_{kind}"
            if key in self.world.meshes:
                out[key] = bitmap(tx.ground_texture(kind, seed))
        if "foliage" in self.world.meshes:
            out["foliage"] = bitmap(tx.foliage_texture(seed))
        return out

    def _mesh(self, name: str, arrays: dict[str, np.ndarray], texture: dict | None):
        mi = self.mi
        verts, faces = arrays["vertices"], arrays["faces"]
        mesh = mi.Mesh(name, len(verts), len(faces), has_vertex_normals=False, has_vertex_texcoords="uv" in arrays)
        p = mi.traverse(mesh)
        floats, ints = type(p["vertex_positions"]), type(p["faces"])  # mi.Float/UInt32 (JIT) or scalar storage
        p["vertex_positions"] = floats(verts.ravel())
        p["faces"] = ints(faces.ravel())
        if "uv" in arrays:
            p["vertex_texcoords"] = floats(arrays["uv"].ravel())
        if texture is None:
            mesh.add_attribute("vertex_color", 3, floats(arrays["colour"].ravel()))
            texture = {"type": "mesh_attribute", "name": "vertex_color"}
        p.update()
        mesh.set_bsdf(mi.load_dict({"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": texture}}))
        return mesh

    def _build_lookup(self) -> None:
        """Concatenate per-shape triangle tables, indexable by (shape registry index, prim_index)."""
        mi = self.mi
        import drjit as dr

        labels, insts, offsets = [], [], {}
        count = 0
        for shape in self.scene.shapes():
            lab, ins = self._tables[shape.id()]
            offsets[shape.id()] = count
            labels.append(lab)
            insts.append(ins)
            count += len(lab)
        self._label_table = np.concatenate([np.zeros(1, np.uint8), *labels])  # entry 0: sky / no hit
        self._inst_table = np.concatenate([np.zeros(1, np.uint16), *insts])
        self._offsets = offsets
        if is_jit(mi):
            reg = {int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]): offsets[s.id()] + 1
                   for s in self.scene.shapes()}
            self._reg_offset = np.zeros(max(reg) + 1, np.int64)
            for r, off in reg.items():
                self._reg_offset[r] = off
        self._label_table[0] = LABEL_IDS["sky"]

    def _camera_rays(self) -> np.ndarray:
        """Unit-z camera-frame directions through every pixel centre (H*W, 3), OpenCV axes."""
        K = self.intrinsics.K()
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
        return rays.astype(np.float32)

    # -- per frame -------------------------------------------------------------------------------------
    def set_frame(self, R_w2c: np.ndarray, t_w2c: np.ndarray, time: float) -> None:
        """Place the camera (OpenCV world-to-camera) and every actor at video ``time`` seconds."""
        mi = self.mi
        T = w2c_to_mitsuba_c2w(R_w2c, t_w2c)[0]
        self.params["sensor.to_world"] = mi.Transform4f(T.tolist())
        self.R_w2c = np.asarray(R_w2c, float).reshape(3, 3)
        self.camera_center = invert(R_w2c, t_w2c)[1][0]
        verts = self.world.actor_vertices(time, self.camera_center[:2])
        for kind, name in self._dynamic.items():
            key = f"{name}.vertex_positions"
            self.params[key] = type(self.params[key])(verts[kind].ravel())
        self.params.update()

    def set_marker_reflectance(self, index: int, value: float) -> None:
        """Make marker ``index`` white (1) or black (0): the difference of two renders isolates it."""
        self.params[f"marker{index}.bsdf.reflectance.value"] = self.mi.Color3f(value, value, value)
        self.params.update()

    def render(self, seed: int = 0) -> np.ndarray:
        """RGB uint8 (H, W, 3) of the current frame."""
        mi = self.mi
        img = np.array(mi.render(self.scene, spp=self.spp, seed=int(seed)), dtype=np.float32)
        direct, alpha = img[..., :3], img[..., 3:4]
        albedo, up = img[..., 4:7], np.abs(img[..., 9:10])
        linear = direct + albedo * (AMBIENT[0] + AMBIENT[1] * up) * SKY_TINT
        out = _to_srgb8(linear + (1.0 - np.clip(alpha, 0.0, 1.0)) * self._sky_linear())
        return out

    def _sky_linear(self) -> np.ndarray:
        return np.power(self.sky(), 2.2, dtype=np.float32)

    def sky(self) -> np.ndarray:
        """Display-space sky colour per pixel: a gradient by elevation with a glow towards the sun."""
        x = self._pixel_rays_cam  # (N, 3) float32, explicit products: tiny matmuls are slow under BLAS threading
        R = self.R_w2c.astype(np.float32)
        d = [x[:, 0] * R[0, k] + x[:, 1] * R[1, k] + x[:, 2] * R[2, k] for k in range(3)]  # R^T x
        inv = 1.0 / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        w = np.sqrt(np.clip(d[2] * inv, 0.0, 1.0))[:, None]
        sun = -self.world.sun_direction.astype(np.float32)
        glow = np.clip((d[0] * sun[0] + d[1] * sun[1] + d[2] * sun[2]) * inv, 0.0, 1.0)
        for _ in range(5):
            glow = glow * glow  # ** 32
        colour = SKY_HORIZON + (SKY_ZENITH - SKY_HORIZON) * w + 0.5 * glow[:, None]
        return np.minimum(colour, 1.0).reshape(self.height, self.width, 3)

    def cast(self) -> FrameTruth:
        """Exact z-depth, labels and instance ids from one ray per pixel centre."""
        mi = self.mi
        if not is_jit(mi):
            return self._cast_scalar()
        import drjit as dr

        n = self.width * self.height
        ray, _ = self.sensor.sample_ray(0.0, 0.5, self._film_pos, mi.Point2f(0.5, 0.5))
        si = self.scene.ray_intersect(ray, ray_flags=mi.RayFlags.Minimal, coherent=True)
        t = dr.select(si.is_valid(), si.t, -1.0)
        reg = dr.reinterpret_array(mi.UInt32, si.shape)
        prim = si.prim_index
        dr.eval(t, reg, prim)  # one kernel for all outputs
        t = np.array(t, dtype=np.float64)
        o = np.array(ray.o, dtype=np.float64).reshape(3, n).T
        d = np.array(ray.d, dtype=np.float64).reshape(3, n).T
        valid = t >= 0
        p = o + d * t[:, None]
        return self._truth(valid, p, np.array(reg, dtype=np.int64), np.array(prim, dtype=np.int64))

    def _truth(self, valid: np.ndarray, p: np.ndarray, reg: np.ndarray, prim: np.ndarray) -> FrameTruth:
        forward = self.R_w2c[2]
        z = (p - self.camera_center) @ forward
        depth = np.where(valid, z, SKY_DEPTH).astype(np.float32)
        index = np.where(valid, self._reg_offset[np.clip(reg, 0, len(self._reg_offset) - 1)] + prim, 0)
        shape = (self.height, self.width)
        return FrameTruth(depth=depth.reshape(shape), labels=self._label_table[index].reshape(shape),
                          instances=self._inst_table[index].reshape(shape))

    def _cast_scalar(self) -> FrameTruth:
        """The same as :meth:`cast` for the scalar variant: one Python call per pixel (slow fallback)."""
        mi = self.mi
        n = self.width * self.height
        valid = np.zeros(n, bool)
        p = np.zeros((n, 3))
        idx = np.zeros(n, np.int64)
        prim = np.zeros(n, np.int64)
        names = {s.id(): i for i, s in enumerate(self.scene.shapes())}
        self._reg_offset = np.zeros(len(names) + 1, np.int64)
        for s in self.scene.shapes():
            self._reg_offset[names[s.id()] + 1] = self._offsets[s.id()] + 1
        for j in range(self.height):
            for i in range(self.width):
                k = j * self.width + i
                ray, _ = self.sensor.sample_ray(0.0, 0.5, mi.Point2f((i + 0.5) / self.width, (j + 0.5) / self.height),
                                                mi.Point2f(0.5, 0.5))
                si = self.scene.ray_intersect(ray)
                if si.is_valid():
                    valid[k] = True
                    p[k] = np.array(si.p)
                    idx[k] = names[si.shape.id()] + 1
                    prim[k] = si.prim_index
        return self._truth(valid, p, idx, prim)
