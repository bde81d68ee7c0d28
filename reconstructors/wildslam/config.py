"""Configuration of ``wildslam`` (every key is a ``--set`` option).

DPVO values are those of its released configs (``config/default.yaml``; the
paper's code, like DPV-SLAM, uses a removal window of 22, an optimisation
window of 10 and a patch lifetime of 13).  DPVO measures flow on its 1/4
resolution feature maps; the pixel thresholds here are in full-resolution
input pixels, so DPVO's values are quoted with that factor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from reconstructors.base import ReconstructorConfig
from reconstructors.calib import CalibConfig
from reconstructors.loop.verify import VerifyConfig
from reconstructors.priors.settings import PriorSettings
from reconstructors.refine import RefineConfig
from wildbench.core.config import help_text as _h
from wildbench.core.config import section
from wildbench.core.errors import ConfigError


@dataclass(kw_only=True)
class WildSlamConfig(ReconstructorConfig, PriorSettings):
    """All ``--set`` keys of wildslam; the prior keys (``mask*``, ``depth*``) come from :class:`PriorSettings`.

    ``calib`` rule (known intrinsics skip the self-calibration): ``auto`` uses the sequence's intrinsics when
    ``sequence.json`` has them and self-calibrates from the images (paper Sec. III-A) only when it has none;
    ``sequence`` requires them; ``images`` always self-calibrates, ignoring known intrinsics (the ``calib``
    ablation on sequences that know their camera, e.g. every synthetic one).
    """

    # overrides PriorSettings.calib (same contract values plus ``images``, see the class doc)
    calib: Literal["auto", "sequence", "images"] = field(default="auto", metadata=_h(
        "intrinsics: auto (sequence.json when it has them, else self-calibration from the images, paper "
        "Sec. III-A), sequence (sequence.json, required), images (always self-calibrate: the ablation)"))
    threads: int = field(default=2, metadata=_h(
        "threads of the VO passes: 1 = everything in line; 2 or more (default 2) = the next read_ahead frames are "
        "read (decoded, masked, depth prior) on a second thread while the VO tracks, the same reads in the same "
        "order as in line (threads=1 is the setting that repeats bit for bit)"))
    read_ahead: int = field(default=4, metadata=_h("frames read ahead of the VO when threads >= 2 (default 4)"))
    opencv_threads: int = field(default=1, metadata=_h(
        "threads of OpenCV's own parallel loops (LK, HOG, SIFT) during the VO passes (default 1: the VO and the "
        "reader thread already keep two cores busy); 0 = OpenCV's setting, one per core.  The poses are the "
        "same for any value"))
    working_size: str = field(default="512x288", metadata=_h(
        "image size the VO works at: every frame is scaled (keeping its aspect ratio, never enlarged) to the "
        "pixel count of WIDTHxHEIGHT, so that its pixel thresholds mean the same whatever the input size "
        "(default 512x288, the paper's); native = the sequence's own size.  Self-calibration and the "
        "post-refinement keep the sequence's size; result.json records both (details.working_size)"))
    # patch graph
    n_patches: int = field(default=96, metadata=_h(
        "patches per frame (default 96; DPVO PATCHES_PER_FRAME 80-96, the paper's code 80-384)"))
    patch_size: int = field(default=3, metadata=_h("patch side p in pixels, one inverse depth per patch (DPVO P = 3)"))
    patch_lifetime: int = field(default=13, metadata=_h(
        "patches of the last N keyframes get edges into each new frame (default 13; DPVO PATCH_LIFETIME 13)"))
    backward_edges: int = field(default=3, metadata=_h(
        "a new frame's patches get edges to the last N keyframes (default 3; DPVO links them to all "
        "PATCH_LIFETIME = 13 frames, which costs one LK call pair each here)"))
    removal_window: int = field(default=22, metadata=_h(
        "edges whose source patch is older than the last N keyframes are retired (default 22; DPVO REMOVAL_WINDOW 22)"))
    optimization_window: int = field(default=10, metadata=_h(
        "poses of the last N keyframes are optimised, older ones fixed (default 10; DPVO OPTIMIZATION_WINDOW 10)"))
    min_texture: float = field(default=0.05, metadata=_h(
        "minimum weakest-direction RMS gradient (Shi-Tomasi) at a patch centre, grey levels per pixel "
        "(default 0.05; DPVO samples patches at random)"))
    patch_grid: int = field(default=24, metadata=_h(
        "spread each frame's patches over about this many grid cells of the image (each first gets its share "
        "of the strongest corners, the rest go to the strongest left); 0 or 1 = the strongest corners anywhere, "
        "the first version (default 24; DPVO samples patches uniformly at random)"))
    use_masks: bool = field(default=True, metadata=_h(
        "never place patches on pixels the sequence's masks/ (or a mask provider) exclude (default true)"))
    # frontend
    estimator: str = field(default="klt", metadata=_h(
        "correspondence estimator (default klt: pyramidal Lucas-Kanade; DPVO uses its learned update operator)"))
    klt_window: int = field(default=15, metadata=_h(
        "LK window side in pixels (default 15)"))
    klt_levels: int = field(default=3, metadata=_h("LK pyramid levels above the base (default 3)"))
    klt_iterations: int = field(default=30, metadata=_h(
        "at most this many LK iterations per pyramid level, each call stopping earlier at 0.01 px (default 30)"))
    klt_check_levels: int = field(default=-1, metadata=_h(
        "pyramid levels of the backward LK call of the forward-backward check, which starts where the track "
        "began (default -1: klt_levels)"))
    klt_fb_max: float = field(default=1.0, metadata=_h("reject tracks with forward-backward error above this (px, default 1.0)"))
    klt_fb_sigma: float = field(default=0.5, metadata=_h("weight exp(-(fb/sigma)^2) of the forward-backward error (px, default 0.5)"))
    klt_ncc_min: float = field(default=0.5, metadata=_h(
        "reject tracks whose appearance NCC with the host snippet is below this (default 0.5)"))
    klt_max_gap: int = field(default=0, metadata=_h(
        "a patch not measured in more than this many of the VO's frames since its last measured position (a "
        "lost track) is not tracked into later frames again; edges backward in time are always tracked "
        "(default 0 = no limit)"))
    klt_lost_retry: Literal["every", "doubling"] = field(default="every", metadata=_h(
        "how often a lost track (a patch not measured in the VO's last frames) is tracked again: into every "
        "new frame (every), or 1, 2, 4, 8, ... frames after its last measured position (doubling); edges "
        "backward in time are always tracked (default every)"))
    klt_retry_below: float = field(default=0.0, metadata=_h(
        "after initialisation, retry a frame pair from the global image shift (phase correlation) when fewer "
        "than this fraction of its tracks survive (default 0 = off)"))
    klt_refine_from_host: bool = field(default=False, metadata=_h(
        "re-align chained tracks against the host image (default false)"))
    appearance_size: int = field(default=7, metadata=_h("side of the appearance snippet used for the NCC weight (px, default 7)"))
    # backend
    ba_iterations: int = field(default=2, metadata=_h("LM iterations per new frame (default 2; DPVO runs 2 BA iterations per update)"))
    final_iterations: int = field(default=12, metadata=_h(
        "LM iterations over the last window when a model ends (end of the video or a break; DPVO's terminate() "
        "runs 12 updates): the last frames otherwise get fewer iterations than every other frame; 0 = none"))
    robust_loss: Literal["huber", "cauchy", "none"] = field(default="cauchy", metadata=_h(
        "robust loss on reprojection errors: huber, cauchy or none (default cauchy; DPVO relies on its learned "
        "weights instead)"))
    robust_scale: float = field(default=1.5, metadata=_h("robust loss scale in pixels (default 1.5)"))
    outlier_px: float = field(default=4.0, metadata=_h("edges whose residual after BA exceeds this are dropped (px, default 4)"))
    pnp_min_observations: int = field(default=4, metadata=_h(
        "a new frame's pose is refined by PnP on patches with at least this many edges (default 4; DPVO "
        "has no PnP step, it starts BA from the motion model)"))
    pnp_min_inlier_ratio: float = field(default=0.5, metadata=_h(
        "PnP confirms a new frame's pose only when at least this fraction of its edges are inliers, first on "
        "the mature patches, then on all (default 0.5)"))
    pnp_far_factor: float = field(default=2.0, metadata=_h(
        "PnP leaves out patches whose inverse depth is within this factor of the BA's floor (their depth was "
        "never estimated, and they fit any translation); 0 = use every patch (default 2)"))
    pnp_max_jump: float = field(default=10.0, metadata=_h(
        "a PnP pose further than this many recent keyframe steps from the motion-model prediction is refused "
        "and the prediction kept for the BA (default 10, the break test's ratio); with depth_hold=on a jump of "
        "up to a tenth of the common scene depth is always allowed (after a turn in place the recent steps are 0)"))
    # keyframes and motion
    keyframe_index: int = field(default=4, metadata=_h(
        "the keyframe this many from the newest is the culling candidate (default 4; DPVO KEYFRAME_INDEX 4)"))
    keyframe_thresh: float = field(default=12.5, metadata=_h(
        "cull the candidate when the mean flow between its neighbours is below this (full-res px, default 12.5; "
        "DPVO KEYFRAME_THRESH 12.5 at 1/4 resolution, i.e. 50 px: denser keyframes here, DPVO's value not evaluated)"))
    motion_model: Literal["damped_linear", "static"] = field(default="damped_linear", metadata=_h(
        "pose prediction for a new frame (default damped_linear; DPVO MOTION_MODEL DAMPED_LINEAR)"))
    motion_damping: float = field(default=0.5, metadata=_h("damping of the linear motion model (default 0.5; DPVO MOTION_DAMPING 0.5)"))
    # initialisation and failure
    init: Literal["auto", "two_view", "depth", "sfm"] = field(default="auto", metadata=_h(
        "how a model starts: auto tries, in this order, depth (when the run has a depth prior: PnP on the first "
        "kept frame's prior depths, no parallax needed), two_view (essential matrix between kept frames), sfm "
        "(the self-calibration's GLOMAP/incremental model of selected frames: its poses for the kept frames, "
        "interpolated between them, depths fitted to them; only when the run self-calibrated); "
        "two_view, depth, sfm: that method only.  details.init records the method and the start frame"))
    init_frames: int = field(default=10, metadata=_h(
        "frames with enough motion before initialising (default 10 as in the paper's code; DPVO 8)"))
    init_motion_px: float = field(default=2.0, metadata=_h(
        "before initialisation a frame is kept only if the median flow since the last kept one exceeds this "
        "(full-res px, default 2; DPVO motion_probe 2.0 at 1/4 resolution)"))
    init_keep_tracked: float = field(default=0.5, metadata=_h(
        "... or if fewer than this fraction of the last kept frame's patches still track into it (default 0.5): "
        "a walk towards distant points has little median flow while near patches die; 0 = flow only, as DPVO"))
    init_max_frames: int = field(default=40, metadata=_h(
        "give up initialising (too little parallax) after this many kept frames (default 40)"))
    init_min_parallax_deg: float = field(default=1.0, metadata=_h(
        "median triangulation angle needed by the two-view initialisation (degrees, default 1)"))
    init_iterations: int = field(default=12, metadata=_h("LM iterations of the initial BA (default 12; DPVO runs 12 updates)"))
    backward: Literal["on", "off"] = field(default="on", metadata=_h(
        "frames before a model's start and between models are registered by running the VO backwards from "
        "the later model into the gap and aligning it to that model on their shared frames; a backward pass "
        "that also reaches the earlier model merges the two (details.backward, details.merges); off = such "
        "frames stay unregistered, as in DPVO"))
    relocalize: Literal["on", "off"] = field(default="on", metadata=_h(
        "when tracking is lost, each of the next relocalize_frames frames is first matched (SIFT) against the "
        "model's newest relocalize_keyframes keyframes and posed by PnP on their patch depths; the first that "
        "succeeds is tracked from that pose and the model goes on (details.relocalize); only when all fail does "
        "a new model start, from the frame where tracking was lost; off = a tracking loss starts a new model "
        "at once, as in DPVO"))
    relocalize_frames: int = field(default=10, metadata=_h(
        "frames tried for relocalisation after a tracking loss before a new model starts (default 10)"))
    relocalize_keyframes: int = field(default=4, metadata=_h(
        "newest keyframes a lost frame is matched against (default 4)"))
    relocalize_min_inliers: int = field(default=30, metadata=_h(
        "PnP inliers a relocalisation needs (default 30)"))
    relocalize_min_inlier_ratio: float = field(default=0.3, metadata=_h(
        "fraction of the 2D-3D correspondences that must be PnP inliers (default 0.3)"))
    merge: Literal["on", "off"] = field(default="on", metadata=_h(
        "models that see each other's places are merged: their keyframes (as described for loop closure) are "
        "compared across models, the most similar pairs verified with the loop closure's Sim(3) check, and a "
        "later model joins an earlier one when at least merge_min_agreeing verified pairs give the same "
        "similarity (details.merges; needs loop=on); off = a tracking loss leaves separate models, as in DPVO "
        "and the paper"))
    merge_candidates: int = field(default=8, metadata=_h(
        "most similar cross-model keyframe pairs verified for each pair of models (default 8)"))
    merge_min_agreeing: int = field(default=2, metadata=_h(
        "verified pairs that must give the same similarity before two models are merged (default 2: a single "
        "verified pair can be a repeated facade)"))
    merge_pgo: Literal["on", "off"] = field(default="on", metadata=_h(
        "on: after a merge one Sim(3) pose-graph optimisation over the merged model, odometry edges within each "
        "side and every agreeing pair as a loop edge (loop_odometry_weight, loop_scale_weight; recorded in "
        "details.merges[].pgo); off: the best pair's similarity alone places the later model"))
    backward_overlap: int = field(default=40, metadata=_h(
        "a backward pass starts this many frames inside the later model and runs this many frames into the "
        "earlier one, for the shared frames that align them (default 40)"))
    min_tracked: int = field(default=15, metadata=_h(
        "tracking is lost when fewer edges than this reach a new frame; a new model then starts (default 15)"))
    min_patches: int = field(default=20, metadata=_h(
        "a frame with fewer trackable patches than this cannot start a model (default 20)"))

    # depth prior (paper Eq. 2)
    depth_weight: float = field(default=2.0, metadata=_h(
        "mu of the BA's depth-prior residual mu * (P[d] - v) / v with v = 1 / (alpha_i * D_ik) the aligned prior "
        "inverse depth at the patch: relative, so mu means the same whatever the reconstruction's scale "
        "(default 2.0, the paper code's value; 0 = depth only initialises new patches)"))
    depth_robust: float = field(default=0.1, metadata=_h(
        "Cauchy scale of the relative depth-prior residual (default 0.1 = 10%; weights recomputed at each BA "
        "call; 0 = plain least squares, which gives patches on depth edges the wrong side's prior)"))
    depth_realign: bool = field(default=False, metadata=_h(
        "true: re-estimate each frame's alpha_i in every BA from its patches' current depths (median ratio), so "
        "the prior constrains the shape of a frame's depths, not their scale; false (default): alpha_i frozen "
        "when the frame is added, as in the paper, so the prior also holds the scale through turns"))
    # low-parallax depth hold (rotation-dominant motion: turns in place, pans)
    depth_hold: Literal["on", "off"] = field(default="on", metadata=_h(
        "on (default): a patch without a depth prior whose observations are all explained by rotation alone "
        "(within depth_hold_px of where it would be at infinite depth) keeps a common inverse depth in the BA, "
        "the median over the window's patches that do show parallax (the self-calibration model's scene depth "
        "with an SfM start), instead of drifting to any depth; the camera centre and the model's scale then hold "
        "through a turn in place or a pan, and each patch's depth is estimated once its parallax appears; a "
        "frame that a rotation alone explains keeps the previous keyframe's centre.  off: every depth and "
        "centre is free (DPVO)"))
    depth_hold_px: float = field(default=1.5, metadata=_h(
        "a patch is held while every observation lies within this many working-size pixels of its "
        "infinite-depth position (default 1.5)"))
    depth_hold_weight: float = field(default=1.0, metadata=_h(
        "mu of the hold's relative residual mu * (P[d] - v) / v, v the common inverse depth (default 1.0)"))
    depth_hold_baseline: float = field(default=1e-3, metadata=_h(
        "when the BA window's fixed cameras (or its scale anchor) span less than this fraction of the common "
        "depth, the scale is free and is fixed by the common depth: the window's median patch depth keeps the "
        "scene depth it had when the scale was last observed (default 1e-3: cameras that share one centre, as the "
        "held frames of a turn do; with depth_hold=on)"))
    depth_hold_ground: Literal["on", "off"] = field(default="on", metadata=_h(
        "on (default, with depth_hold=on): a plane fitted below the camera to the patches that show parallax "
        "(the ground of a walk) carries the scale through a turn in place: the held patches whose rays meet it "
        "are held at its depth, and the scale that no baseline fixes is the one that puts them there "
        "(reconstructors/wildslam/ground.py); without such a plane, or with off, the common depth does both"))
    depth_hold_ground_deg: float = field(default=8.0, metadata=_h(
        "a ray counts as meeting the ground when it points at least this many degrees below the plane's "
        "horizon (default 8: within about 7 camera heights)"))
    # loop closure (paper Sec. III-C; see reconstructors/wildslam/loops.py)
    loop: Literal["on", "off"] = field(default="on", metadata=_h(
        "loop closure: place recognition (SIFT + VLAD on the model's own keyframes), Sim(3) verification, "
        "Sim(3) pose-graph optimisation (default on)"))
    loop_skip: int = field(default=50, metadata=_h("match only keyframes at least this many frames older (paper code: 50)"))
    loop_min_score: float = field(default=0.1, metadata=_h(
        "minimum cosine similarity of the top-1 VLAD match (default 0.1); it only drops hopeless matches, the "
        "3-consecutive rule, the geometric check and the revisit/VO gates decide"))
    loop_suppress: int = field(default=30, metadata=_h(
        "non-maximum suppression: after an accepted loop, no other loop whose query and match both lie within "
        "this many frames of it (default 30)"))
    loop_lift: Literal["prior", "patches", "best"] = field(default="best", metadata=_h(
        "depths a candidate's matches are lifted to 3D with: prior (the aligned depth prior when the run has "
        "one, else the patches), patches (the frames' own patch depths, interpolated) or best (default: both "
        "when there is a prior, the verification with more reprojection inliers)"))
    loop_words: int = field(default=32, metadata=_h("VLAD vocabulary size (default 32)"))
    loop_vocab_frames: int = field(default=30, metadata=_h(
        "the vocabulary is trained once, on the model's first N described keyframes (default 30)"))
    loop_first_octave: int = field(default=-1, metadata=_h(
        "SIFT's first octave for the loop closer's keyframe features (place recognition, loop verification and "
        "model merging): -1 (default) the keyframe doubled first (after loop.verify.min_side's upsampling), as "
        "relocalisation always does; 0 its own size (about a third of the cost, a quarter to a half of the "
        "keypoints, weaker loops)"))
    loop_features: int = field(default=500, metadata=_h(
        "the strongest N of a keyframe's verification SIFT keypoints make its place-recognition descriptor "
        "(default 500)"))
    loop_odometry_weight: float = field(default=1.0, metadata=_h(
        "information of the PGO's odometry edges relative to loop edges (default 1)"))
    loop_scale_from: Literal["patches", "depth"] = field(default="patches", metadata=_h(
        "where a loop edge's relative scale comes from: patches (the frames' own patch depths, interpolated) or "
        "depth (the aligned depth prior the matches are lifted with)"))
    loop_retarget: int = field(default=15, metadata=_h(
        "after a loop verifies, re-verify it against the matched keyframe's neighbour (within this many frames) "
        "nearest to the query and keep that edge when it verifies (default 15; 0 = off): a loop's translation "
        "error grows with the baseline"))
    loop_max_baseline: float = field(default=0.25, metadata=_h(
        "a loop must be a revisit: reject a verified loop whose query camera is farther from the matched one "
        "than this fraction of the path the VO travelled between them (default 0.25; forward co-visibility "
        "down a straight street is not a loop)"))
    loop_max_correction: float = field(default=0.25, metadata=_h(
        "reject a verified loop that moves the query camera, against the VO, by more than this fraction of the "
        "path the VO travelled since the matched keyframe (default 0.25; guards against repeated geometry that "
        "verifies at the wrong place)"))
    loop_scale_weight: float = field(default=1.0, metadata=_h(
        "information of a loop edge's log-scale in the PGO, relative to its translation/rotation (default 1)"))
    # post-refinement (paper Sec. III-D)
    refine: Literal["off", "triangulate", "ba"] = field(default="triangulate", metadata=_h(
        "post-refinement of every model: off; triangulate (default, the paper's: SIFT through pycolmap, "
        "sequential +/-20 and loop pairs, re-triangulation with the SLAM poses refining the shared focal); "
        "ba: then a full bundle adjustment.  A model that cannot be refined is kept unrefined (reason in "
        "details.refine); frames the refinement loses are listed there, never hidden"))
    refine_focal: Literal["auto", "on", "off"] = field(default="auto", metadata=_h(
        "does the post-refinement refine the camera: auto (default) holds known intrinsics (calib path given or "
        "sequence) and refines estimated ones (self-calibration, field-of-view prior); on; off"))
    # nested sections, set by dotted keys (--set calib.mappers=glomap, refine.overlap=10, loop.verify.min_inliers=30)
    calib_options: CalibConfig = field(default_factory=CalibConfig, metadata=section(
        "calib", "the self-calibration (paper Sec. III-A) when it runs: frame selection, features, mappers"))
    refine_options: RefineConfig = field(default_factory=RefineConfig, metadata=section(
        "refine", "the post-refinement (paper Sec. III-D) when refine is not off: pairs, features, triangulation, BA",
        set_by={"mode": "refine", "refine_focal": "refine_focal", "use_masks": "the run's masks (mask=, use_masks)"}))
    loop_verify: VerifyConfig = field(default_factory=VerifyConfig, metadata=section(
        "loop.verify", "SIFT matching and the Sim(3) check of loop closure, model merging and relocalisation"))

    def __post_init__(self) -> None:
        for key in ("n_patches", "patch_lifetime", "removal_window", "optimization_window", "init_frames",
                    "ba_iterations", "patch_size", "appearance_size", "klt_window",
                    "klt_iterations"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}={getattr(self, key)} must be >= 1")
        if self.loop_first_octave not in (-1, 0):
            raise ValueError(f"loop_first_octave={self.loop_first_octave} must be -1 or 0")
        if self.klt_max_gap < 0:
            raise ValueError(f"klt_max_gap={self.klt_max_gap} must be >= 0 (0: no limit)")
        if not 0.0 <= self.init_keep_tracked < 1.0:
            raise ValueError(f"init_keep_tracked={self.init_keep_tracked} must be in [0, 1)")
        if self.merge_candidates < 1 or self.merge_min_agreeing < 1:
            raise ValueError("merge_candidates and merge_min_agreeing must be >= 1")
        if self.relocalize_frames < 1 or self.relocalize_keyframes < 1 or self.relocalize_min_inliers < 6:
            raise ValueError("relocalize_frames and relocalize_keyframes must be >= 1, relocalize_min_inliers >= 6")
        if not 0.0 <= self.relocalize_min_inlier_ratio <= 1.0:
            raise ValueError("relocalize_min_inlier_ratio must be in [0, 1]")
        if self.backward_overlap < 2:
            raise ValueError(f"backward_overlap={self.backward_overlap} must be >= 2")
        from reconstructors.wildslam.working import parse_working_size

        try:
            parse_working_size(self.working_size)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        if self.final_iterations < 0:
            raise ValueError(f"final_iterations={self.final_iterations} must be >= 0")
        if self.patch_size % 2 == 0 or self.appearance_size % 2 == 0:
            raise ValueError("patch_size and appearance_size must be odd")
        if self.init_frames < 2:
            raise ValueError("init_frames must be >= 2")
        if self.optimization_window > self.removal_window:
            raise ValueError("optimization_window must not exceed removal_window")
        if self.depth_weight < 0:
            raise ValueError("depth_weight must be >= 0")
        if self.depth_hold_px < 0 or self.depth_hold_weight < 0 or self.depth_hold_baseline < 0:
            raise ValueError("depth_hold_px, depth_hold_weight and depth_hold_baseline must be >= 0")
        if not 0.0 < self.depth_hold_ground_deg < 90.0:
            raise ValueError("depth_hold_ground_deg must be in (0, 90)")
        if not 0.0 <= self.motion_damping <= 1.0:
            raise ValueError("motion_damping must be in [0, 1]")
        if self.threads < 1 or self.read_ahead < 1:
            raise ValueError("threads and read_ahead must be >= 1")
        if self.opencv_threads < 0:
            raise ValueError("opencv_threads must be >= 0 (0 = OpenCV's own setting)")
        self.check_priors()
        from reconstructors.wildslam.frontend import ESTIMATORS

        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown correspondence estimator {self.estimator!r}; known: {', '.join(sorted(ESTIMATORS))}")
        if self.pnp_far_factor < 0:
            raise ValueError("pnp_far_factor must be >= 0")
        if not self.pnp_max_jump > 0:
            raise ValueError("pnp_max_jump must be > 0")
