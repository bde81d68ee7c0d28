"""One model's visual odometry: DPVO-style patch VO on the CPU (:class:`PatchVO`).

Per frame: predict the pose (damped linear motion model, or a relocalisation's pose), track the live
patches into the new frame and the new frame's patches back into the last keyframes (frontend), refine the
pose by PnP on the tracked patches (:mod:`~reconstructors.wildslam.tracking`), add the new patches, run a few
LM iterations of the window BA (:mod:`~reconstructors.wildslam.window`), drop outlier edges, cull a redundant
keyframe and retire old edges.  Before that, frames are collected until the camera has moved (median flow)
and ``init_frames`` are kept; the model then starts by the methods ``init`` names
(:mod:`~reconstructors.wildslam.starts`).  At the end every frame gets a pose (non-keyframes through their
stored relative poses).  A frame that cannot be tracked raises :class:`TrackingLost`; what happens then
(relocalisation, a new model) is :mod:`reconstructors.wildslam.sweep`'s job.

The rooms, each given the config and the graph (and the state it needs), never the VO: the depth prior's
state (:mod:`~reconstructors.wildslam.depth_state`), the low-parallax hold (:mod:`~reconstructors.wildslam.hold`),
pose tracking, the window BA, the starts, and the loop closer (:mod:`~reconstructors.wildslam.loops`).
"""

import time
from typing import Any

import numpy as np

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.depth_state import DepthPriorState
from reconstructors.wildslam.frontend.base import CorrespondenceEstimator
from reconstructors.wildslam.frontend.patches import sample_patches, select_patches
from reconstructors.wildslam.graph import Edges, PatchGraph
from reconstructors.wildslam.hold import TurnHold
from reconstructors.wildslam.lie import relative, se3_exp, se3_log
from reconstructors.wildslam.starts import ModelStart
from reconstructors.wildslam.tracking import PoseTracker
from reconstructors.wildslam.vo_stats import TrackingLost, VOStats
from reconstructors.wildslam.window import WindowBA
from wildbench.core.timing import Stopwatch

__all__ = ["PatchVO", "TrackingLost", "VOStats"]


class PatchVO:
    """One model's visual odometry over the patch graph."""

    def __init__(self, cfg: WildSlamConfig, K: np.ndarray, width: int, height: int, n_frames: int,
                 estimator: CorrespondenceEstimator, timer: Stopwatch | None = None):
        self.cfg = cfg
        self.graph = PatchGraph(n_frames=n_frames, n_patches=cfg.n_patches, patch_size=cfg.patch_size,
                                appearance_size=cfg.appearance_size, K=K, width=width, height=height)
        self.estimator = estimator
        self.timer = timer or Stopwatch(time.process_time)
        self.stats = VOStats()
        #: The depth prior's alignment and patch depths (used after :meth:`enable_depth_prior`).
        self.depth_state = DepthPriorState(cfg, self.graph)
        #: The low-parallax hold through turns in place and pans (``depth_hold``; off with a depth prior).
        self.hold = TurnHold(cfg, self.graph, self.stats)
        self.tracker = PoseTracker(cfg, self.graph, self.hold, self.stats)
        self.window = WindowBA(cfg, self.graph, self.hold, self.depth_state, self.timer)
        #: The starts; its ``sfm_poses`` are the ``init=sfm`` start, its ``method`` how the model started.
        self.start = ModelStart(cfg, self.graph, self.depth_state, self.hold, self.window, self.tracker,
                                self.stats, self.timer)
        #: Loop closure of this model (:class:`~reconstructors.wildslam.loops.LoopCloser`), when ``loop=on``.
        self.loops: Any = None
        self.border = max(cfg.appearance_size // 2 + 1, cfg.patch_size // 2 + 1, 4)
        self.min_distance = 0.5 * np.sqrt(width * height / cfg.n_patches)
        #: Cells of the patch selection grid (``patch_grid`` cells of about equal area, image aspect).
        self.patch_grid: tuple[int, int] | None = None
        if cfg.patch_grid > 1:
            cols = max(1, int(round(np.sqrt(cfg.patch_grid * width / height))))
            self.patch_grid = (cols, max(1, int(round(cfg.patch_grid / cols))))

    @property
    def initialized(self) -> bool:
        """Whether the model has started (its poses mean something)."""
        return self.graph.poses_valid

    def enable_depth_prior(self) -> None:
        """Use the depth maps given to :meth:`step`: per-frame alignment, patch initialisation, BA prior
        (:mod:`~reconstructors.wildslam.depth_state`); the hold is off, the prior holds depths and scale."""
        self.hold.enabled = False
        self.window.depth_prior = self.depth_state.enable()

    def map_moved(self, frames: np.ndarray, scale: np.ndarray) -> None:
        """The graph's keyframes ``frames`` were moved and their depths scaled by ``scale``
        (:meth:`PatchGraph.apply_similarity`, a pose-graph optimisation): keep the VO's state consistent.  The
        ground plane moves with the keyframe it was fitted from (or is dropped when that frame is no keyframe
        any more: the next walk fits it again)."""
        self.depth_state.scale(frames, scale)
        self.hold.map_moved(frames, scale)

    # -- helpers -----------------------------------------------------------
    def _patches(self, image: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        centres = select_patches(image, cfg.n_patches, border=self.border, min_distance=self.min_distance,
                                 min_texture=cfg.min_texture, keep=mask if cfg.use_masks else None,
                                 grid=self.patch_grid)
        return centres, sample_patches(image, centres, cfg.appearance_size)

    def _predict(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the next frame: the last keyframe's moved by ``motion_damping`` times the last step."""
        g, kf = self.graph, self.graph.keyframes
        R1, t1 = g.R[kf[-1]], g.t[kf[-1]]
        if not self.initialized or len(kf) < 2 or self.cfg.motion_model == "static":
            return R1.copy(), t1.copy()
        R12, t12 = relative(R1, t1, g.R[kf[-2]], g.t[kf[-2]])
        xi = self.cfg.motion_damping * se3_log(R12, t12)
        dR, dt = se3_exp(xi)
        return dR[0] @ R1, dR[0] @ t1 + dt[0]

    def _track(self, edges: Edges) -> int:
        """Estimate ``edges`` and add those with a correspondence; returns how many were added."""
        if len(edges) == 0:
            return 0
        with self.timer.stage("frontend"):
            targets, weights = self.estimator.estimate(self.graph, edges)
        ok = weights > 0
        self.graph.add_edges(Edges(patch=edges.patch[ok], frame=edges.frame[ok]), targets[ok], weights[ok])
        return int(ok.sum())

    # -- per frame ---------------------------------------------------------
    def step(self, f: int, image: np.ndarray, mask: np.ndarray | None = None,
             depth: np.ndarray | None = None, pose_hint: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """Offer frame ``f`` (with its prior depth map when :meth:`enable_depth_prior` was called); returns
        whether it entered the graph.  ``pose_hint`` (world-to-camera R, t, e.g. a relocalisation) replaces
        the motion-model prediction of an initialised model.  Raises :class:`TrackingLost`."""
        cfg, g = self.cfg, self.graph
        g.counter += 1
        self.stats.frames_offered += 1
        with self.timer.stage("patches"):
            centres, snippets = self._patches(image, mask)
        self.stats.max_patches = max(self.stats.max_patches, len(centres))
        if not g.keyframes:
            if len(centres) < cfg.min_patches:
                raise TrackingLost(f, f"frame {f} has {len(centres)} trackable patches (< min_patches="
                                      f"{cfg.min_patches}): black, flat or fully masked image")
            g.add_frame(f, np.eye(3), np.zeros(3), image, centres, 1.0, snippets, mask)
            self.depth_state.attach(f, depth, mask)
            return True
        prev = g.keyframes[-1]
        if not self.initialized:
            # DPVO's motion probe: keep the frame only when the camera has moved since the last kept one
            ids = g.patch_ids([prev])
            g.images[f] = image
            g.R[f], g.t[f] = g.R[prev], g.t[prev]
            with self.timer.stage("frontend"):
                tgt, w = self.estimator.estimate(g, Edges(patch=ids, frame=np.full(len(ids), f)))
            del g.images[f]
            flow = float(np.median(np.linalg.norm(tgt[w > 0] - g.centre[ids][w > 0], axis=1))) if (w > 0).sum() >= cfg.min_tracked else 0.0
            if (w > 0).sum() < cfg.min_tracked:
                raise TrackingLost(f, f"frame {f}: only {(w > 0).sum()} patches tracked from frame {prev} "
                                      "before initialisation")
            self.stats.max_probe_flow = max(self.stats.max_probe_flow, flow)
            fading = (w > 0).sum() < cfg.init_keep_tracked * len(ids)
            if flow < cfg.init_motion_px and not fading:
                g.add_dropped(f, prev)
                self.stats.frames_dropped_before_init += 1
                return False
        R, t = pose_hint if pose_hint is not None and self.initialized else self._predict()
        depth0 = 1.0
        if self.initialized:
            recent = g.patch_ids(g.window(3))
            depth0 = float(np.median(g.inv_depth[recent])) if len(recent) else 1.0
        g.add_frame(f, R, t, image, centres, depth0, snippets, mask)
        if not self.initialized:
            self.depth_state.attach(f, depth, mask)
        # forward edges: live patches of the last keyframes into the new frame
        window = g.keyframes[:-1] if not self.initialized else g.keyframes[-cfg.patch_lifetime - 1:-1]
        src = g.patch_ids(window)
        n_fwd = self._track(Edges(patch=src, frame=np.full(len(src), f)))
        if n_fwd < cfg.min_tracked:
            raise TrackingLost(f, f"frame {f}: only {n_fwd} patches tracked into it (< min_tracked={cfg.min_tracked})")
        if self.initialized:
            with self.timer.stage("pose"):
                self.tracker.localize(f)
                if self.hold.hold_centre(f) or self.hold.after_turn():
                    self.hold.start_on_ground(f)  # a turn in place, or the first frame after it
            self.depth_state.attach(f, depth, mask)
        # backward edges: the new frame's patches into the last keyframes, nearest first (chained)
        new = g.patch_ids([f])
        for j in reversed(g.keyframes[-cfg.backward_edges - 1:-1]):
            self._track(Edges(patch=new, frame=np.full(len(new), j)))
        if not self.initialized:
            if len(g.keyframes) >= cfg.init_frames:
                self.start.attempt(f)
            return True
        self.window.optimize(cfg.ba_iterations)
        self.stats.frames_rotation_dominant += int(g.centre_held[f])
        n_in = int(np.sum((g.e_frame == f) & (g.e_weight > 0)))
        if n_in < cfg.min_tracked:
            raise TrackingLost(f, f"frame {f}: {n_in} edges left after outlier rejection (< min_tracked)")
        with self.timer.stage("keyframes"):
            self._cull_keyframe()
            g.retire_edges(cfg.removal_window)
        return True

    def _cull_keyframe(self) -> None:
        """DPVO ``keyframe()``: drop keyframe n-KI when the flow between its neighbours is small."""
        g, cfg = self.graph, self.cfg
        ki = cfg.keyframe_index
        if len(g.keyframes) < ki + 2:
            return
        i, k, j = g.keyframes[-ki - 2], g.keyframes[-ki - 1], g.keyframes[-ki]
        if k == g.keyframes[0]:
            return
        m = 0.5 * (g.flow_magnitude(i, j) + g.flow_magnitude(j, i))
        if m < cfg.keyframe_thresh:
            g.remove_keyframe(k)
            self.stats.keyframes_culled += 1

    def finish(self) -> None:
        """The model ends (end of the video or a break): ``final_iterations`` more BA iterations over the last
        window, then the loop closer sees the keyframes no later frame can cull any more."""
        if not self.initialized:
            return
        if self.cfg.final_iterations:
            self.window.optimize(self.cfg.final_iterations)
        if self.loops is not None:
            with self.timer.stage("loop"):
                self.loops.finish()

    # -- output ------------------------------------------------------------
    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame indices, R, t) of every frame this model accepted."""
        return self.graph.all_poses()
