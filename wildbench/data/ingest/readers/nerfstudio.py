"""A NeRF / instant-ngp / nerfstudio ``transforms.json`` with its images, as reference poses.

``transform_matrix`` is camera-to-world with OpenGL camera axes (x right, y up,
z backward); :func:`wildbench.core.geometry.opengl_c2w_to_w2c` turns it into
wildbench's world-to-camera OpenCV pose.  The camera is read from
``fl_x``/``fl_y``/``cx``/``cy``/``w``/``h`` (nerfstudio, instant-ngp) or from
``camera_angle_x`` (and ``camera_angle_y``; the original NeRF), each key per
frame or for the whole file (a frame's own value wins); without ``cx``/``cy``
the principal point is the image centre, without ``w``/``h`` the image's size
is used.  ``k1``/``k2``/``p1``/``p2`` make an ``OPENCV`` camera (the images are
kept as they are).  ``file_path`` is relative to the json's folder, with or
without its extension.  Frames are taken in natural ``file_path`` order (as
nerfstudio sorts them) at ``i / fps``; the file has no timestamps.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import check_rotations, opengl_c2w_to_w2c
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.data.ingest.config import IMAGE_SUFFIXES, natural_key
from wildbench.data.ingest.readers.common import Item, ReaderConfig, image_size, orthonormalize, select, write_frames

DEFAULT_FPS = 10.0
#: Camera keys a frame may set for itself, overriding the file's.
CAMERA_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x", "camera_angle_y",
               "k1", "k2", "k3", "k4", "p1", "p2", "camera_model", "is_fisheye")
SUPPORTED_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE")


def _load(path: Path) -> tuple[Path, dict[str, Any]]:
    """The json file (``path`` or ``path/transforms.json``) and its object."""
    if path.is_dir():
        path = path / "transforms.json"
    if not path.is_file():
        raise InputError(path, "missing transforms.json (pass the file or the folder that holds it)")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot parse transforms.json: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(path, "transforms.json must hold a JSON object")
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise InputError(path, "frames: expected a non-empty list of frames")
    return path, data


def _number(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(path, f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _image_file(path: Path, key: str, file_path: Any) -> Path:
    """The image of a ``file_path`` (relative to the json's folder; the extension may be left out)."""
    if not isinstance(file_path, str) or not file_path.strip():
        raise InputError(path, f"{key}: expected a path to an image, got {file_path!r}")
    base = path.parent / file_path
    if base.is_file():
        return base
    for suffix in IMAGE_SUFFIXES + tuple(s.upper() for s in IMAGE_SUFFIXES):
        candidate = base.with_name(base.name + suffix)
        if candidate.is_file():
            return candidate
    raise InputError(path, f"{key}: no image {file_path!r} (with or without an extension) under {path.parent}")


def _pose(path: Path, key: str, value: Any) -> np.ndarray:
    """A 4x4 camera-to-world matrix from a 4x4 or 3x4 ``transform_matrix``, rotation re-orthonormalised."""
    try:
        M = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(path, f"{key}: expected a 4x4 matrix of numbers") from None
    if M.shape not in ((4, 4), (3, 4)):
        raise InputError(path, f"{key}: expected a 4x4 (or 3x4) matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InputError(path, f"{key}: NaN or infinite value")
    if not check_rotations(M[:3, :3], atol=1e-3)[0]:
        raise InputError(path, f"{key}: the 3x3 part is not a rotation (scaled, sheared or mirrored)")
    T = np.eye(4)
    T[:3, :3] = orthonormalize(M[:3, :3])[0]
    T[:3, 3] = M[:3, 3]
    return T


def _camera(path: Path, key: str, fields: dict[str, Any], size: tuple[int, int]) -> Intrinsics:
    """The camera of one frame from its merged fields, for images of ``size``."""
    model = fields.get("camera_model", "OPENCV")
    if fields.get("is_fisheye") or model not in SUPPORTED_MODELS:
        raise InputError(path, f"{key}camera_model: {'fisheye' if fields.get('is_fisheye') else repr(model)} "
                               f"is not supported (known: {', '.join(SUPPORTED_MODELS)})")
    value = {k: _number(path, f"{key}{k}", fields[k]) for k in CAMERA_KEYS[:-2] if k in fields}
    w, h = size
    if "w" in value or "h" in value:
        jw, jh = value.get("w", w), value.get("h", h)
        if not (jw > 0 and jh > 0):
            raise InputError(path, f"{key}w/h: image size {jw:g}x{jh:g} is not positive")
        if abs(jw / w - jh / h) > 0.01 * jw / w:
            raise InputError(path, f"{key}w/h: the camera is for {jw:g}x{jh:g} images, the images are {w}x{h}")
    else:
        jw, jh = float(w), float(h)
    if "fl_x" in value:
        fx = value["fl_x"]
        fy = value.get("fl_y", fx)
    elif "camera_angle_x" in value:
        angle = value["camera_angle_x"]
        if not 0 < angle < math.pi:
            raise InputError(path, f"{key}camera_angle_x: {angle:g} rad is not a field of view in (0, pi)")
        fx = 0.5 * jw / math.tan(0.5 * angle)
        fy = 0.5 * jh / math.tan(0.5 * value["camera_angle_y"]) if 0 < value.get("camera_angle_y", 0) < math.pi \
            else fx
    else:
        raise InputError(path, f"{key}fl_x: no focal length (fl_x/fl_y or camera_angle_x), for the frame or the file")
    for name, f in (("fl_x", fx), ("fl_y", fy)):
        if not f > 0:
            raise InputError(path, f"{key}{name}: focal length {f:g} must be positive")
    cx, cy = value.get("cx", jw / 2.0), value.get("cy", jh / 2.0)
    for name in ("k3", "k4"):
        if value.get(name, 0.0) != 0.0:
            raise InputError(path, f"{key}{name}: {value[name]:g}; distortion beyond k1, k2, p1, p2 is not supported")
    dist = tuple(value.get(name, 0.0) for name in ("k1", "k2", "p1", "p2"))
    if any(dist):
        camera = Intrinsics(model="OPENCV", width=round(jw), height=round(jh), params=(fx, fy, cx, cy, *dist))
    else:
        camera = Intrinsics.pinhole(fx=fx, fy=fy, cx=cx, cy=cy, width=round(jw), height=round(jh))
    return camera if (camera.width, camera.height) == (w, h) else camera.scaled(w, h)


def read_nerfstudio(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
                    progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A ``transforms.json`` (or the folder holding it) into a sequence folder with its poses as ground truth."""
    json_path, meta = _load(Path(path))
    out = Path(out)
    frames = meta["frames"]
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict) or "file_path" not in frame or "transform_matrix" not in frame:
            raise InputError(json_path, f"frames[{i}]: expected an object with file_path and transform_matrix")
    order = sorted(range(len(frames)), key=lambda i: natural_key(str(frames[i]["file_path"])))
    positions = select(len(order), config)
    keep = [order[p] for p in positions]
    if not keep:
        raise InputError(json_path, "no frames selected")
    fps = config.fps or DEFAULT_FPS
    shared = {k: meta[k] for k in CAMERA_KEYS if k in meta}
    files, cameras, items = [], [], []
    size = None
    for position, i in zip(positions, keep):
        key = f"frames[{i}]."
        image = _image_file(json_path, f"{key}file_path", frames[i]["file_path"])
        this = image_size(image)
        if size is None:
            size, first = this, image
        elif this != size:
            raise InputError(image, f"image is {this[0]}x{this[1]} but {first.name} is {size[0]}x{size[1]}: "
                                    "a sequence has one image size")
        fields = {**shared, **{k: frames[i][k] for k in CAMERA_KEYS if k in frames[i]}}
        own = any(k in frames[i] for k in CAMERA_KEYS)
        cameras.append(_camera(json_path, key if own else "", fields, this))
        T = _pose(json_path, f"{key}transform_matrix", frames[i]["transform_matrix"])
        R, t = opengl_c2w_to_w2c(T)
        items.append(Item(timestamp=position / fps, image_file=image, pose_w2c=(R[0], t[0])))
        files.append(str(frames[i]["file_path"]))
    assert size is not None
    intrinsics = cameras[0] if all(c == cameras[0] for c in cameras) else None
    extra = {"dataset": "transforms.json (NeRF / instant-ngp / nerfstudio)", "transforms": str(json_path),
             "poses_of": "transform_matrix (camera-to-world, OpenGL axes), as given",
             "timestamps": f"synthetic: frame index (natural file_path order) / {fps:g}",
             "file_paths": files,
             "intrinsics_note": None if intrinsics is not None else "the frames' cameras differ: no shared intrinsics"}
    return write_frames(out, items, total=len(items), name=config.name or out.name, source=str(json_path),
                        fps=fps / config.stride, width=size[0], height=size[1], intrinsics=intrinsics, extra=extra,
                        progress=progress, overwrite=overwrite, override=config.intrinsics)
