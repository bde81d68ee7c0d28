"""The post-refinement's settings (:class:`RefineConfig`); wildslam's ``refine.*`` keys."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from reconstructors.base import ReconstructorConfig
from reconstructors.colmap.common import SfmConfig, sift_first_octave
from wildbench.core.config import help_text as _help

RefineMode = Literal["off", "triangulate", "ba"]
REFINE_MODES: tuple[str, ...] = ("off", "triangulate", "ba")
BaLoss = Literal["trivial", "soft_l1", "cauchy", "huber"]
PairSelection = Literal["sequential", "covisible"]
PAIR_SELECTIONS = ("sequential", "covisible")
PairVerification = Literal["auto", "poses", "ransac"]
PAIR_VERIFICATIONS = ("auto", "poses", "ransac")
FrameRoles = Literal["keyframes", "all"]
FRAME_ROLES = ("keyframes", "all")
FeatureSource = Literal["reuse", "colmap"]
FEATURE_SOURCES = ("reuse", "colmap")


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
    frames: FrameRoles = field(default="keyframes", metadata=_help(
        "which frames the pair selection (pairs) runs over: keyframes (default): the SLAM's keyframes, extracted "
        "as configured; every other frame is extracted smaller (others_scale, others_max_features), matched with "
        "its others_pairs nearest keyframes only, and then triangulated and checked like the keyframes; all: "
        "every frame (also what keyframes does when the caller names fewer than two keyframes)"))
    features: FeatureSource = field(default="reuse", metadata=_help(
        "where the SIFT features come from: reuse (default): each keyframe's from the caller (the SLAM's loop "
        "closer computed them already, OpenCV's SIFT; the strongest reuse_max_features), the other frames' by "
        "OpenCV's SIFT at others_scale of the keyframes' size, and COLMAP's extraction only for keyframes the "
        "caller has none for (loop=off, backward passes: with none at all, every frame as with colmap); colmap: "
        "COLMAP's extraction for every frame (max_num_features, first_octave, double_below)"))
    reuse_max_features: int = field(default=500, metadata=_help(
        "features=reuse: a keyframe's strongest features taken at most (the matching's cost grows with the "
        "square)"))
    others_scale: float = field(default=0.5, metadata=_help(
        "frames=keyframes: the other frames' SIFT image size as a share of the keyframes' (after doubling, see "
        "double_below)"))
    others_max_features: int = field(default=2048, metadata=_help(
        "frames=keyframes: SIFT features per other frame"))
    others_pairs: int = field(default=2, metadata=_help(
        "frames=keyframes: the keyframes each other frame is matched with, the nearest in frame order, taken "
        "alternately before and after it"))
    overlap: int = field(default=20, metadata=_help(
        "sequential matching: each frame is matched with this many frames before and after it"))
    pairs_near: int = field(default=3, metadata=_help("covisible pairs: consecutive gaps always tried"))
    pairs_growth: float = field(default=1.5, metadata=_help(
        "covisible pairs: factor between the gaps tried after pairs_near"))
    pairs_window: int = field(default=60, metadata=_help("covisible pairs: the largest frame gap tried"))
    pairs_min_overlap: float = field(default=0.3, metadata=_help(
        "covisible pairs: share of each view the other must see (at the scene depth) for a pair beyond the "
        "next frame"))
    min_points: int = field(default=20, metadata=_help(
        "a re-triangulation with fewer 3D points fails (the model is kept unrefined): a camera refined on a "
        "handful of points is noise, and frames cannot be checked against them"))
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
    match_threads: int = field(default=1, metadata=_help(
        "threads for matching (default 1: COLMAP's matcher on more threads does not always write the same "
        "matches), -1 = all cores"))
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
        if self.frames not in FRAME_ROLES:
            raise ValueError(f"frames={self.frames!r} must be one of {', '.join(FRAME_ROLES)}")
        if self.features not in FEATURE_SOURCES:
            raise ValueError(f"features={self.features!r} must be one of {', '.join(FEATURE_SOURCES)}")
        if self.reuse_max_features < 1:
            raise ValueError(f"reuse_max_features={self.reuse_max_features} must be positive")
        if not 0.0 < self.others_scale <= 2.0:
            raise ValueError(f"others_scale={self.others_scale} must be in (0, 2]")
        if self.others_max_features < 1 or self.others_pairs < 1:
            raise ValueError("others_max_features and others_pairs must be positive")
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
        if self.min_points < 0:
            raise ValueError(f"min_points={self.min_points} must be >= 0")
        if self.min_observations < 0:
            raise ValueError(f"min_observations={self.min_observations} must be >= 0")
        if self.threads == 0 or self.threads < -1:
            raise ValueError(f"threads={self.threads} must be -1 (all cores) or positive")
        if self.match_threads == 0 or self.match_threads < -1:
            raise ValueError(f"match_threads={self.match_threads} must be -1 (all cores) or positive")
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
        return sift_first_octave(width, height, self.first_octave, self.double_below, self.max_image_size)

    def others_sift(self, width: int, height: int) -> tuple[int, int]:
        """SIFT's ``max_image_size`` and first octave for the frames that are not keyframes (``others_scale`` of
        the keyframes' extracted size, doubled only when that is larger than the frame)."""
        longest = max(width, height)
        keyframe_side = min(self.max_image_size or longest, longest)
        if self.octave_for(width, height) == -1:
            keyframe_side *= 2
        side = max(16, int(round(self.others_scale * keyframe_side)))
        if side > longest:
            return min(longest, int(round(side / 2))), -1
        return side, 0

    def sfm_config(self, camera_model: str, size: tuple[int, int] | None = None) -> SfmConfig:
        """The shared extraction/matching options for a camera of ``camera_model`` on frames of ``size``
        (width, height; ``first_octave`` as given when None), no retrieval."""
        return SfmConfig(max_image_size=self.max_image_size, threads=self.threads, match_threads=self.match_threads,
                         camera_model=camera_model,  # type: ignore[arg-type]
                         known_intrinsics=False, use_masks=self.use_masks, max_num_features=self.max_num_features,
                         first_octave=self.first_octave if size is None else self.octave_for(*size),
                         overlap=self.overlap, quadratic_overlap=False, loop_candidates=0,
                         max_H_inlier_ratio=self.max_H_inlier_ratio, min_num_inliers=self.min_num_inliers,
                         match_chunk=self.match_chunk)
