"""Post-refinement of a finished SLAM model (paper Sec. III-D), through pycolmap.

Steps, each timed as a :class:`wildbench.core.timing.StageTiming`:

1. ``extract``: SIFT on every registered frame of the model, through the
   baselines' shared extraction (:func:`reconstructors.colmap.common.extract`),
   into a new database in ``workdir``; the database camera has the model's
   camera model.
2. ``match``: the pairs the SLAM poses say overlap (``pairs``), plus the
   SLAM's accepted loop pairs, matched by the shared matching
   (:func:`reconstructors.colmap.common.match`, ``extra_pairs``); no retrieval.
   Matches are verified by the SLAM poses (the epipolar distance,
   :mod:`reconstructors.refine.pose_verify`; ``verify``, by default when the
   poses stay fixed) or by COLMAP's RANSAC.
3. ``triangulate``: the SLAM poses are copied into a new reconstruction whose
   camera and image ids are the database's (images are mapped by name), and
   ``pycolmap.triangulate_points(clear_points=True, refine_intrinsics=True)``
   re-triangulates every track with the poses held fixed while bundle
   adjustment refines the shared focal length (and, with
   ``refine_extra_params``, the distortion; never the principal point;
   with ``refine_focal`` off the camera is held as given).
   Fixed poses cannot correct a focal error the SLAM poses absorbed (a turn
   seen with a too-long focal is tracked as a smaller rotation, which the
   re-triangulation then confirms); ``ba`` reduces it.
4. ``ba`` (``mode="ba"`` only, the paper's optional ``ba_adjuster``): a full
   bundle adjustment of poses, points and the shared focal length with a
   robust loss and COLMAP's gauge fixing, then observations reprojecting
   further than ``max_reproj_error`` are removed; ``ba_rounds`` (2) rounds,
   each after the first re-triangulating every track from the adjusted poses.
   The gauge is the SLAM's: frames are grouped into parts linked by at least
   ``ba_min_shared_points`` common 3D points, the first frame of every part
   stays at its SLAM pose, and every camera centre has a position prior at
   its SLAM position (std ``ba_position_prior`` median steps); without them
   pycolmap's BA lets the model shrink and parts joined only through sharp
   turns rotate and scale apart.  The result is finally mapped into the SLAM's
   frame by the similarity that best fits the input poses
   (``details.ba.anchor_to_input``, near identity with the priors).

With ``single_focal`` (default) a PINHOLE camera with ``fx = fy`` is refined
with one focal length (as SIMPLE_PINHOLE) and handed back as PINHOLE.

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

``mode="off"`` validates the input and returns a copy of it unchanged.

Seeds and determinism: the run's seed goes into COLMAP's global PRNG, the
RANSAC of the two-view verification and the triangulator; with
``threads=1`` every stage runs single-threaded and repeats exactly, with more
threads COLMAP's matching is not deterministic between identical runs.
"""

from __future__ import annotations

import functools
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Literal

import cv2  # noqa: F401  - load before pycolmap (see reconstructors.colmap.common)
import numpy as np

from reconstructors.base import ReconstructionFailed, ReconstructorConfig
from reconstructors.refine.pairs import covisible_pairs, pair_gaps
from reconstructors.refine.pose_verify import verify_pairs_with_poses
from reconstructors.colmap.common import (ColmapLog, SfmConfig, _seed, extract, match, pycolmap_version,
                                          verified_pairs)
from wildbench.core.colmap_model import build_reconstruction, camera_to_intrinsics, image_name
from wildbench.core.config import help_text as _help
from wildbench.core.errors import InputError
from wildbench.core.geometry import camera_centers, rotation_angle
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import CAMERA_MODELS, Intrinsics, Sequence
from wildbench.core.timing import StageTiming, Stopwatch

RefineMode = Literal["off", "triangulate", "ba"]
REFINE_MODES: tuple[str, ...] = ("off", "triangulate", "ba")
BaLoss = Literal["trivial", "soft_l1", "cauchy", "huber"]
PairSelection = Literal["sequential", "covisible"]
PAIR_SELECTIONS = ("sequential", "covisible")
PairVerification = Literal["auto", "poses", "ransac"]
PAIR_VERIFICATIONS = ("auto", "poses", "ransac")


@dataclass(kw_only=True)
class RefineConfig(ReconstructorConfig):
    """Options of the post-refinement; the defaults follow the paper (re-triangulation refining the focal)."""

    mode: RefineMode = field(default="triangulate", metadata=_help(
        "off: return the model unchanged; triangulate: re-triangulate with the SLAM poses fixed, refining the "
        "shared focal length (the paper's default); ba: then a full bundle adjustment of poses, points and focal"))
    pairs: PairSelection = field(default="covisible", metadata=_help(
        "which frame pairs are matched: covisible (default): the pairs the SLAM poses and scene depths say "
        "overlap, at gaps 1..pairs_near then growing by pairs_growth up to pairs_window frames "
        "(reconstructors/refine/pairs.py; sequential when the caller gives no scene depth); sequential: each "
        "frame with the next `overlap` frames"))
    overlap: int = field(default=20, metadata=_help(
        "sequential matching: each frame is matched with this many frames before and after it"))
    pairs_near: int = field(default=3, metadata=_help("covisible pairs: consecutive gaps always tried"))
    pairs_growth: float = field(default=1.5, metadata=_help(
        "covisible pairs: factor between the gaps tried after pairs_near"))
    pairs_window: int = field(default=60, metadata=_help("covisible pairs: the largest frame gap tried"))
    pairs_min_overlap: float = field(default=0.3, metadata=_help(
        "covisible pairs: share of each view the other must see (at the scene depth) for a pair beyond the "
        "next frame"))
    min_observations: int = field(default=15, metadata=_help(
        "a frame with fewer triangulated observations after refinement is deregistered and reported as lost"))
    keep_unverified: bool = field(default=True, metadata=_help(
        "a frame left under min_observations whose 2D-3D correspondences into the well-observed frames give no "
        "PnP pose with min_observations inliers cannot be checked by the refined map (pure rotation: nothing to "
        "triangulate from its position, and the points it sees were triangulated from elsewhere): it keeps its "
        "SLAM pose and is listed in details.unverified with its support (default true); false: lost"))
    resect_weak: bool = field(default=True, metadata=_help(
        "a frame left with fewer than min_observations triangulated observations is first re-posed by PnP on its "
        "2D-3D matches to the refined map (verified matches into the well-observed frames) and the tracks are "
        "re-triangulated; only a frame that still has too few is deregistered.  A PnP pose further off the path "
        "its neighbours predict than the frame's own pose (by more than 1 deg and 3 local steps) is not taken: "
        "it neither re-poses nor refutes the frame.  false: deregister at once"))
    max_num_features: int = field(default=8192, metadata=_help("SIFT features per image (COLMAP's default)"))
    first_octave: int = field(default=0, metadata=_help(
        "SIFT's first octave: 0 (default) starts at the image's own size, -1 (COLMAP's default) doubles it first "
        "(about 3x the keypoints at 4x the extraction cost, and far dearer matching); see double_below"))
    double_below: int = field(default=288, metadata=_help(
        "images whose shorter side (as extracted) is below this many pixels are doubled first (first octave -1) "
        "whatever first_octave says: small frames have too few keypoints at their own size (default 288, the "
        "loop verification's min_side; 0 = never)"))
    max_image_size: int = field(default=0, metadata=_help(
        "longest image side for SIFT extraction, 0 = the sequence's size"))
    threads: int = field(default=-1, metadata=_help(
        "threads for every stage, -1 = all cores; 1 makes the refinement repeatable for a given seed"))
    use_masks: bool = field(default=True, metadata=_help("ignore features outside the sequence's masks/ if present"))
    verify: PairVerification = field(default="auto", metadata=_help(
        "how matched pairs are verified: poses: each match must agree with the SLAM poses to within "
        "verify_max_error (Sampson distance; reconstructors/refine/pose_verify.py), pairs that fail go to "
        "RANSAC; ransac: COLMAP's two-view geometry estimation for every pair, blind to the poses; auto "
        "(default): poses for mode=triangulate (the poses are held fixed anyway), ransac for mode=ba (matches "
        "kept for agreeing with poses that a wrong focal bent could not then correct them)"))
    verify_max_error: float = field(default=4.0, metadata=_help(
        "verify=poses: largest distance (pixels) of a match to the epipolar geometry of the two SLAM poses "
        "(COLMAP's RANSAC threshold is also 4)"))
    min_num_inliers: int = field(default=15, metadata=_help("two-view geometry: inliers for a verified pair"))
    max_H_inlier_ratio: float = field(default=0.95, metadata=_help(
        "two-view geometry: above this H/F inlier ratio a pair counts as planar (as the colmap baseline)"))
    single_focal: bool = field(default=True, metadata=_help(
        "a PINHOLE camera with fx = fy is refined with one focal length (as SIMPLE_PINHOLE) and returned as PINHOLE "
        "with fx = fy; false: fx and fy are refined separately"))
    refine_focal: bool = field(default=True, metadata=_help(
        "refine the camera (focal length and distortion) in the re-triangulation and BA; false holds it as "
        "given, e.g. known intrinsics (wildslam's refine_focal=auto does so)"))
    refine_extra_params: bool = field(default=True, metadata=_help(
        "also refine the camera's distortion parameters (none for PINHOLE models); the principal point stays"))
    ba_max_iterations: int = field(default=100, metadata=_help("full BA: Levenberg-Marquardt iterations (Ceres)"))
    ba_rounds: int = field(default=2, metadata=_help(
        "full BA: rounds of bundle adjustment; every round after the first re-triangulates all tracks from the "
        "adjusted poses first (COLMAP's mapper iterates the same way)"))
    ba_position_prior: float = field(default=1.0, metadata=_help(
        "full BA: standard deviation of a prior tying every camera centre to its SLAM position, in median SLAM "
        "steps between consecutive frames (default 1); 0 = no prior, and model parts joined by few tracks then "
        "drift apart in scale"))
    ba_min_shared_points: int = field(default=20, metadata=_help(
        "full BA: frames sharing fewer 3D points than this are not linked; every part of the model linked this "
        "way keeps its first frame at the SLAM pose, so a part joined to the rest by few tracks (e.g. after a "
        "sharp turn) cannot rotate away"))
    ba_loss: BaLoss = field(default="soft_l1", metadata=_help(
        "full BA: robust loss on reprojection errors, scale 1 px"))
    max_reproj_error: float = field(default=4.0, metadata=_help(
        "full BA: observations reprojecting further than this (px) afterwards are removed (COLMAP's 4 px)"))
    match_chunk: int = field(default=400, metadata=_help("pairs per matching call (progress granularity)"))

    def __post_init__(self) -> None:
        if self.mode not in REFINE_MODES:
            raise ValueError(f"mode={self.mode!r} must be one of {', '.join(REFINE_MODES)}")
        if self.overlap < 1:
            raise ValueError(f"overlap={self.overlap} must be positive")
        if self.first_octave < -1:
            raise ValueError(f"first_octave={self.first_octave} must be >= -1")
        if self.double_below < 0:
            raise ValueError(f"double_below={self.double_below} must be >= 0")
        if self.pairs not in PAIR_SELECTIONS:
            raise ValueError(f"pairs={self.pairs!r} must be one of {', '.join(PAIR_SELECTIONS)}")
        if self.pairs_near < 1 or self.pairs_window < 1 or self.pairs_growth <= 1.0:
            raise ValueError("pairs_near and pairs_window must be positive and pairs_growth > 1")
        if self.verify not in PAIR_VERIFICATIONS:
            raise ValueError(f"verify={self.verify!r} must be one of {', '.join(PAIR_VERIFICATIONS)}")
        if not self.verify_max_error > 0:
            raise ValueError(f"verify_max_error={self.verify_max_error} must be positive")
        if not 0.0 <= self.pairs_min_overlap <= 1.0:
            raise ValueError(f"pairs_min_overlap={self.pairs_min_overlap} must be in [0, 1]")
        if self.min_observations < 0:
            raise ValueError(f"min_observations={self.min_observations} must be >= 0")
        if self.threads == 0 or self.threads < -1:
            raise ValueError(f"threads={self.threads} must be -1 (all cores) or positive")
        if self.max_num_features < 1 or self.ba_max_iterations < 1 or self.ba_rounds < 1 or self.match_chunk < 1:
            raise ValueError("max_num_features, ba_max_iterations, ba_rounds and match_chunk must be positive")
        if self.max_image_size < 0 or self.min_num_inliers < 1:
            raise ValueError("max_image_size must be >= 0 and min_num_inliers positive")
        if not 0.0 < self.max_H_inlier_ratio <= 1.0:
            raise ValueError(f"max_H_inlier_ratio={self.max_H_inlier_ratio} must be in (0, 1]")
        if self.ba_min_shared_points < 1:
            raise ValueError(f"ba_min_shared_points={self.ba_min_shared_points} must be positive")
        if self.ba_position_prior < 0:
            raise ValueError(f"ba_position_prior={self.ba_position_prior} must be >= 0")
        if self.max_reproj_error <= 0:
            raise ValueError(f"max_reproj_error={self.max_reproj_error} must be positive")

    @property
    def verify_by_poses(self) -> bool:
        """Whether matches are verified by the SLAM poses (``verify``, ``auto`` resolved by ``mode``)."""
        return self.verify == "poses" or (self.verify == "auto" and self.mode == "triangulate")

    @property
    def refine_distortion(self) -> bool:
        """Whether the distortion parameters are refined: the camera is refined and ``refine_extra_params``."""
        return self.refine_focal and self.refine_extra_params

    def octave_for(self, width: int, height: int) -> int:
        """The SIFT first octave for frames of ``width`` x ``height`` (``first_octave``, ``double_below``)."""
        longest = max(width, height)
        scale = min(1.0, self.max_image_size / longest) if self.max_image_size > 0 else 1.0
        return -1 if min(width, height) * scale < self.double_below else self.first_octave

    def sfm_config(self, camera_model: str, size: tuple[int, int] | None = None) -> SfmConfig:
        """The shared extraction/matching options for a camera of ``camera_model`` on frames of ``size``
        (width, height; ``first_octave`` as given when None), no retrieval."""
        return SfmConfig(max_image_size=self.max_image_size, threads=self.threads,
                         camera_model=camera_model,  # type: ignore[arg-type]
                         known_intrinsics=False, use_masks=self.use_masks, max_num_features=self.max_num_features,
                         first_octave=self.first_octave if size is None else self.octave_for(*size),
                         overlap=self.overlap, quadratic_overlap=False, loop_candidates=0,
                         max_H_inlier_ratio=self.max_H_inlier_ratio, min_num_inliers=self.min_num_inliers,
                         match_chunk=self.match_chunk)


@dataclass(kw_only=True)
class LostFrame:
    """A frame that was registered in the input but not after refinement."""

    frame_index: int
    name: str
    stage: str  # extract | triangulate | ba: where it was lost
    reason: str
    keypoints: int = 0
    observations: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"frame_index": self.frame_index, "name": self.name, "stage": self.stage, "reason": self.reason,
                "keypoints": self.keypoints, "observations": self.observations}


@dataclass(kw_only=True)
class RefineResult:
    """What :func:`refine_reconstruction` returns.

    ``reconstruction`` is a new ``pycolmap.Reconstruction`` (the input is not modified): image names as in
    the input, image and camera ids those of the refinement's database, lost frames present but unregistered.
    """

    reconstruction: Any  # pycolmap.Reconstruction
    mode: str
    focal_before: float
    focal_after: float
    camera_before: dict[str, Any]
    camera_after: dict[str, Any]
    registered_before: int
    registered_after: int
    lost: list[LostFrame]
    stages: list[StageTiming]
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def lost_frames(self) -> list[int]:
        """Frame indices of the lost frames, sorted."""
        return sorted(f.frame_index for f in self.lost)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for ``result.json`` (everything but the reconstruction itself)."""
        change = (self.focal_after - self.focal_before) / self.focal_before if self.focal_before else 0.0
        return {
            "mode": self.mode,
            "focal_before": self.focal_before,
            "focal_after": self.focal_after,
            "focal_change_rel": change,
            "camera_before": self.camera_before,
            "camera_after": self.camera_after,
            "registered_before": self.registered_before,
            "registered_after": self.registered_after,
            "n_lost": len(self.lost),
            "lost": [f.to_dict() for f in self.lost],
            "stages": [{"name": s.name, "wall_s": s.wall_s, "cpu_s": s.cpu_s} for s in self.stages],
            "details": self.details,
        }


def _camera_dict(camera) -> dict[str, Any]:
    return {"model": camera.model.name, "width": int(camera.width), "height": int(camera.height),
            "params": [float(p) for p in camera.params]}


def _work_intrinsics(camera, single_focal: bool) -> Intrinsics:
    """The camera the refinement works with: ``camera``, or one shared focal for a square-pixel PINHOLE."""
    intrinsics = camera_to_intrinsics(camera)
    fx, fy, cx, cy = (intrinsics.params + (0.0,) * 4)[:4]
    if single_focal and intrinsics.model == "PINHOLE" and abs(fx - fy) <= 1e-9 * max(abs(fx), abs(fy)):
        return Intrinsics(model="SIMPLE_PINHOLE", width=intrinsics.width, height=intrinsics.height,
                          params=(fx, cx, cy))
    return intrinsics


def _restore_model(rec, model: str) -> None:
    """Write a SIMPLE_PINHOLE working camera back as the input's PINHOLE (fx = fy)."""
    import pycolmap

    for camera in rec.cameras.values():
        if model == "PINHOLE" and camera.model.name == "SIMPLE_PINHOLE":
            f, cx, cy = (float(v) for v in camera.params)
            camera.model = pycolmap.CameraModelId.PINHOLE
            camera.params = [f, f, cx, cy]


def _registered(rec) -> list:
    return [image for image in rec.images.values() if image.has_pose]


def _select_pairs(cfg: RefineConfig, kept: list[str], index_of: dict[str, int], poses: dict, camera,
                  scene_depth: "dict[int, float] | None") -> tuple[set[tuple[int, int]] | None, dict[str, Any]]:
    """The pairs to match (indices into ``kept``; None: the sequential window) and how they were chosen."""
    if cfg.pairs == "sequential":
        return None, {"method": "sequential", "overlap": cfg.overlap}
    depth = np.array([(scene_depth or {}).get(index_of[n], np.nan) for n in kept], dtype=np.float64)
    if not np.isfinite(depth).any() or np.nanmedian(depth) <= 0:
        return None, {"method": "sequential", "overlap": cfg.overlap,
                      "reason": "covisible pairs asked for, but no scene depth was given"}
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nanmedian(depth[depth > 0]))
    R = np.stack([poses[n].rotation.matrix() for n in kept])
    t = np.stack([np.asarray(poses[n].translation) for n in kept])
    K = camera_to_intrinsics(camera).K()
    pairs, counts = covisible_pairs(R, t, K, int(camera.width), int(camera.height), depth, near=cfg.pairs_near,
                                    growth=cfg.pairs_growth, window=cfg.pairs_window,
                                    min_overlap=cfg.pairs_min_overlap)
    return pairs, {"method": "covisible", "gaps": pair_gaps(cfg.pairs_near, cfg.pairs_growth,
                                                             cfg.pairs_window).tolist(), **counts}


def _check_input(sequence: Sequence, rec, loop_pairs: Iterable[tuple[int, int]]
                 ) -> tuple[list[int], Any, list[tuple[int, int]]]:
    """Registered frame indices (sorted), the one shared camera, and the loop pairs; InputError if bad."""
    images = _registered(rec)
    if not images:
        raise InputError(None, "post-refinement: the reconstruction has no registered images")
    index_of = {image_name(sequence, i): i for i in range(len(sequence))}
    unknown = sorted(im.name for im in images if im.name not in index_of)
    if unknown:
        raise InputError(sequence.root, f"post-refinement: {len(unknown)} registered image(s) of the reconstruction "
                                        f"are not frames of this sequence, first {unknown[0]!r}")
    camera_ids = sorted({im.camera_id for im in images})
    if len(camera_ids) != 1:
        raise InputError(None, f"post-refinement needs one camera shared by all frames, the reconstruction's "
                               f"images use {len(camera_ids)} cameras ({camera_ids})")
    camera = rec.cameras[camera_ids[0]]
    if camera.model.name not in CAMERA_MODELS:
        raise InputError(None, f"post-refinement: camera model {camera.model.name} is not one of "
                               f"{', '.join(CAMERA_MODELS)}")
    if (int(camera.width), int(camera.height)) != (sequence.width, sequence.height):
        raise InputError(sequence.root, f"post-refinement: the reconstruction's camera is {camera.width}x"
                                        f"{camera.height}, the sequence's frames {sequence.width}x{sequence.height}")
    pairs = []
    for pair in loop_pairs:
        i, j = (int(v) for v in pair)
        if not (0 <= i < len(sequence) and 0 <= j < len(sequence)) or i == j:
            raise InputError(None, f"post-refinement: loop pair ({i}, {j}) is not a pair of two frames of the "
                                   f"{len(sequence)}-frame sequence")
        pairs.append((i, j))
    return sorted(index_of[im.name] for im in images), camera, pairs


def _observations(rec) -> dict[str, int]:
    """Triangulated observations per registered image name."""
    return {im.name: int(im.num_points3D) for im in _registered(rec)}


def _deregister_weak(rec, cfg: RefineConfig, stage: str, index_of: dict[str, int], keypoints: dict[str, int],
                     pair_counts: dict[str, int], keep: dict[str, int] | None = None) -> list[LostFrame]:
    """Deregister the registered images with fewer than ``min_observations`` points, except those in ``keep``
    (:func:`_unverifiable`); the lost frames."""
    lost = []
    for image in sorted(_registered(rec), key=lambda im: index_of[im.name]):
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
    registered = _registered(rec)
    weak = [im for im in registered if im.num_points3D < cfg.min_observations]
    strong = [im.image_id for im in registered if im.num_points3D >= cfg.min_observations]
    return weak, strong


def _unverifiable(rec, database: Path, cfg: RefineConfig, keypoints: dict[str, int],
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


def _rescue_weak(rec, database: Path, image_root: Path, sparse: Path, cfg: RefineConfig, seed: int,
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
                                              options=_triangulation_options(cfg, seed),
                                              refine_intrinsics=cfg.refine_focal)
        records[-1]["observations_after"] = {index_of[im.name]: int(im.num_points3D) for im in _registered(rec)
                                             if index_of[im.name] in info["weak"]}
    return rec


def _anchor_to(rec, reference_poses: dict) -> dict[str, float]:
    """Map ``rec`` into the frame of ``reference_poses`` (name -> cam_from_world) by the similarity that best
    fits them: rotation from the camera orientations (chordal mean, well posed on straight paths where the
    centres alone leave the roll about the path free), then scale and shift from the centres."""
    import pycolmap

    images = [im for im in _registered(rec) if im.name in reference_poses]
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


def _median_step(reference_poses: dict, names: list[str]) -> float:
    """Median distance between consecutive camera centres (names in frame order); 1 when the camera is still."""
    C = np.stack([reference_poses[n].inverse().translation for n in names]) if names else np.zeros((0, 3))
    steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
    step = float(np.median(steps)) if len(steps) else 0.0
    return step if step > 1e-12 else (float(steps.mean()) if len(steps) and steps.mean() > 1e-12 else 1.0)


def _linked_parts(rec, min_shared: int, order: dict[str, int]) -> list[list]:
    """Registered images grouped into parts linked by pairs sharing at least ``min_shared`` 3D points, each
    part in frame order (``order``: name -> frame index)."""
    from collections import Counter
    from itertools import combinations

    images = sorted(_registered(rec), key=lambda im: order[im.name])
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


def _bundle_adjust(rec, cfg: RefineConfig, reference_poses: dict, sigma: float,
                   order: dict[str, int]) -> dict[str, Any]:
    """Full BA of ``rec``: the first frame of every linked part (:func:`_linked_parts`) stays at its SLAM
    pose; with ``sigma > 0`` every camera centre also has a position prior (std ``sigma``) at its SLAM
    position, which holds the scale of every part."""
    import pycolmap

    options = _ba_options(cfg)
    config = pycolmap.BundleAdjustmentConfig()
    parts = _linked_parts(rec, cfg.ba_min_shared_points, order)
    for image in _registered(rec):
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
    for image in _registered(rec):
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


def _ba_options(cfg: RefineConfig):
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


def _triangulation_options(cfg: RefineConfig, seed: int):
    import pycolmap

    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = cfg.threads
    options.random_seed = _seed(seed)
    options.mapper.random_seed = _seed(seed)
    options.triangulation.random_seed = _seed(seed)
    options.min_num_matches = cfg.min_num_inliers
    options.ba_refine_focal_length = cfg.refine_focal
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = cfg.refine_distortion
    options.ba_use_gpu = False
    options.extract_colors = False
    return options


def refine_reconstruction(sequence: Sequence, reconstruction, workdir: str | Path, *,
                          loop_pairs: Iterable[tuple[int, int]] = (), config: RefineConfig | None = None,
                          seed: int = 0, progress: Progress = null_progress,
                          keep_mask: "Callable[[int], np.ndarray | None] | None" = None,
                          scene_depth: "dict[int, float] | None" = None) -> RefineResult:
    """Post-refine a SLAM model of ``sequence`` (see the module docs).

    ``reconstruction``: a ``pycolmap.Reconstruction`` with the SLAM poses and one camera shared by every
    registered image, named as :func:`wildbench.core.colmap_model.image_name` names frames (e.g. built with
    :func:`wildbench.core.colmap_model.build_reconstruction`); it is not modified.  ``loop_pairs``: frame-index
    pairs of accepted loops, matched besides the sequential pairs (pairs with a frame outside the model
    are skipped and counted).  ``keep_mask(frame)``: keep-masks for feature extraction (the run's own masks,
    e.g. classical ones) instead of the sequence's masks/.  ``scene_depth``: frame index -> the scene's
    depth seen from that frame in the reconstruction's units (e.g. the SLAM's median patch depth), for the
    ``covisible`` pair selection.  ``workdir``: scratch folder (``database.db``, ``refine.log``, ``sparse/``;
    an old database there is replaced).  Bad input raises :class:`wildbench.core.errors.InputError`; a
    refinement that cannot triangulate anything raises :class:`ReconstructionFailed`.
    """
    import pycolmap

    cfg = config if config is not None else RefineConfig()
    frames, camera, pairs = _check_input(sequence, reconstruction, loop_pairs)
    timer = Stopwatch()
    names = [image_name(sequence, i) for i in frames]
    index_of = {name: i for name, i in zip(names, frames)}
    before = _camera_dict(camera)
    focal_before = float(camera.mean_focal_length())
    details: dict[str, Any] = {"pycolmap_version": pycolmap_version(), "seed": seed, "config": cfg.to_dict(),
                               "deterministic": cfg.threads == 1}

    def result(rec, lost: list[LostFrame]) -> RefineResult:
        cam = next(iter(rec.cameras.values()))
        return RefineResult(reconstruction=rec, mode=cfg.mode, focal_before=focal_before,
                            focal_after=float(cam.mean_focal_length()), camera_before=before,
                            camera_after=_camera_dict(cam), registered_before=len(frames),
                            registered_after=int(rec.num_reg_images()), lost=lost, stages=timer.stages,
                            details=details)

    if cfg.mode == "off":
        return result(pycolmap.Reconstruction(reconstruction), [])

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for stale in ("database.db", "database.db-wal", "database.db-shm"):
        (workdir / stale).unlink(missing_ok=True)
    log = ColmapLog(workdir / "refine.log")
    details["log"] = str(log.path)
    pycolmap.set_random_seed(_seed(seed))
    working = _work_intrinsics(camera, cfg.single_focal)
    details["working_camera_model"] = working.model
    sfm = cfg.sfm_config(working.model, (sequence.width, sequence.height))
    details["first_octave"] = sfm.first_octave

    with timer.stage("extract"):
        database, extraction = extract(sequence, workdir, sfm, seed, progress, log, image_names=names,
                                       keep_mask=keep_mask)
    with pycolmap.Database.open(database) as db:
        id_of = {im.name: int(im.image_id) for im in db.read_all_images()}
        db_cameras = db.read_all_cameras()
        keypoints = {name: int(db.num_keypoints_for_image(id_of[name])) for name in names if name in id_of}
    details["keypoints_per_image"] = extraction["keypoints_per_image"]
    lost: list[LostFrame] = [LostFrame(frame_index=index_of[n], name=n, stage="extract",
                                       reason="COLMAP could not read the image") for n in names if n not in id_of]
    kept = [n for n in names if n in id_of]
    if len(db_cameras) != 1 or int(db_cameras[0].camera_id) != 1:
        raise RuntimeError(f"expected one database camera with id 1, found {[c.camera_id for c in db_cameras]}")
    if not kept or max(keypoints.values()) == 0:
        raise ReconstructionFailed("post-refinement: no SIFT features in any frame, nothing to triangulate",
                                   details=details, stages=timer.stages)

    position = {index_of[n]: k for k, n in enumerate(kept)}
    extra = [(position[i], position[j]) for i, j in pairs if i in position and j in position]
    details["loop_pairs"] = {"given": len(pairs), "used": len(extra), "skipped_outside_model": len(pairs) - len(extra)}
    image_ids = [id_of[n] for n in kept]
    poses = {im.name: im.cam_from_world() for im in _registered(reconstruction)}
    base_pairs, details["pair_selection"] = _select_pairs(cfg, kept, index_of, poses, camera, scene_depth)
    verifier = None
    if cfg.verify_by_poses:
        verifier = functools.partial(verify_pairs_with_poses, poses={id_of[n]: poses[n] for n in kept},
                                     K=camera.calibration_matrix(), max_error=cfg.verify_max_error,
                                     min_inliers=cfg.min_num_inliers)
    with timer.stage("match"):
        matching = match(database, kept, image_ids, sfm, seed, progress, log, workdir, extra_pairs=extra,
                         base_pairs=base_pairs, verifier=verifier)
    details["verification"] = matching["verification_options"]
    details["pairs"] = matching["pairs"]
    details["two_view_configurations"] = matching["two_view_configurations"]
    verified, _ = verified_pairs(database, image_ids, cfg.min_num_inliers)
    pair_counts: dict[str, int] = {}
    for i, j in verified:
        pair_counts[kept[i]] = pair_counts.get(kept[i], 0) + 1
        pair_counts[kept[j]] = pair_counts.get(kept[j], 0) + 1

    path = SlamPath.of({n: poses[n] for n in kept}, index_of)
    R = [poses[n].rotation.matrix() for n in kept]
    t = [poses[n].translation for n in kept]
    rec = build_reconstruction(working, kept, R, t, image_ids=image_ids)
    sparse = workdir / "sparse"
    shutil.rmtree(sparse, ignore_errors=True)
    sparse.mkdir()
    progress("triangulate", 0, 1)
    with timer.stage("triangulate"), log.capture("triangulate"):
        rec = pycolmap.triangulate_points(rec, database, (sequence.root / "images").resolve(), sparse,
                                          clear_points=True, options=_triangulation_options(cfg, seed),
                                          refine_intrinsics=cfg.refine_focal)
    progress("triangulate", 1, 1)
    if rec.num_points3D() == 0:
        details["log_tail"] = log.tail(40)
        raise ReconstructionFailed(f"post-refinement: no 3D point could be triangulated from the SLAM poses "
                                   f"({matching['pairs']['verified']} verified pairs of {matching['pairs']['total']})",
                                   details=details, stages=timer.stages)
    details["triangulation"] = {"points3D": int(rec.num_points3D()),
                                "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
                                "focal": float(next(iter(rec.cameras.values())).mean_focal_length())}
    image_root = (sequence.root / "images").resolve()
    resections: list[dict[str, Any]] = []
    details["resection"] = resections
    with timer.stage("triangulate"):
        rec = _rescue_weak(rec, database, image_root, sparse, cfg, seed, index_of, log, resections, path)
    unverified = _unverifiable(rec, database, cfg, keypoints, pair_counts, index_of, path)
    details["unverified"] = sorted(index_of[name] for name in unverified)
    details["unverified_support"] = {index_of[name]: s.to_dict() for name, s in unverified.items()}
    lost += _deregister_weak(rec, cfg, "triangulate", index_of, keypoints, pair_counts, unverified)

    if cfg.mode == "ba" and rec.num_reg_images() >= 2:
        rounds = []
        sigma = cfg.ba_position_prior * _median_step(poses, kept)
        progress("ba", 0, cfg.ba_rounds)
        for k in range(cfg.ba_rounds):
            with timer.stage("ba"), log.capture(f"ba round {k + 1}"):
                if k > 0:  # re-triangulate every track from the adjusted poses (held fixed here)
                    rec = pycolmap.triangulate_points(rec, database, (sequence.root / "images").resolve(), sparse,
                                                      clear_points=True, options=_triangulation_options(cfg, seed),
                                                      refine_intrinsics=cfg.refine_focal)
                solve = _bundle_adjust(rec, cfg, poses, sigma, index_of)
                filtered = pycolmap.ObservationManager(rec).filter_all_points3D(cfg.max_reproj_error, 0.0)
                rec = _rescue_weak(rec, database, image_root, sparse, cfg, seed, index_of, log, resections, path)
            progress("ba", k + 1, cfg.ba_rounds)
            rounds.append({**solve, "points3D": int(rec.num_points3D()), "filtered_observations": int(filtered),
                           "focal": float(next(iter(rec.cameras.values())).mean_focal_length()),
                           "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error())})
            unverified = _unverifiable(rec, database, cfg, keypoints, pair_counts, index_of, path)
            details["unverified"] = sorted(set(details["unverified"]) | {index_of[name] for name in unverified})
            details["unverified_support"].update({index_of[name]: s.to_dict() for name, s in unverified.items()})
            lost += _deregister_weak(rec, cfg, "ba", index_of, keypoints, pair_counts, unverified)
            if rec.num_reg_images() < 2:
                break
        details["ba"] = {**rounds[-1], "rounds": rounds,
                         "anchor_to_input": _anchor_to(rec, poses) if rec.num_reg_images() >= 2 else {}}
    details["observations_per_image"] = {"min": min(_observations(rec).values(), default=0),
                                         "mean": float(rec.compute_mean_observations_per_reg_image())}
    lost.sort(key=lambda f: f.frame_index)
    _restore_model(rec, camera.model.name)
    return result(rec, lost)
