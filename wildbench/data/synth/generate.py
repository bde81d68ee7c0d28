"""Render a synthetic sequence folder, and the cache that makes a second request instant.

Ground truth written per frame (``SequenceWriter``): RGB PNG, z-depth
(float32 metres; sky = +inf), semantic labels, instance ids, keep-masks
(dynamic classes and sky removed), the exact world-to-camera pose
(``groundtruth.txt``) and pinhole intrinsics (``sequence.json``).  With ``gps`` (``gpx`` or ``csv``)
also a noisy 1 Hz GPS track of the path (:mod:`wildbench.data.synth.gps`), stored as ``datasets ingest --gps``
stores one (``gps_track.gpx|csv``, ``gps.csv``, ``extra.gps``), its noise as the stated accuracy.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import camera_centers
from wildbench.core.labels import DEFAULT_MASKED_CLASSES, LABELS, keep_mask_from_labels
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Sequence, SequenceWriter

#: Bump when anything that changes rendered output changes (part of the cache key).
GENERATOR_VERSION = 5
MAX_PIXELS = 4096 * 4096
#: Most frames one render may have (10 000 s of video at 10 fps; the path, and the world along it, grow with it).
MAX_FRAMES = 100_000
#: Bytes one frame takes on disk per pixel: RGB and label PNGs, float32 depth (measured at 512x288).
BYTES_PER_PIXEL = 5.5
GPS_CHOICES = ("none", "gpx", "csv")


@dataclass(kw_only=True, frozen=True)
class RenderConfig:
    """What to render; every field is part of the cache key."""

    preset: str
    frames: int = 300
    width: int = 512
    height: int = 288
    fps: float = 10.0
    seed: int = 0
    spp: int = 4
    fov: float = 70.0  # horizontal field of view, degrees
    gps: str = "none"  # none, gpx or csv: also write a synthetic GPS track of the path
    gps_noise_m: float = 3.0  # RMS 3D error of the GPS fixes (metres)

    def validate(self) -> "RenderConfig":
        """Raise :class:`InputError` (one clear line) for a bad value."""
        from wildbench.data.synth.paths import PRESETS

        if self.preset not in PRESETS:
            raise InputError(None, f"unknown preset {self.preset!r}; known: {', '.join(PRESETS)}")
        if int(self.frames) != self.frames or self.frames < 2:
            raise InputError(None, f"frames must be an integer >= 2, got {self.frames}")
        if self.frames > MAX_FRAMES:
            raise InputError(None, f"frames must be at most {MAX_FRAMES} (got {self.frames}: about "
                                   f"{format_bytes(self.disk_bytes())} on disk)")
        if self.width < 16 or self.height < 16 or self.width * self.height > MAX_PIXELS:
            raise InputError(None, f"size {self.width}x{self.height} is invalid (each side >= 16 pixels, "
                                   f"at most {MAX_PIXELS} pixels)")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(None, f"fps must be positive, got {self.fps}")
        if self.spp < 1 or self.spp > 1024:
            raise InputError(None, f"spp must be in 1..1024, got {self.spp}")
        if not 10.0 <= self.fov <= 150.0:
            raise InputError(None, f"fov must be in 10..150 degrees, got {self.fov}")
        if self.seed < 0:
            raise InputError(None, f"seed must be >= 0, got {self.seed}")
        if self.gps not in GPS_CHOICES:
            raise InputError(None, f"gps must be one of {', '.join(GPS_CHOICES)}, got {self.gps!r}")
        if not (np.isfinite(self.gps_noise_m) and self.gps_noise_m >= 0):
            raise InputError(None, f"gps_noise must be a number of metres >= 0, got {self.gps_noise_m}")
        if self.gps != "none" and (self.frames - 1) / self.fps < 1.0:
            raise InputError(None, f"gps needs at least 1 s of video (2 fixes at 1 Hz), got {self.frames} frames "
                                   f"at {self.fps:g} fps")
        return self

    def disk_bytes(self) -> int:
        """About how many bytes the sequence folder takes (:data:`BYTES_PER_PIXEL`)."""
        return int(self.frames * self.width * self.height * BYTES_PER_PIXEL)

    def fields(self) -> dict:
        """Every field, less the GPS ones when there is no track (as configs were before they existed)."""
        fields = asdict(self)
        if self.gps == "none":
            del fields["gps"], fields["gps_noise_m"]
        return fields

    def key(self) -> str:
        """Cache key: hash of every field and :data:`GENERATOR_VERSION` (the GPS fields only with a track, so
        renders without one keep their keys)."""
        blob = json.dumps({**self.fields(), "version": GENERATOR_VERSION}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]

    @property
    def name(self) -> str:
        return f"synth-{self.preset}-f{self.frames}-{self.width}x{self.height}-s{self.seed}"

    def spec(self) -> str:
        """The dataset name that resolves to this sequence (see :mod:`wildbench.data.synth.sources`)."""
        return (f"synth:{self.preset}?frames={self.frames}&size={self.width}x{self.height}&fps={self.fps:g}"
                f"&seed={self.seed}&spp={self.spp}" + ("" if self.fov == 70.0 else f"&fov={self.fov:g}")
                + ("" if self.gps == "none" else f"&gps={self.gps}&gps_noise={self.gps_noise_m:g}"))


def format_bytes(n: float) -> str:
    """``n`` bytes as ``12.3 GB`` (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"


def synth_cache_dir(root: Path | None = None) -> Path:
    from wildbench.data.datasets import cache_dir

    return Path(root) if root is not None else cache_dir() / "sequences" / "synth"


def cached_folder(config: RenderConfig, root: Path | None = None) -> Path:
    return synth_cache_dir(root) / f"{config.name}-{config.key()}"


def is_complete(folder: Path, config: RenderConfig) -> bool:
    """Whether ``folder`` holds a finished render of exactly ``config``."""
    try:
        info = json.loads((Path(folder) / "sequence.json").read_text())
    except (OSError, ValueError):
        return False
    return info.get("extra", {}).get("cache_key") == config.key() and len(info.get("frames", [])) == config.frames


def render_cached(config: RenderConfig, *, root: Path | None = None, progress: Progress = null_progress) -> Path:
    """The cached folder for ``config``, rendering it first if needed."""
    import fcntl

    config.validate()
    folder = cached_folder(config, root)
    if is_complete(folder, config):
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    # one renderer per cache entry: parallel jobs asking for the same sequence wait for the first
    with open(folder.parent / f".{folder.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not is_complete(folder, config):
            render_sequence(config, folder, progress=progress, overwrite=True)
    return folder


def render_sequence(config: RenderConfig, out: str | Path, *, progress: Progress = null_progress,
                    overwrite: bool = False, markers: list | None = None) -> Sequence:
    """Render ``config`` into the sequence folder ``out`` (written atomically by :class:`SequenceWriter`)."""
    from wildbench.data.synth.paths import PRESETS, build_path, frame_poses
    from wildbench.data.synth.renderer import load_mitsuba
    from wildbench.data.synth.scene import SKY_DEPTH, SceneRenderer
    from wildbench.data.synth.world import build_world

    config.validate()
    mi = load_mitsuba()
    progress("path", 0, 1)
    path = build_path(config.preset, frames=config.frames, fps=config.fps, seed=config.seed)
    R, t, _ = frame_poses(path, config.frames, seed=config.seed)
    progress("world", 0, 1)
    world = build_world(path, config.seed, markers=markers)
    renderer = SceneRenderer(world, config.width, config.height, fov_x_deg=config.fov, spp=config.spp)
    progress("world", 1, 1)
    extra = {
        "generator": "wildbench.synth", "generator_version": GENERATOR_VERSION, "cache_key": config.key(),
        "config": config.fields(), "spec": config.spec(), "mitsuba_variant": mi.variant(),
        "preset_description": PRESETS[config.preset].description,
        "path_length_m": round(path.length, 3), "path_duration_s": round(path.duration, 3),
        "depth": {"kind": "z", "units": "m", "sky": "inf" if np.isinf(SKY_DEPTH) else SKY_DEPTH,
                  "note": "z-depth along the optical axis from one ray per pixel centre; pixels that see "
                          "the sky (label 'sky') hold +inf (non-finite = no depth)"},
        "labels": {str(k): v for k, v in LABELS.items()},
        "masks": {"keep": "nonzero", "removed_classes": list(DEFAULT_MASKED_CLASSES)},
        "instances": "uint16 per object (buildings, trees, poles, pedestrians, vehicles); 0 = ground or sky",
        "world": {"buildings": int(len(world.buildings)), "actors": len(world.actors),
                  "sun_direction": world.sun_direction.round(4).tolist()},
    }
    writer = SequenceWriter(out, name=config.name, source=f"wildbench.data.synth {config.spec()}", fps=config.fps,
                            width=config.width, height=config.height, intrinsics=renderer.intrinsics,
                            extra=extra, overwrite=overwrite)
    try:
        if config.gps != "none":
            writer.info.extra["gps"] = write_synthetic_gps(writer.stage, camera_centers(R, t),
                                                           np.arange(config.frames) / config.fps, fmt=config.gps,
                                                           noise_m=config.gps_noise_m, seed=config.seed)
        for i in range(config.frames):
            time = i / config.fps
            renderer.set_frame(R[i], t[i], time)
            rgb = renderer.render(seed=i)
            truth = renderer.cast()
            writer.add_frame(timestamp=time, image=rgb, pose_w2c=(R[i], t[i]), depth=truth.depth,
                             semantics=truth.labels, instances=truth.instances,
                             mask=keep_mask_from_labels(truth.labels))
            progress("render", i + 1, config.frames)
    except BaseException:
        writer.abort()
        raise
    return writer.close()


def write_synthetic_gps(folder: Path, centres: np.ndarray, timestamps: np.ndarray, *, fmt: str, noise_m: float,
                        seed: int) -> dict:
    """Write a noisy 1 Hz GPS track of ``centres`` into the sequence folder (or its stage) ``folder``, read it
    back and match it to the frames as ``datasets ingest --gps`` does (``gps_track.<fmt>``, ``gps.csv``);
    return its ``extra.gps``."""
    from wildbench.core.gps import GPS_FILE, write_frame_gps
    from wildbench.data.ingest.gps import DEFAULT_MAX_GAP_S, TRACK_COPY, frame_gps, gps_metadata, read_track
    from wildbench.data.synth.gps import synthetic_gps_track

    written = synthetic_gps_track(centres, timestamps, Path(folder) / f"{TRACK_COPY}.{fmt}", noise_m=noise_m,
                                  seed=seed)
    track = read_track(written.path)
    accuracy = noise_m if noise_m > 0 else None
    gps = frame_gps(track, timestamps, accuracy_m=accuracy)
    write_frame_gps(Path(folder) / GPS_FILE, gps)
    return gps_metadata(track, gps, offset_s=0.0, max_gap_s=DEFAULT_MAX_GAP_S, accuracy_m=accuracy,
                        source=f"wildbench.data.synth.gps (noise {noise_m:g} m RMS, 1 Hz, seed {seed})")


def copy_sequence(source: Path, target: Path) -> None:
    """Copy a rendered folder to ``target`` atomically (a real copy: the cache stays untouched)."""
    from wildbench.core.fsutil import staged_directory

    with staged_directory(Path(target)) as stage:
        shutil.copytree(source, stage, dirs_exist_ok=True)
