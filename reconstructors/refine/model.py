"""pycolmap plumbing the refinement's jobs share: registered images, the working camera, COLMAP's options."""

from __future__ import annotations

from typing import Any

from reconstructors.colmap.common import seeded_incremental_options
from reconstructors.refine.config import RefineConfig
from wildbench.core.colmap_model import camera_to_intrinsics
from wildbench.core.sequence import Intrinsics


def camera_dict(camera) -> dict[str, Any]:
    return {"model": camera.model.name, "width": int(camera.width), "height": int(camera.height),
            "params": [float(p) for p in camera.params]}


def work_intrinsics(camera, single_focal: bool) -> Intrinsics:
    """The camera the refinement works with: ``camera``, or one shared focal for a square-pixel PINHOLE."""
    intrinsics = camera_to_intrinsics(camera)
    fx, fy, cx, cy = (intrinsics.params + (0.0,) * 4)[:4]
    if single_focal and intrinsics.model == "PINHOLE" and abs(fx - fy) <= 1e-9 * max(abs(fx), abs(fy)):
        return Intrinsics(model="SIMPLE_PINHOLE", width=intrinsics.width, height=intrinsics.height,
                          params=(fx, cx, cy))
    return intrinsics


def restore_model(rec, model: str) -> None:
    """Write a SIMPLE_PINHOLE working camera back as the input's PINHOLE (fx = fy)."""
    import pycolmap

    for camera in rec.cameras.values():
        if model == "PINHOLE" and camera.model.name == "SIMPLE_PINHOLE":
            f, cx, cy = (float(v) for v in camera.params)
            camera.model = pycolmap.CameraModelId.PINHOLE
            camera.params = [f, f, cx, cy]


def registered(rec) -> list:
    return [image for image in rec.images.values() if image.has_pose]


def observations(rec) -> dict[str, int]:
    """Triangulated observations per registered image name."""
    return {im.name: int(im.num_points3D) for im in registered(rec)}


def ba_options(cfg: RefineConfig):
    import pycolmap

    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = cfg.refine_focal
    options.refine_principal_point = False
    options.refine_extra_params = cfg.refine_distortion
    options.refine_rig_from_world = True
    options.refine_sensor_from_rig = False
    options.refine_points3D = True
    options.print_summary = False
    options.ceres.loss_function_type = getattr(pycolmap.LossFunctionType, cfg.ba_loss.upper())
    options.ceres.loss_function_scale = 1.0
    options.ceres.solver_options.max_num_iterations = cfg.ba_max_iterations
    options.ceres.solver_options.num_threads = cfg.threads
    return options


def triangulation_options(cfg: RefineConfig, seed: int):
    """The re-triangulation's options: the camera refined as ``refine_focal`` says, never the principal point."""
    options = seeded_incremental_options(cfg.threads, seed, cfg.min_num_inliers)
    options.ba_refine_focal_length = cfg.refine_focal
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = cfg.refine_distortion
    return options
