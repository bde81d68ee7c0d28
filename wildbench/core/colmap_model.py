"""COLMAP sparse models: build them from poses, read poses back out.

A run folder holds one COLMAP binary model per disconnected reconstruction.
Image names are the frame's file name inside the sequence's ``images/``
folder, which is how frames are matched back to the sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wildbench.core.sequence import Intrinsics, Sequence


@dataclass(kw_only=True)
class ModelPoses:
    """The registered frames of one model: world-to-camera poses in frame order."""

    frame_indices: np.ndarray  # (N,) int, sorted
    R: np.ndarray  # (N, 3, 3)
    t: np.ndarray  # (N, 3)
    intrinsics: list[Intrinsics]  # cameras of the model (usually one)
    n_points: int = 0
    #: (M, 3) world positions of the model's 3D points (every k-th beyond MAX_POINTS), or None when not read
    #: (:func:`model_poses` reads poses only; the metrics' reader adds the points).
    points: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frame_indices)

    @property
    def centers(self) -> np.ndarray:
        from wildbench.core.geometry import camera_centers

        return camera_centers(self.R, self.t)


def image_name(sequence: Sequence, index: int) -> str:
    """The COLMAP image name of frame ``index`` (its path inside ``images/``)."""
    return str(Path(sequence.frames[index].image).relative_to("images"))


def import_in_name_order(database: str | Path, image_root: str | Path, names: list[str], reader_options) -> None:
    """Add ``names`` to ``database`` (created if absent) with image ids in that order and one shared camera,
    before any extraction: COLMAP's extractor numbers new images in the order its threads finish them, so a
    multi-threaded extraction then writes the same database as a single-threaded one."""
    import pycolmap

    pycolmap.Database.open(str(database)).close()
    pycolmap.import_images(str(database), str(image_root), camera_mode=pycolmap.CameraMode.SINGLE,
                           image_names=list(names), options=reader_options)


def camera_to_intrinsics(camera) -> Intrinsics:
    return Intrinsics(model=camera.model.name, width=int(camera.width), height=int(camera.height),
                      params=tuple(float(p) for p in camera.params))


def build_reconstruction(intrinsics: Intrinsics, names: list[str], R: np.ndarray, t: np.ndarray,
                         image_ids: list[int] | None = None):
    """A ``pycolmap.Reconstruction`` with one shared camera and the given poses (no points)."""
    import pycolmap

    camera = pycolmap.Camera(model=intrinsics.model, width=intrinsics.width, height=intrinsics.height,
                             params=list(intrinsics.params), camera_id=1)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(camera)
    ids = image_ids if image_ids is not None else list(range(1, len(names) + 1))
    for name, image_id, Ri, ti in zip(names, ids, np.asarray(R), np.asarray(t)):
        image = pycolmap.Image(name=name, camera_id=1, image_id=int(image_id))
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(Ri), ti))
    return rec


#: Most 3D points :func:`point_positions` keeps (every k-th beyond): enough for a median scene depth.
MAX_POINTS = 20_000


def point_positions(rec, max_points: int = MAX_POINTS) -> np.ndarray:
    """World positions (M, 3) of ``rec``'s 3D points, every k-th of them (in id order) beyond ``max_points``."""
    ids = sorted(rec.points3D.keys())
    step = max(1, -(-len(ids) // max_points))
    if not ids:
        return np.zeros((0, 3))
    return np.array([rec.points3D[i].xyz for i in ids[::step]], dtype=np.float64).reshape(-1, 3)


def model_poses(rec, sequence: Sequence) -> ModelPoses:
    """Registered frames of ``rec`` that belong to ``sequence``, sorted by frame index."""
    index_of = {image_name(sequence, i): i for i in range(len(sequence))}
    rows = []
    for image in rec.images.values():
        if not image.has_pose or image.name not in index_of:
            continue
        pose = image.cam_from_world()
        rows.append((index_of[image.name], pose.rotation.matrix(), np.asarray(pose.translation)))
    rows.sort(key=lambda r: r[0])
    cameras = [camera_to_intrinsics(c) for c in rec.cameras.values()]
    if not rows:
        return ModelPoses(frame_indices=np.zeros(0, dtype=np.int64), R=np.zeros((0, 3, 3)), t=np.zeros((0, 3)),
                          intrinsics=cameras, n_points=int(rec.num_points3D()))
    return ModelPoses(frame_indices=np.array([r[0] for r in rows], dtype=np.int64),
                      R=np.stack([r[1] for r in rows]), t=np.stack([r[2] for r in rows]),
                      intrinsics=cameras, n_points=int(rec.num_points3D()))


def read_reconstruction(path: str | Path):
    """Read a COLMAP model folder (binary or text), with a clear error naming it."""
    import pycolmap

    from wildbench.core.errors import InputError

    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "COLMAP model folder does not exist")
    try:
        return pycolmap.Reconstruction(str(path))
    except Exception as exc:  # pycolmap raises plain RuntimeError/ValueError on corrupt models
        raise InputError(path, f"cannot read COLMAP model ({exc})") from None
