"""``transforms.json`` for nerfstudio, so the paper's exact PSNR protocol can run on a GPU.

Each exported folder holds ``transforms.json`` and ``images/``.  Poses are
converted from wildbench's OpenCV world-to-camera to nerfstudio's OpenGL
camera-to-world with :func:`wildbench.core.geometry.w2c_to_opengl_c2w` (the only
place conventions change).  Images are named ``images/<frame index>.<ext>``
so that nerfstudio's sorting by file name keeps the frame order and its
interval split holds out the same frames as :mod:`metrics.psnr`.

Frames that the run's largest model did not register get the identity pose
(the paper's penalty; ``unregistered="first"`` uses the first registered pose
instead, ``"skip"`` leaves them out).  Identity means wildbench's identity
world-to-camera pose (camera at the origin looking along +z, OpenCV axes).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import opengl_c2w_to_w2c, w2c_to_opengl_c2w
from wildbench.core.sequence import Intrinsics, Sequence

#: The paper's protocol on one exported folder (Nerfacto, every 8th frame held out).
NS_TRAIN_COMMAND = ("ns-train nerfacto --data {dir} nerfstudio-data "
                    "--eval-mode interval --eval-interval 8")

ExportUnregistered = Literal["identity", "first", "skip"]
_DISTORTION = {"PINHOLE": {}, "SIMPLE_PINHOLE": {}, "SIMPLE_RADIAL": {"k1": 3}, "RADIAL": {"k1": 3, "k2": 4},
               "OPENCV": {"k1": 4, "k2": 5, "p1": 6, "p2": 7}}


def _camera_fields(cam: Intrinsics) -> dict[str, Any]:
    K = cam.K()
    out: dict[str, Any] = {"fl_x": float(K[0, 0]), "fl_y": float(K[1, 1]), "cx": float(K[0, 2]),
                           "cy": float(K[1, 2]), "w": int(cam.width), "h": int(cam.height)}
    out.update({"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0})
    out.update({name: float(cam.params[i]) for name, i in _DISTORTION[cam.model].items()})
    return out


def _write_folder(out: Path, sequence: Sequence, frames: np.ndarray, R: np.ndarray, t: np.ndarray,
                  cams: list[Intrinsics], registered: np.ndarray, images: str, info: dict[str, Any]) -> Path:
    (out / "images").mkdir(parents=True, exist_ok=True)
    T = w2c_to_opengl_c2w(R[frames], t[frames])
    shared = _camera_fields(cams[int(frames[0])])
    entries = []
    for k, i in enumerate(frames):
        src = sequence.image_path(int(i))
        rel = f"images/{int(i):06d}{src.suffix.lower()}"
        dst = out / rel
        if dst.exists() or dst.is_symlink():
            dst.unlink()
        if images == "symlink":
            os.symlink(src.resolve(), dst)
        else:
            shutil.copyfile(src, dst)
        entry: dict[str, Any] = {"file_path": rel, "transform_matrix": T[k].tolist(), "frame_index": int(i),
                                 "registered": bool(registered[i])}
        own = _camera_fields(cams[int(i)])
        entry.update({key: v for key, v in own.items() if shared[key] != v})
        entries.append(entry)
    data = {"camera_model": "OPENCV", **shared, "frames": entries, "wildbench": info}
    (out / "transforms.json").write_text(json.dumps(data, indent=1))
    return out


def export_nerfstudio(run_dir: str | Path, out: str | Path, *, sequence: Sequence | str | Path | None = None,
                      unregistered: ExportUnregistered = "identity", segment_frames: int | None = None,
                      images: Literal["copy", "symlink"] = "copy") -> list[Path]:
    """Write nerfstudio folders for a run; returns them (one, or one per segment as ``segment_KKK``)."""
    from wildbench.core.psnr_protocol import run_frame_poses, segment_bounds
    from wildbench.core.run import RunFolder

    if segment_frames is not None and segment_frames < 1:
        raise InputError(None, f"--segment-frames {segment_frames}: expected a positive number of frames per segment")
    run = RunFolder(run_dir)
    if sequence is None:
        sequence = run.result.sequence.get("path")
        if not sequence:
            raise InputError(Path(run_dir) / "result.json", "records no sequence path; pass the sequence")
    if not isinstance(sequence, Sequence):
        sequence = Sequence.load(sequence, check="none")
    poses = run_frame_poses(run_dir, sequence, "first" if unregistered == "first" else "identity")
    if poses is None:
        raise InputError(Path(run_dir), f"run status {run.result.status!r}: no registered frame to export")
    out = Path(out)
    bounds = [(0, len(sequence))] if not segment_frames else segment_bounds(len(sequence), segment_frames)
    written = []
    for k, (start, stop) in enumerate(bounds):
        frames = np.arange(start, stop)
        if unregistered == "skip":
            frames = frames[poses.registered[frames]]
        if len(frames) == 0:
            continue
        info = {"run": str(Path(run_dir).resolve()), "method": run.result.method, "sequence": sequence.name,
                "frames": [int(start), int(stop)], "unregistered": unregistered,
                "ns_train": NS_TRAIN_COMMAND.format(dir="<this folder>")}
        folder = out if len(bounds) == 1 else out / f"segment_{k:03d}"
        written.append(_write_folder(folder, sequence, frames, poses.R, poses.t, poses.intrinsics,
                                     poses.registered, images, info))
    return written


def read_transforms(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Intrinsics]]:
    """Read an exported ``transforms.json`` back: frame indices, world-to-camera R, t, and pinhole cameras."""
    path = Path(path)
    if path.is_dir():
        path = path / "transforms.json"
    try:
        data = json.loads(path.read_text())
        frames = data["frames"]
        T = np.array([f["transform_matrix"] for f in frames], dtype=np.float64)
        cams = [Intrinsics.pinhole(fx=float(f.get("fl_x", data["fl_x"])), fy=float(f.get("fl_y", data["fl_y"])),
                                   cx=float(f.get("cx", data["cx"])), cy=float(f.get("cy", data["cy"])),
                                   width=int(f.get("w", data["w"])), height=int(f.get("h", data["h"])))
                for f in frames]
        index = np.array([int(f.get("frame_index", Path(f["file_path"]).stem)) for f in frames], dtype=np.int64)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"cannot read transforms.json ({exc})") from None
    R, t = opengl_c2w_to_w2c(T)
    return index, R, t, cams
