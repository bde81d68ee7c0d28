"""An existing COLMAP model (binary or text) with its images, as reference poses.

Frames are the model's images in natural name order (registered or not;
unregistered ones have no pose), at ``i / fps``.  The model's poses are
already world-to-camera with OpenCV axes, so they are taken as they are.
The model's camera becomes the sequence's intrinsics when all images share
one camera.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.colmap_model import camera_to_intrinsics, read_reconstruction
from wildbench.core.errors import InputError
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import CAMERA_MODELS, Sequence
from wildbench.data.ingest.config import natural_key
from wildbench.data.ingest.readers.common import Item, ReaderConfig, image_size, select, write_frames

DEFAULT_FPS = 10.0


def _default_images(model: Path) -> Path:
    for candidate in (model.parent.parent / "images", model.parent / "images", model / "images"):
        if candidate.is_dir():
            return candidate
    raise InputError(model, "cannot find the images folder beside the model: pass --images DIR")


def read_colmap(path: str | Path, out: str | Path, config: ReaderConfig = ReaderConfig(),
                progress: Progress = null_progress, overwrite: bool = False) -> Sequence:
    """A COLMAP model folder (e.g. ``project/sparse/0``) into a sequence folder with its poses as ground truth."""
    path, out = Path(path), Path(out)
    rec = read_reconstruction(path)
    images_dir = Path(config.images) if config.images else _default_images(path)
    if not images_dir.is_dir():
        raise InputError(images_dir, "images folder does not exist")
    entries = sorted(rec.images.values(), key=lambda im: natural_key(im.name))
    if not entries:
        raise InputError(path, "the model has no images")
    keep = select(len(entries), config)
    if not keep:
        raise InputError(path, "no frames selected")
    first = images_dir / entries[keep[0]].name
    width, height = image_size(first)
    fps = config.fps or DEFAULT_FPS
    camera_ids = {entries[i].camera_id for i in keep}
    intrinsics = None
    if len(camera_ids) == 1:
        camera = rec.cameras[next(iter(camera_ids))]
        if camera.model.name in CAMERA_MODELS:
            intrinsics = camera_to_intrinsics(camera)
            if (intrinsics.width, intrinsics.height) != (width, height):
                raise InputError(first, f"image is {width}x{height}, the model's camera is "
                                        f"{intrinsics.width}x{intrinsics.height}")
    items = []
    for n, i in enumerate(keep):
        image = entries[i]
        pose = None
        if image.has_pose:
            cam_from_world = image.cam_from_world()
            pose = (np.asarray(cam_from_world.rotation.matrix()), np.asarray(cam_from_world.translation))
        items.append(Item(timestamp=i / fps, image_file=images_dir / image.name, pose_w2c=pose))
    if not any(item.pose_w2c is not None for item in items):
        raise InputError(path, "no registered image in the selection")
    extra = {"dataset": "COLMAP model", "model": str(path), "images": str(images_dir),
             "poses_of": "the model's registered images (a reconstruction, not measured ground truth)",
             "timestamps": f"synthetic: image index (natural name order) / {fps:g}",
             "image_names": [entries[i].name for i in keep], "n_points": int(rec.num_points3D()),
             "intrinsics_note": None if intrinsics is not None else
             f"{len(camera_ids)} cameras or an unsupported model: no shared intrinsics"}
    return write_frames(out, items, total=len(items), name=config.name or out.name, source=str(path),
                        fps=fps / config.stride, width=width, height=height, intrinsics=intrinsics, extra=extra,
                        progress=progress, overwrite=overwrite, override=config.intrinsics)
