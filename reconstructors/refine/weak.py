"""Weak frames after the re-triangulation.

A frame whose image ends with fewer than ``min_observations`` triangulated
observations has a SLAM pose the refined map contradicts (or no features).
With ``resect_weak`` (default) it is re-posed first: PnP (LO-RANSAC at
``max_reproj_error``, the focal held) on the 2D-3D correspondences its
verified matches give into the well-observed frames, then the tracks are
re-triangulated with the new pose (``details.resection``, one entry per
pass, with how far each pose moved).  A PnP pose that leaves the input
trajectory (:class:`SlamPath`: further off what the frame's neighbours
predict than its own pose, beyond a degree and three local steps) is not
taken and does not count against the frame: in a turn in place the points
a frame sees were triangulated from the walks, at the scale the SLAM had
there, and the pose that fits them best jumps off the turn's centre.  A frame that still has too few
observations is deregistered when the refined map contradicts it (a PnP pose
with ``min_observations`` inliers that the frame could not take), and listed in
:attr:`RefineResult.lost` with the reason; the paper lost 2 frames this way
on one sequence (Sec. IV-B).  A weak frame the map cannot check (no PnP pose
reaching ``min_observations`` inliers, as in a pure rotation) keeps its SLAM
pose and is listed in ``details.unverified``, with its 2D-3D support in
``details.unverified_support`` (``keep_unverified``).  Nothing is dropped silently:
``registered_after == registered_before - len(lost)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reconstructors.colmap.log import ColmapLog
from reconstructors.refine.config import RefineConfig
from reconstructors.refine.model import registered, triangulation_options
from reconstructors.refine.result import LostFrame
from wildbench.core.geometry import camera_centers, rotation_angle


def deregister_weak(rec, cfg: RefineConfig, stage: str, index_of: dict[str, int], keypoints: dict[str, int],
                     pair_counts: dict[str, int], keep: dict[str, int] | None = None) -> list[LostFrame]:
    """Deregister the registered images with fewer than ``min_observations`` points, except those in ``keep``
    (:func:`unverifiable`); the lost frames."""
    lost = []
    for image in sorted(registered(rec), key=lambda im: index_of[im.name]):
        n = int(image.num_points3D)
        if n >= cfg.min_observations or image.name in (keep or {}):
            continue
        kp = keypoints.get(image.name, 0)
        if kp == 0:
            reason = "no SIFT features in the image (featureless or unreadable frame)"
        elif pair_counts.get(image.name, 0) == 0:
            reason = f"no verified image pair ({kp} keypoints): {n} triangulated observations"
        else:
            reason = (f"{n} triangulated observations < min_observations={cfg.min_observations} "
                      f"({kp} keypoints, {pair_counts[image.name]} verified pairs)")
            if stage == "ba":
                reason += f" after bundle adjustment and filtering at {cfg.max_reproj_error:g} px"
        lost.append(LostFrame(frame_index=index_of[image.name], name=image.name, stage=stage, reason=reason,
                              keypoints=kp, observations=n))
        rec.deregister_frame(image.frame_id)
    return lost


def _correspondences(rec, db, image, strong: list[int]) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """2D-3D correspondences of ``image``: its verified matches (database two-view geometries) to keypoints of
    the ``strong`` images that carry a 3D point; (keypoint -> xy, keypoint -> xyz)."""
    points2D = image.points2D
    xy: dict[int, np.ndarray] = {}
    xyz: dict[int, np.ndarray] = {}
    for other_id in strong:
        if not db.exists_two_view_geometry(image.image_id, other_id):
            continue
        matches = np.asarray(db.read_two_view_geometry(image.image_id, other_id).inlier_matches)
        other = rec.images[other_id]
        for a, b in matches.reshape(-1, 2).tolist():
            if a in xyz or a >= len(points2D) or b >= other.num_points2D():
                continue
            p = other.point2D(b)
            if p.has_point3D():
                xy[a] = points2D[a].xy
                xyz[a] = rec.points3D[p.point3D_id].xyz
    return xy, xyz


@dataclass(kw_only=True)
class PoseSupport:
    """What the refined map says about the pose of one weak frame."""

    correspondences: int  # 2D-3D correspondences into the well-observed frames
    pose_inliers: int  # of them, reprojected within max_reproj_error by the frame's pose as it is
    pnp_inliers: int  # inliers of the best PnP pose (0: too few correspondences to try)
    pnp_pose: Any = None  # that pose (pycolmap.Rigid3d), None when PnP was not tried or failed
    #: whether the PnP pose keeps to the input trajectory (:meth:`SlamPath.keeps_to`); True without a path
    on_path: bool = True
    off_path: str = ""  # how far off it is, when not

    def refutes(self, min_inliers: int) -> bool:
        """Whether the map holds another pose for the frame: a PnP pose with at least ``min_inliers`` inliers
        that keeps to the input trajectory.  Fewer inliers (too few correspondences, or too few agreeing), or a
        pose that would jump off a path the frame's own pose follows (points seen from a turn in place were
        triangulated from the walks at another scale), neither confirm nor refute the frame's own pose."""
        return self.pnp_inliers >= min_inliers and self.on_path

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"correspondences": self.correspondences, "pose_inliers": self.pose_inliers,
                               "pnp_inliers": self.pnp_inliers}
        if not self.on_path:
            out["pnp_off_path"] = self.off_path
        return out


@dataclass(frozen=True, kw_only=True)
class SlamPath:
    """The input trajectory in frame order: a re-posed frame must not leave it further than its own pose does.

    A frame's pose is compared with the one its neighbours in the input predict (rotation slerped, centre
    interpolated by frame number; the one neighbour at an end): a new pose keeps to the path when it is off
    that prediction by at most ``max(own rotation offset, max_turn_deg)`` and ``max(own centre offset,
    max_steps x local step)``, the local step being the neighbours' distance per frame, at least
    ``floor`` of the mean step (as the break detector's floor)."""

    frames: np.ndarray  # (N,) frame indices, sorted
    R: np.ndarray  # (N, 3, 3) world-to-camera
    C: np.ndarray  # (N, 3) camera centres
    mean_step: float
    max_turn_deg: float = 1.0
    max_steps: float = 3.0
    floor: float = 0.05

    @classmethod
    def of(cls, poses: dict, index_of: dict[str, int]) -> "SlamPath":
        names = sorted(poses, key=lambda n: index_of[n])
        R = np.stack([poses[n].rotation.matrix() for n in names])
        t = np.stack([np.asarray(poses[n].translation, dtype=np.float64) for n in names])
        C = camera_centers(R, t)
        steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
        return cls(frames=np.array([index_of[n] for n in names]), R=R, C=C,
                   mean_step=float(steps.mean()) if len(steps) else 0.0)

    def _prediction(self, frame: int) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Rotation, centre and local step the neighbours of ``frame`` predict; None without neighbours."""
        from scipy.spatial.transform import Rotation, Slerp

        k = int(np.searchsorted(self.frames, frame))
        lo = k - 1
        hi = k + 1 if k < len(self.frames) and self.frames[k] == frame else k
        if lo < 0 and hi >= len(self.frames):
            return None
        if lo < 0 or hi >= len(self.frames):
            j = hi if lo < 0 else lo
            return self.R[j], self.C[j], 0.0
        w = (frame - self.frames[lo]) / (self.frames[hi] - self.frames[lo])
        R = Slerp([0.0, 1.0], Rotation.from_matrix(self.R[[lo, hi]]))([w]).as_matrix()[0]
        C = (1 - w) * self.C[lo] + w * self.C[hi]
        return R, C, float(np.linalg.norm(self.C[hi] - self.C[lo]) / (self.frames[hi] - self.frames[lo]))

    def keeps_to(self, frame: int, old: Any, new: Any) -> tuple[bool, str]:
        """Whether pose ``new`` (pycolmap.Rigid3d) of ``frame`` keeps to the path as well as ``old`` does;
        and, when not, how far off it is."""
        pred = self._prediction(frame)
        if pred is None:
            return True, ""
        R_pred, C_pred, step = pred

        def offsets(pose) -> tuple[float, float]:
            R = pose.rotation.matrix()
            C = camera_centers(R[None], np.asarray(pose.translation, dtype=np.float64)[None])[0]
            return float(np.degrees(rotation_angle((R @ R_pred.T)[None])[0])), float(np.linalg.norm(C - C_pred))

        (a_old, d_old), (a_new, d_new) = offsets(old), offsets(new)
        local = max(step, self.floor * self.mean_step)
        if a_new <= max(a_old, self.max_turn_deg) and d_new <= max(d_old, self.max_steps * local):
            return True, ""
        return False, (f"{a_new:.2f} deg and {d_new / local:.1f} local steps off the path its neighbours "
                       f"predict (its own pose: {a_old:.2f} deg, {d_old / local:.1f})")


def _pose_support(rec, db, image, strong: list[int], cfg: RefineConfig, path: SlamPath | None = None,
                  frame: int = -1) -> PoseSupport:
    """:class:`PoseSupport` of ``image`` (sequence frame ``frame``): its correspondences into the ``strong``
    images, how many its current pose explains, and the best PnP pose on them (LO-RANSAC at
    ``max_reproj_error``, the camera held), checked against the input ``path`` when given."""
    import pycolmap

    xy, xyz = _correspondences(rec, db, image, strong)
    if not xyz:
        return PoseSupport(correspondences=0, pose_inliers=0, pnp_inliers=0)
    keys = list(xyz)
    points2D = np.array([xy[k] for k in keys], dtype=np.float64)
    points3D = np.array([xyz[k] for k in keys], dtype=np.float64)
    projected = image.camera.img_from_cam(image.cam_from_world() * points3D)
    error = np.linalg.norm(projected - points2D, axis=1)
    pose_inliers = int(np.sum(np.nan_to_num(error, nan=np.inf) <= cfg.max_reproj_error))
    if len(keys) < _min_correspondences(cfg):
        return PoseSupport(correspondences=len(keys), pose_inliers=pose_inliers, pnp_inliers=0)
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.estimate_focal_length = False
    estimation.ransac.max_error = cfg.max_reproj_error
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    refinement.refine_focal_length = False
    refinement.refine_extra_params = False
    answer = pycolmap.estimate_and_refine_absolute_pose(points2D, points3D, image.camera, estimation, refinement)
    if not answer:
        return PoseSupport(correspondences=len(keys), pose_inliers=pose_inliers, pnp_inliers=0)
    on_path, off_path = (path.keeps_to(frame, image.cam_from_world(), answer["cam_from_world"]) if path is not None
                         else (True, ""))
    return PoseSupport(correspondences=len(keys), pose_inliers=pose_inliers, pnp_inliers=int(answer["num_inliers"]),
                       pnp_pose=answer["cam_from_world"], on_path=on_path, off_path=off_path)


def _min_correspondences(cfg: RefineConfig) -> int:
    """Correspondences below which the refined map cannot check a weak frame's pose at all."""
    return max(cfg.min_observations, 6)


def _weak_and_strong(rec, cfg: RefineConfig) -> tuple[list, list[int]]:
    """Registered images under ``min_observations`` triangulated observations, and the ids of the others."""
    images = registered(rec)
    weak = [im for im in images if im.num_points3D < cfg.min_observations]
    strong = [im.image_id for im in images if im.num_points3D >= cfg.min_observations]
    return weak, strong


def unverifiable(rec, database: Path, cfg: RefineConfig, keypoints: dict[str, int],
                  pair_counts: dict[str, int], index_of: dict[str, int], path: SlamPath) -> dict[str, PoseSupport]:
    """Weak registered images (under ``min_observations``) with features and verified pairs whose pose the
    refined map can neither confirm nor refute (:meth:`PoseSupport.refutes`); name -> support (see
    ``keep_unverified``).  A featureless or unmatched frame is not among them: it is lost."""
    import pycolmap

    weak, strong = _weak_and_strong(rec, cfg)
    weak = [im for im in weak if keypoints.get(im.name, 0) > 0 and pair_counts.get(im.name, 0) > 0]
    if not weak or not cfg.keep_unverified:
        return {}
    out = {}
    with pycolmap.Database.open(database) as db:
        for image in weak:
            support = _pose_support(rec, db, image, strong, cfg, path, index_of[image.name])
            if not support.refutes(cfg.min_observations):
                out[image.name] = support
    return out


def _resect_weak(rec, database: Path, cfg: RefineConfig, index_of: dict[str, int], path: SlamPath) -> dict[str, Any]:
    """Re-pose every registered image of ``rec`` with fewer than ``min_observations`` triangulated observations
    by PnP on its 2D-3D correspondences (:func:`_pose_support`) when the PnP pose has at least
    ``min_observations`` inliers and keeps to the input ``path``.  Poses are changed in place; returns what
    was done."""
    import pycolmap

    weak, strong = _weak_and_strong(rec, cfg)
    weak.sort(key=lambda im: index_of[im.name])
    info: dict[str, Any] = {"weak": [index_of[im.name] for im in weak], "resected": [], "failed": {}}
    if not weak:
        return info
    with pycolmap.Database.open(database) as db:
        for image in weak:
            frame = index_of[image.name]
            support = _pose_support(rec, db, image, strong, cfg, path, frame)
            if support.correspondences < _min_correspondences(cfg):
                info["failed"][frame] = f"{support.correspondences} 2D-3D correspondences"
                continue
            if not support.refutes(cfg.min_observations):
                info["failed"][frame] = (f"PnP: {support.pnp_inliers} inliers of {support.correspondences} 2D-3D "
                                         f"correspondences (the frame's own pose: {support.pose_inliers})"
                                         + (f"; its pose {support.off_path}" if not support.on_path else ""))
                continue
            old = image.cam_from_world()
            new = support.pnp_pose
            rec.frame(image.frame_id).set_cam_from_world(image.camera_id, new)
            angle = float(np.degrees(rotation_angle(new.rotation.matrix() @ old.rotation.matrix().T)[0]))
            moved = float(np.linalg.norm(np.asarray(new.inverse().translation) - np.asarray(old.inverse().translation)))
            info["resected"].append({"frame": frame, "correspondences": support.correspondences,
                                     "inliers": support.pnp_inliers, "pose_inliers_before": support.pose_inliers,
                                     "rotation_change_deg": angle, "position_change": moved})
    return info


def rescue_weak(rec, database: Path, image_root: Path, sparse: Path, cfg: RefineConfig, seed: int,
                 index_of: dict[str, int], log: ColmapLog, records: list, path: SlamPath, passes: int = 3) -> Any:
    """:func:`_resect_weak`, then (when a pose changed) the tracks triangulated again with every pose fixed,
    keeping the points already there; repeated while frames are weak (the re-triangulation's bundle adjustment
    and filtering can leave another frame under ``min_observations``),
    at most ``passes`` times.  ``records`` gets one summary per pass.  Returns the reconstruction to go on with."""
    import pycolmap

    if not cfg.resect_weak:
        return rec
    for k in range(passes):
        info = _resect_weak(rec, database, cfg, index_of, path)
        if not info["weak"]:
            break
        records.append({"pass": k + 1, **info})
        if not info["resected"]:
            break
        with log.capture("triangulate after resection"):
            rec = pycolmap.triangulate_points(rec, database, image_root, sparse, clear_points=False,
                                              options=triangulation_options(cfg, seed),
                                              refine_intrinsics=cfg.refine_focal)
        records[-1]["observations_after"] = {index_of[im.name]: int(im.num_points3D) for im in registered(rec)
                                             if index_of[im.name] in info["weak"]}
    return rec
