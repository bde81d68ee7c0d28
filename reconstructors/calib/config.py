"""The self-calibration's settings (:class:`CalibConfig`); wildslam's ``calib.*`` keys."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal


@dataclass(kw_only=True)
class CalibConfig:
    """Settings of the intrinsics initialisation (defaults follow the paper's code where it has one)."""

    n_init: int = field(default=50, metadata={"help": "frames used for the initialisation (paper code: 50)"})
    max_frames: int = field(default=35, metadata={"help": (
        "frames matched and mapped at most: when the selection found more, this many evenly spread over them "
        "(the same stretch of video; the pair screen, and exhaustive matching, grow with the square of the frames)")})
    max_scan: int = field(default=600, metadata={"help": "frames scanned from the start to find them"})
    analysis_size: int = field(default=256, metadata={"help": "longer image side for flow and sharpness"})
    flow: Literal["dis", "farneback"] = field(default="dis", metadata={"help": "optical flow for parallax"})
    min_flow: float = field(default=0.03, metadata={
        "help": "median flow from the previous selected frame, as a fraction of the longer image side"})
    min_flow_halvings: int = field(default=2, metadata={"help": (
        "when the scan finds fewer frames than the mappers need (min_registered, or n_init when smaller), scan "
        "again with min_flow halved, at most this many times (a camera that barely moves: default 2, down to a "
        "quarter; 0 = never)")})
    sharpness_ratio: float = field(default=0.5, metadata={
        "help": "a frame is sharp when its variance of Laplacian >= this times the median over its "
                "sharpness_window neighbours"})
    sharpness_window: int = field(default=31, metadata={
        "help": "frames (centred) over which the median sharpness is taken; 0 = all scanned frames"})
    camera_model: Literal["SIMPLE_PINHOLE", "SIMPLE_RADIAL"] = field(default="SIMPLE_PINHOLE", metadata={
        "help": "shared camera model estimated (principal point fixed at the centre); the paper assumes a pinhole "
                "without distortion, SIMPLE_RADIAL adds one distortion term for real lenses"})
    max_num_features: int = field(default=2048, metadata={
        "help": "SIFT features per image (the matching's cost grows with it)"})
    max_image_size: int = field(default=1024, metadata={"help": "SIFT works on images at most this large"})
    first_octave: int = field(default=0, metadata={"help": (
        "SIFT's first octave: 0 (default) starts at the image's own size, -1 (COLMAP's default) doubles it first "
        "(about 3x the keypoints, and the matching far dearer); see double_below")})
    double_below: int = field(default=360, metadata={"help": (
        "frames whose shorter side (as extracted) is below this many pixels are doubled first whatever "
        "first_octave says (default 360: 288-row frames are doubled, 368 rows and more are not; 0 = never)")})
    matching: Literal["exhaustive", "sequential", "screened"] = field(default="screened", metadata={
        "help": "which pairs of selected frames are matched: every pair screened by a few features first, each "
                "frame then matched with the `screen_partners` frames that share most with it and with the next "
                "one (screened, default); all of them (exhaustive); or each with the next `overlap` ones and, "
                "beyond, the 2^k-th ones (sequential, the order of the video; exhaustive when the image names do "
                "not sort as the frames do)"})
    overlap: int = field(default=10, metadata={
        "help": "matching=sequential: the next frames each frame is matched with"})
    screen_features: int = field(default=256, metadata={"help": (
        "matching=screened: each frame's largest-scale SIFT features that screen every pair (mutual nearest "
        "neighbours passing the ratio test)")})
    screen_min_matches: int = field(default=8, metadata={"help": (
        "matching=screened: screen matches a pair needs to be matched at all (below, the two frames are taken "
        "not to overlap)")})
    screen_partners: int = field(default=10, metadata={"help": (
        "matching=screened: frames each frame is matched with, those with the most screen matches")})
    max_H_inlier_ratio: float = field(default=0.95, metadata={
        "help": "two-view geometry: a pair is planar above this H inlier ratio (COLMAP default 0.8)"})
    mappers: tuple[str, ...] = field(default=("glomap", "incremental"), metadata={
        "help": "mappers tried in order before the field-of-view prior"})
    incremental_ba_global_ratio: float = field(default=1.5, metadata={"help": (
        "the incremental mapper runs a global bundle adjustment each time its registered frames or points have "
        "grown by this factor since the last one (COLMAP's ba_global_frames_ratio and ba_global_points_ratio; "
        "default 1.5, COLMAP's own 1.1): fewer global adjustments on the way, the final one unchanged")})
    min_registered: int = field(default=8, metadata={"help": "a model must register at least this many frames"})
    min_registered_ratio: float = field(default=0.3, metadata={
        "help": "... and at least this fraction of the selected frames"})
    good_registered_ratio: float = field(default=0.8, metadata={
        "help": "cross_check: answers registering fewer than this fraction of the most frames any answer "
                "registered are out of the choice; without cross_check: an accepted answer registering fewer than "
                "this fraction of the selected frames lets the next mapper try too, the answer registering more "
                "frames wins, between equals the one with the lower mean reprojection error"})
    cross_check: bool = field(default=True, metadata={
        "help": "run every mapper and keep the camera that explains the frames all answers registered best: "
                "re-triangulated from the same matches, bundle-adjusted, lowest mean reprojection error (default "
                "true)"})
    min_points_per_frame: float = field(default=5.0, metadata={
        "help": "a model with fewer 3D points than this times its registered frames is degenerate (a global "
                "positioning that collapsed onto a few points) and is refused"})
    degenerate_retries: int = field(default=2, metadata={
        "help": "a mapper whose model is degenerate runs again with the next seeds, at most this many times "
                "(its answer depends on the seed; any other failure is not retried, nor is a degenerate model "
                "of pairs whose homographies are a turning camera's, with rotation on: no seed triangulates those)"})
    min_fov_deg: float = field(default=10.0, metadata={"help": "reject estimates with a narrower field of view"})
    max_fov_deg: float = field(default=150.0, metadata={"help": "reject estimates with a wider field of view"})
    rotation: bool = field(default=True, metadata={"help": (
        "when every mapper fails, take the focal length that makes the verified pairs' homographies rotations "
        "(a camera that turns rather than moves, which the mappers cannot triangulate), before the field-of-view "
        "prior (reconstructors/calib/rotation.py)")})
    rotation_min_pairs: int = field(default=3, metadata={"help": "rotation: verified pairs needed"})
    rotation_min_inliers: int = field(default=15, metadata={"help": "rotation: inlier matches of a pair used"})
    rotation_max_residual: float = field(default=0.01, metadata={"help": (
        "rotation: largest RMS deviation of K^-1 H K's singular values from equal (det-normalised) accepted")})
    fov_prior_deg: float = field(default=65.0, metadata={"help": "fallback field of view on the longer side"})
    view_graph_calibration: bool = field(default=True, metadata={
        "help": "estimate focal priors from fundamental matrices (pycolmap.calibrate_view_graph) before GLOMAP"})
    glomap_tracks_per_view: int = field(default=200, metadata={"help": (
        "GLOMAP's global positioning and the bundle adjustments after it run on the longest tracks, taken until "
        "every frame is in this many (GLOMAP's track_required_tracks_per_view); its retriangulation and last "
        "adjustment then use every match (default 200; 0 = every track, GLOMAP's own default)")})
    num_threads: int = field(default=1, metadata={"help": (
        "threads for the mappers (default 1: multi-threaded COLMAP/GLOMAP is not deterministic), and for SIFT "
        "when more than feature_threads")})
    mappers_side_by_side: bool = field(default=True, metadata={"help": (
        "with cross_check, run each mapper on its own thread as soon as the mapper before it has left the "
        "database as the next one reads it (GLOMAP: after its view-graph calibration), each on its own copy: "
        "the same models as one after the other, sooner")})
    feature_threads: int = field(default=2, metadata={"help": (
        "threads for SIFT extraction (default 2); the keypoints are the same for any count, because the frames "
        "are imported in the order of their names before extraction")})
    match_threads: int = field(default=1, metadata={"help": (
        "threads for matching (default 1: COLMAP's matcher on more threads does not always write the same "
        "matches; its geometric verification runs beside it either way)")})

    @property
    def frames_to_map(self) -> int:
        """The fewest selected frames the mappers are run on (``min_registered``, at least two)."""
        return max(self.min_registered, 2)

    def __post_init__(self) -> None:
        if self.rotation_min_pairs < 1 or self.rotation_min_inliers < 1 or not self.rotation_max_residual > 0:
            raise ValueError("rotation_min_pairs and rotation_min_inliers must be positive, rotation_max_residual > 0")
        if not self.incremental_ba_global_ratio > 1.0:
            raise ValueError(f"incremental_ba_global_ratio must be > 1, got {self.incremental_ba_global_ratio}")
        if self.max_frames < 2:
            raise ValueError(f"max_frames must be >= 2, got {self.max_frames}")
        if self.n_init < 2:
            raise ValueError(f"n_init must be >= 2, got {self.n_init}")
        if self.degenerate_retries < 0 or self.min_points_per_frame < 0:
            raise ValueError("degenerate_retries and min_points_per_frame must be >= 0")
        if self.glomap_tracks_per_view < 0:
            raise ValueError(f"glomap_tracks_per_view must be >= 0 (0 = every track), got {self.glomap_tracks_per_view}")
        if self.min_flow_halvings < 0:
            raise ValueError(f"min_flow_halvings must be >= 0, got {self.min_flow_halvings}")
        if self.sharpness_window < 0:
            raise ValueError(f"sharpness_window must be >= 0, got {self.sharpness_window}")
        if self.matching not in ("exhaustive", "sequential", "screened"):
            raise ValueError(f"matching must be exhaustive, sequential or screened, got {self.matching!r}")
        if self.screen_features < 2 or self.screen_min_matches < 0 or self.screen_partners < 1:
            raise ValueError(f"screen_features must be >= 2, screen_min_matches >= 0 and screen_partners >= 1, got "
                             f"{self.screen_features}, {self.screen_min_matches}, {self.screen_partners}")
        if min(self.num_threads, self.feature_threads, self.match_threads) < 1:
            raise ValueError(f"num_threads, feature_threads and match_threads must be >= 1, got "
                             f"{self.num_threads}, {self.feature_threads}, {self.match_threads}")
        if self.first_octave < -1 or self.double_below < 0:
            raise ValueError(f"first_octave must be >= -1 and double_below >= 0, got {self.first_octave}, "
                             f"{self.double_below}")
        if self.overlap < 1:
            raise ValueError(f"overlap must be >= 1, got {self.overlap}")
        if self.flow not in ("dis", "farneback"):
            raise ValueError(f"flow must be dis or farneback, got {self.flow!r}")
        unknown = set(self.mappers) - {"glomap", "incremental"}
        if unknown:
            raise ValueError(f"unknown mapper(s) {sorted(unknown)}; known: glomap, incremental")
        if not 0.0 < self.fov_prior_deg < 180.0:
            raise ValueError(f"fov_prior_deg must be in (0, 180), got {self.fov_prior_deg}")
