"""The full bundle adjustment of ``refine=ba``, in the SLAM's gauge.

The gauge is the SLAM's: frames are grouped into parts linked by at least
``ba_min_shared_points`` common 3D points, the first frame of every part
stays at its SLAM pose, and every camera centre has a position prior at
its SLAM position (std ``ba_position_prior`` median steps); without them
pycolmap's BA lets the model shrink and parts joined only through sharp
turns rotate and scale apart.  The result is finally mapped into the SLAM's
frame by the similarity that best fits the input poses
(``details.ba.anchor_to_input``, near identity with the priors).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from reconstructors.refine.config import RefineConfig
from reconstructors.refine.model import ba_options, registered


def anchor_to(rec, reference_poses: dict) -> dict[str, float]:
    """Map ``rec`` into the frame of ``reference_poses`` (name -> cam_from_world) by the similarity that best
    fits them: rotation from the camera orientations (chordal mean, well posed on straight paths where the
    centres alone leave the roll about the path free), then scale and shift from the centres."""
    import pycolmap

    images = [im for im in registered(rec) if im.name in reference_poses]
    if not images:
        return {}
    R_new = np.stack([im.cam_from_world().rotation.matrix() for im in images])
    C_new = np.stack([im.projection_center() for im in images])
    R_ref = np.stack([reference_poses[im.name].rotation.matrix() for im in images])
    C_ref = np.stack([reference_poses[im.name].inverse().translation for im in images])
    # world_ref_from_world_new W with R_ref_c2w = W R_new_c2w, i.e. W = R_ref^T R_new for w2c rotations
    u, _, vt = np.linalg.svd(np.einsum("nji,njk->ik", R_ref, R_new))
    W = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    a, b = C_new - C_new.mean(0), C_ref - C_ref.mean(0)
    aw = a @ W.T
    denominator = float(np.einsum("ni,ni->", aw, aw))
    scale = float(np.einsum("ni,ni->", aw, b)) / denominator if denominator > 1e-12 else 1.0
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    shift = C_ref.mean(0) - scale * W @ C_new.mean(0)
    rec.transform(pycolmap.Sim3d(scale, pycolmap.Rotation3d(W), shift))
    angle = float(np.degrees(np.arccos(np.clip((np.trace(W) - 1) / 2, -1.0, 1.0))))
    return {"scale": scale, "rotation_deg": angle, "translation": float(np.linalg.norm(shift))}


def median_step(reference_poses: dict, names: list[str]) -> float:
    """Median distance between consecutive camera centres (names in frame order); 1 when the camera is still."""
    C = np.stack([reference_poses[n].inverse().translation for n in names]) if names else np.zeros((0, 3))
    steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
    step = float(np.median(steps)) if len(steps) else 0.0
    return step if step > 1e-12 else (float(steps.mean()) if len(steps) and steps.mean() > 1e-12 else 1.0)


def linked_parts(rec, min_shared: int, order: dict[str, int]) -> list[list]:
    """Registered images grouped into parts linked by pairs sharing at least ``min_shared`` 3D points, each
    part in frame order (``order``: name -> frame index)."""
    from collections import Counter
    from itertools import combinations

    images = sorted(registered(rec), key=lambda im: order[im.name])
    counts: Counter = Counter()
    for point in rec.points3D.values():
        counts.update(combinations(sorted({el.image_id for el in point.track.elements}), 2))
    parent = {im.image_id: im.image_id for im in images}

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for (a, b), n in counts.items():
        if n >= min_shared and a in parent and b in parent:
            parent[root(a)] = root(b)
    parts: dict[int, list] = {}
    for image in images:
        parts.setdefault(root(image.image_id), []).append(image)
    return sorted(parts.values(), key=lambda part: order[part[0].name])


def bundle_adjust(rec, cfg: RefineConfig, reference_poses: dict, sigma: float,
                   order: dict[str, int]) -> dict[str, Any]:
    """Full BA of ``rec``: the first frame of every linked part (:func:`linked_parts`) stays at its SLAM
    pose; with ``sigma > 0`` every camera centre also has a position prior (std ``sigma``) at its SLAM
    position, which holds the scale of every part."""
    import pycolmap

    options = ba_options(cfg)
    config = pycolmap.BundleAdjustmentConfig()
    parts = linked_parts(rec, cfg.ba_min_shared_points, order)
    for image in registered(rec):
        config.add_image(image.image_id)
    for part in parts:
        config.set_constant_rig_from_world_pose(part[0].frame_id)
    info: dict[str, Any] = {"position_prior_std": sigma, "linked_parts": len(parts),
                            "part_first_frames": [order[part[0].name] for part in parts][:50]}
    if sigma <= 0:
        summary = pycolmap.create_default_bundle_adjuster(options, config, rec).solve()
        info["termination"] = getattr(getattr(summary, "termination_type", None), "name", "")
        return info
    priors = []
    for image in registered(rec):
        priors.append(pycolmap.PosePrior(position=np.asarray(reference_poses[image.name].inverse().translation),
                                         position_covariance=np.eye(3) * sigma ** 2,
                                         coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN,
                                         corr_data_id=image.data_id))
    prior_options = pycolmap.PosePriorBundleAdjustmentOptions()
    prior_options.prior_position_fallback_stddev = sigma
    adjuster = pycolmap.create_pose_prior_bundle_adjuster(options, prior_options, config, priors, rec)
    summary = adjuster.solve()
    info["termination"] = getattr(getattr(summary, "termination_type", None), "name", "")
    return info
