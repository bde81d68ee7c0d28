"""One model's visual odometry: DPVO-style patch VO on the CPU (:class:`PatchVO`).

Per frame: predict the pose (damped linear motion model, or a relocalisation's pose), track the live
patches into the new frame and the new frame's patches back into the last keyframes (frontend), refine the
pose by PnP on the tracked patches, add the new patches, run a few LM iterations of the window BA
(backend), drop outlier edges, cull a redundant keyframe and retire old edges.  Before that, frames are
collected until the camera has moved (median flow) and ``init_frames`` are kept; the model then starts by
the methods ``init`` names (depth prior, two-view essential matrix, the self-calibration's SfM model).  At
the end every frame gets a pose (non-keyframes through their stored relative poses).  A frame that cannot be
tracked raises :class:`TrackingLost`; what happens then (relocalisation, a new model) is
:mod:`reconstructors.wildslam.sweep`'s job.
"""


import time
from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

from reconstructors.priors.scale import align_scale_median, align_scale_pairs, prior_inverse_depths, sample_depth
from reconstructors.wildslam.backend import ba
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend.base import CorrespondenceEstimator
from reconstructors.wildslam.frontend.patches import sample_patches, select_patches
from reconstructors.wildslam.graph import Edges, PatchGraph
from reconstructors.wildslam.hold import TurnHold
from reconstructors.wildslam.lie import interpolate, relative, se3_exp, se3_log, so3_exp, so3_log
from wildbench.core.geometry import camera_centers
from wildbench.core.timing import Stopwatch



class TrackingLost(Exception):
    """The current model cannot continue; ``reason`` says why."""

    def __init__(self, frame: int, reason: str):
        super().__init__(reason)
        self.frame, self.reason = frame, reason


@dataclass(kw_only=True)
class VOStats:
    frames_offered: int = 0
    frames_dropped_before_init: int = 0
    keyframes_culled: int = 0
    max_probe_flow: float = 0.0
    max_patches: int = 0
    init_error: str = ""
    pnp_jumps_refused: int = 0
    #: Frames whose centre was held: a rotation alone explained their tracked patches (turns in place, pans).
    frames_rotation_dominant: int = 0
    #: BA runs whose scale, with no baseline to fix it, was set by the ground plane (``depth_hold_ground``).
    ground_gauges: int = 0


class PatchVO:
    """One model's visual odometry over the patch graph."""

    def __init__(self, cfg: WildSlamConfig, K: np.ndarray, width: int, height: int, n_frames: int,
                 estimator: CorrespondenceEstimator, timer: Stopwatch | None = None):
        self.cfg = cfg
        self.graph = PatchGraph(n_frames=n_frames, n_patches=cfg.n_patches, patch_size=cfg.patch_size,
                                appearance_size=cfg.appearance_size, K=K, width=width, height=height)
        self.estimator = estimator
        self.timer = timer or Stopwatch(time.process_time)
        self.initialized = False
        self.stats = VOStats()
        #: Optional per-patch inverse-depth prior for the BA (part 2's depth-regularised BA, paper Eq. 2):
        #: ``depth_prior(graph, patch_ids) -> (values, weights)``, weight 0 = no prior for that patch.
        self.depth_prior: Callable[[PatchGraph, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
        self.border = max(cfg.appearance_size // 2 + 1, cfg.patch_size // 2 + 1, 4)
        # depth prior state (see :meth:`enable_depth_prior`)
        self.prior_inv = np.zeros(len(self.graph.inv_depth))  # aligned prior inverse depth per patch
        self.prior_has = np.zeros(len(self.graph.inv_depth), dtype=bool)
        self.depth_alpha: dict[int, float] = {}  # frame -> alpha_i (z ~= alpha_i * D_i)
        self._pending_depth: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}  # before initialisation
        self._prior_enabled = False
        #: Frame whose prior keeps its alpha (1) in every BA: it carries the scale of a model started from the
        #: depth prior (:meth:`_initialize_from_depth`); None for a two-view start.
        self._scale_frame: int | None = None
        #: The low-parallax hold through turns in place and pans (``depth_hold``; off with a depth prior).
        self.hold = TurnHold(cfg, self.graph, self.stats)
        #: How the model started: "depth", "two_view" or "sfm" (see :meth:`_initialize`).
        self.init_method = ""
        #: Poses of a structure-from-motion model by VO frame number, and its median scene depth, for
        #: ``init=sfm`` (:meth:`_initialize_from_sfm`); empty when the run has none.
        self.sfm_poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.sfm_depth = 1.0
        #: Loop closure of this model (:class:`~reconstructors.wildslam.loops.LoopCloser`), when ``loop=on``.
        self.loops: Any = None
        self.min_distance = 0.5 * np.sqrt(width * height / cfg.n_patches)
        #: Cells of the patch selection grid (``patch_grid`` cells of about equal area, image aspect).
        self.patch_grid: tuple[int, int] | None = None
        if cfg.patch_grid > 1:
            cols = max(1, int(round(np.sqrt(cfg.patch_grid * width / height))))
            self.patch_grid = (cols, max(1, int(round(cfg.patch_grid / cols))))

    # -- depth prior (paper Sec. III-B.3, Eq. 2) -----------------------------
    def enable_depth_prior(self) -> None:
        """Use the depth maps given to :meth:`step`: per-frame alignment, patch initialisation, BA prior.

        Each new frame's map ``D_i`` is aligned once its pose is localised: ``alpha_i = median_k(z_k /
        D_i(x_k))`` over the earlier keyframes' patches tracked into it (``z_k`` their depth in frame i,
        ``x_k`` their tracked pixel; :func:`~reconstructors.priors.scale.align_scale_pairs`), falling back to
        the paper's ``median(1 / P[d]) / median(D_i)`` over the last 3 keyframes' patches and the kept
        pixels (:func:`align_scale_median`; it biased each new frame's depths by the difference between
        patch and whole-image depth statistics and drifted the scale).  Its patches start at ``1 / (alpha_i *
        D_i(x))`` (nearest pixel, OpenCV pixel centres), the others at DPVO's median.  Frames kept before
        initialisation are aligned after it, per patch (:func:`align_scale_pairs`), without changing their
        depths.  The BA adds ``mu * (P[d] - v) / v`` per patch with a prior ``v`` (``depth_weight`` = mu).
        """
        self._prior_enabled = True
        self.hold.enabled = False  # the prior holds depths and scale
        mu = float(self.cfg.depth_weight)

        def prior(graph: PatchGraph, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            v = self.prior_inv[ids].copy()
            has = self.prior_has[ids] & (v > 0)
            if self.cfg.depth_realign:
                # alpha of each host frame re-estimated from its patches' current depths (per-patch pairs)
                hosts = graph.host(ids)
                for h in np.unique(hosts[has]):
                    if h == self._scale_frame:
                        continue
                    sel = has & (hosts == h)
                    ratio = np.median(graph.inv_depth[ids[sel]] / v[sel])
                    v[sel] *= ratio
            w = np.zeros(len(ids))
            w[has] = (mu / v[has]) ** 2
            c = self.cfg.depth_robust
            if c > 0:  # Cauchy IRLS weight of the relative residual at the current depths (once per BA call)
                r = (graph.inv_depth[ids[has]] - v[has]) / v[has]
                w[has] /= 1.0 + (r / c) ** 2
            return v, w

        if mu > 0:
            self.depth_prior = prior

    def _attach_depth(self, f: int, depth: np.ndarray | None, mask: np.ndarray | None) -> None:
        if not self._prior_enabled or depth is None:
            return
        if not self.initialized:
            self._pending_depth[f] = (depth, mask)
            return
        self._align_frame_depth(f, depth, mask)

    def _align_frame_depth(self, f: int, depth: np.ndarray, mask: np.ndarray | None) -> bool:
        """Align ``D_f`` to the localised frame ``f`` and initialise its patches from it (see
        :meth:`enable_depth_prior`); False when neither alignment has enough samples."""
        g = self.graph
        # alpha_f from the tracked patches of earlier keyframes: their depth in frame f (localised pose)
        # against D_f at their tracked pixels (per-pair median); the paper's whole-image median as fallback
        # (earlier hosts only: before initialisation, later kept frames also have edges into f)
        sel = np.flatnonzero((g.e_frame == f) & (g.e_weight > 0) & (g.host(g.e_patch) < f))
        p = g.e_patch[sel]
        h = g.host(p)
        R_fh, t_fh = relative(np.repeat(g.R[f][None], len(p), 0), np.repeat(g.t[f][None], len(p), 0), g.R[h], g.t[h])
        P = np.einsum("nij,nj->ni", R_fh, g.bearing(p)) + t_fh * g.inv_depth[p][:, None]
        inv_f = np.where(P[:, 2] > 1e-9, g.inv_depth[p] / np.maximum(P[:, 2], 1e-9), np.nan)
        al = align_scale_pairs(sample_depth(depth, g.e_target[sel], pixel_centre=0.0), inv_f)
        if not al.ok:
            recent = g.patch_ids(g.keyframes[-4:-1])
            al = align_scale_median(depth, g.inv_depth[recent], keep=mask)
        if not al.ok:
            return False
        alpha = float(al.alpha)
        ids = g.patch_ids([f])
        fallback = float(g.inv_depth[ids[0]]) if len(ids) else 1.0
        inv, has = prior_inverse_depths(depth, g.centre[ids], alpha, fallback=fallback, pixel_centre=0.0)
        g.inv_depth[ids] = inv
        self.prior_inv[ids], self.prior_has[ids] = inv, has
        self.depth_alpha[f] = alpha
        return True

    def _align_pending_depth(self) -> None:
        """After initialisation: priors for the kept frames, aligned per patch to the initial BA's depths."""
        g = self.graph
        for k, (depth, _mask) in self._pending_depth.items():
            if not g.is_keyframe[k]:
                continue
            ids = g.patch_ids([k])
            D = sample_depth(depth, g.centre[ids], pixel_centre=0.0)
            al = align_scale_pairs(D, g.inv_depth[ids])
            if not al.ok:
                continue
            has = np.isfinite(D)
            self.prior_inv[ids[has]] = 1.0 / (al.alpha * D[has])
            self.prior_has[ids[has]] = True
            self.depth_alpha[k] = float(al.alpha)
        self._pending_depth.clear()

    def map_moved(self, frames: np.ndarray, scale: np.ndarray) -> None:
        """The graph's keyframes ``frames`` were moved and their depths scaled by ``scale``
        (:meth:`PatchGraph.apply_similarity`, a pose-graph optimisation): keep the VO's state consistent.  The
        ground plane moves with the keyframe it was fitted from (or is dropped when that frame is no keyframe
        any more: the next walk fits it again)."""
        self.scale_depth_prior(frames, scale)
        self.hold.map_moved(frames, scale)

    def scale_depth_prior(self, frames: np.ndarray, scale: np.ndarray) -> None:
        """Keep the prior consistent with :meth:`PatchGraph.apply_similarity` (depths of frame i times s_i)."""
        n = self.graph.n_patches
        for f, s in zip(np.asarray(frames).tolist(), np.asarray(scale, dtype=np.float64).tolist()):
            self.prior_inv[f * n:(f + 1) * n] /= s
            if f in self.depth_alpha:
                self.depth_alpha[f] *= s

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
            self._attach_depth(f, depth, mask)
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
            self._attach_depth(f, depth, mask)
        # forward edges: live patches of the last keyframes into the new frame
        window = g.keyframes[:-1] if not self.initialized else g.keyframes[-cfg.patch_lifetime - 1:-1]
        src = g.patch_ids(window)
        n_fwd = self._track(Edges(patch=src, frame=np.full(len(src), f)))
        if n_fwd < cfg.min_tracked:
            raise TrackingLost(f, f"frame {f}: only {n_fwd} patches tracked into it (< min_tracked={cfg.min_tracked})")
        if self.initialized:
            with self.timer.stage("pose"):
                self._localize(f)
                if self.hold.hold_centre(f) or self.hold.after_turn():
                    self.hold.start_on_ground(f)  # a turn in place, or the first frame after it
            self._attach_depth(f, depth, mask)
        # backward edges: the new frame's patches into the last keyframes, nearest first (chained)
        new = g.patch_ids([f])
        for j in reversed(g.keyframes[-cfg.backward_edges - 1:-1]):
            self._track(Edges(patch=new, frame=np.full(len(new), j)))
        if not self.initialized:
            if len(g.keyframes) >= cfg.init_frames:
                self._initialize(f)
            return True
        self._optimize(cfg.ba_iterations)
        self.stats.frames_rotation_dominant += int(g.centre_held[f])
        n_in = int(np.sum((g.e_frame == f) & (g.e_weight > 0)))
        if n_in < cfg.min_tracked:
            raise TrackingLost(f, f"frame {f}: {n_in} edges left after outlier rejection (< min_tracked)")
        with self.timer.stage("keyframes"):
            self._cull_keyframe()
            g.retire_edges(cfg.removal_window)
        return True

    def _localize(self, f: int, hosts_before: int | None = None) -> bool:
        """Refine the motion-model prediction of the new frame by robust PnP on its forward edges (patches
        with their current depths as 3D points); the prediction stays when PnP finds too few inliers.
        Edges PnP marks as outliers are dropped before the BA sees them.  Returns whether PnP succeeded."""
        cfg, g = self.cfg, self.graph
        # a patch the BA pushed to its inverse-depth floor fits any translation: with many of them RANSAC
        # takes a wild translation that only those far patches support (a 250x step on a turn, measured)
        sel = (g.e_frame == f) & (g.e_weight > 0) & (g.inv_depth[g.e_patch] > cfg.pnp_far_factor * ba.BAOptions.min_inv_depth)
        if hosts_before is not None:
            sel &= g.host(g.e_patch) < hosts_before
        # first only patches whose depth rests on several observations (a fresh patch's depth is still close
        # to its median initialisation and would bias the translation), then all of them: in a fast turn the
        # mature patches are the oldest tracks, chained through several frames, and can be the wrong ones
        n_obs = np.bincount(g.e_patch, minlength=len(g.inv_depth))
        mature = sel & (n_obs[g.e_patch] >= cfg.pnp_min_observations)
        candidates = [mature, sel] if mature.sum() >= max(cfg.min_tracked, 6) and mature.sum() < sel.sum() else [sel]
        solution = None
        for use in candidates:
            solution = self._pnp(f, np.flatnonzero(use))
            if solution is not None:
                break
        if solution is None:
            return False
        sel, rvec, tvec, inliers = solution
        R, t = cv2.Rodrigues(rvec)[0], tvec.ravel()
        if self._implausible_jump(f, R, t):
            self.stats.pnp_jumps_refused += 1
            return False
        g.R[f], g.t[f] = R, t
        drop = np.ones(len(sel), dtype=bool)
        drop[inliers.ravel()] = False
        keep = np.ones(len(g.e_patch), dtype=bool)
        keep[sel[drop]] = False
        g.keep_edges(keep)
        return True

    def _recent_step(self) -> float:
        """Mean distance between the centres of the last (up to) 11 keyframes before the newest one."""
        g = self.graph
        recent = g.keyframes[:-1][-11:]
        if len(recent) < 2:
            return 0.0
        centres = camera_centers(g.R[recent], g.t[recent])
        return float(np.mean(np.linalg.norm(np.diff(centres, axis=0), axis=1)))

    def _implausible_jump(self, f: int, R: np.ndarray, t: np.ndarray) -> bool:
        """Whether pose (R, t) puts frame ``f`` more than ``pnp_max_jump`` recent keyframe steps away from its
        prediction (the current pose of ``f``); never with fewer than two keyframe steps to compare."""
        if len(self.graph.keyframes) < 4:
            return False
        g, mean_step = self.graph, self._recent_step()
        allowed = self.cfg.pnp_max_jump * mean_step
        allowed = max(allowed, self.hold.jump_allowance())  # the walk after a turn in place: recent steps are 0
        if allowed <= 0.0:
            return False
        jump = float(np.linalg.norm(R.T @ t - g.R[f].T @ g.t[f]))
        return jump > allowed

    def _pnp(self, f: int, sel: np.ndarray):
        """Robust PnP of frame ``f`` on edges ``sel`` (patches at their current depths): ``(sel, rvec, tvec,
        inliers)``, or None when too few edges, or too few inliers (``pnp_min_inlier_ratio``)."""
        cfg, g = self.cfg, self.graph
        if len(sel) < max(cfg.min_tracked, 6):
            return None
        p = g.e_patch[sel]
        h = g.host(p)
        Xc = g.bearing(p) / g.inv_depth[p][:, None]
        Xw = np.einsum("nji,nj->ni", g.R[h], Xc - g.t[h])
        rvec0 = cv2.Rodrigues(g.R[f])[0]
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            Xw.astype(np.float64), g.e_target[sel].astype(np.float64), g.K, None, rvec=rvec0.copy(),
            tvec=g.t[f].reshape(3, 1).copy(), useExtrinsicGuess=True, iterationsCount=100,
            reprojectionError=cfg.outlier_px, confidence=0.99, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inliers is None or len(inliers) < max(cfg.min_tracked, cfg.pnp_min_inlier_ratio * len(sel)):
            return None
        return sel, rvec, tvec, inliers

    # -- initialisation ----------------------------------------------------
    def _initialize(self, f: int) -> None:
        """Start the model from the kept frames, by the methods ``init`` names, in order: ``auto`` starts
        from the depth maps when the run has a depth prior (:meth:`_initialize_from_depth`, no parallax
        needed) and falls back to the two-view start (:meth:`_initialize_two_view`), without a prior it
        is two-view only.  While every method fails the model waits for more kept frames, up to
        ``init_max_frames``."""
        cfg, g = self.cfg, self.graph
        if cfg.init == "auto":
            methods = ("depth", "two_view", "sfm") if self._prior_enabled else ("two_view", "sfm")
        else:
            methods = (cfg.init,)
        starts = {"depth": self._initialize_from_depth, "two_view": self._initialize_two_view,
                  "sfm": self._initialize_from_sfm}
        failures: list[str] = []
        for method in methods:
            if method == "depth" and not self._prior_enabled:
                failures.append("depth: the run has no depth prior")
                continue
            if method == "sfm" and not self.sfm_poses:
                failures.append("sfm: the run has no structure-from-motion model (known intrinsics skip it)")
                continue
            with self.timer.stage("init"):
                reason = starts[method]()
            if reason is None:
                self.stats.init_error = "; ".join(failures)
                self.init_method = method
                self._finish_initialization()
                if method == "two_view" and self._prior_enabled:
                    self._align_pending_depth()
                return
            failures.append(f"{method.replace('_', '-')}: {reason}")
        self.stats.init_error = "; ".join(failures)
        if len(g.keyframes) >= cfg.init_max_frames:
            raise TrackingLost(f, f"initialisation failed after {len(g.keyframes)} frames: {self.stats.init_error}")

    def _initialize_two_view(self) -> str | None:
        """Two-view start between the first kept frame and the newest one that still shares enough tracks
        and parallax with it, then a BA over all kept frames; None on success, else why it failed."""
        cfg, g = self.cfg, self.graph
        kf = g.keyframes
        a = kf[0]
        reason = "no frame shares tracks with the first one"
        for b in reversed(kf[1:]):
            sel = (g.e_frame == b) & (g.host(g.e_patch) == a) & (g.e_weight > 0)
            reason = self._two_view(a, b, g.e_patch[sel], g.e_target[sel])
            if reason is None or reason.startswith("median parallax"):
                break  # an older b has even less parallax
        if reason is not None:
            return reason
        # frames up to b: depths first (poses fixed), then everything; the kept frames after b are then
        # resected one by one (PnP on the patches already reconstructed) and refined; outliers are
        # judged only at the end
        self._optimize(5, poses=False, reject=False, upto=b)
        self._optimize(cfg.init_iterations, reject=False, upto=b)
        for k in [k for k in kf if k > b]:
            self._localize(k, hosts_before=k)
            self._optimize(5, poses=False, reject=False, upto=k)
            self._optimize(3, reject=False, upto=k)
        return self._settle()

    def _settle(self) -> str | None:
        """The last BA of every start: all kept frames, then once more with outliers dropped; None when it
        converged, else why not."""
        self._optimize(self.cfg.init_iterations, reject=False)
        self._optimize(self.cfg.init_iterations)
        res = self._residuals()
        if len(res) == 0 or np.median(res) > 1.0:
            return f"initial BA did not converge (median residual {np.median(res) if len(res) else np.inf:.2f} px)"
        return None

    def _initialize_from_sfm(self) -> str | None:
        """Start from the self-calibration's model (no parallax of the VO's own needed): the kept frames it
        registered take its poses, the others the pose interpolated between their nearest registered ones by
        frame number (the nearest one outside them); every patch starts at the model's median scene depth,
        the depths are fitted with the poses held, then the BA refines all.  Returns None on success, else why
        it failed."""
        g = self.graph
        kf = np.asarray(g.keyframes)
        known = np.asarray([k for k in kf if int(k) in self.sfm_poses])
        if len(known) < 2:
            return f"{len(known)} of the {len(kf)} kept frames are in the model (need 2)"
        C = np.stack([-self.sfm_poses[int(k)][0].T @ self.sfm_poses[int(k)][1] for k in known])
        if np.max(np.linalg.norm(C - C[0], axis=1)) < 1e-6 * self.sfm_depth:
            return "the model's cameras of the kept frames coincide (no baseline)"
        for k in kf:
            hi = int(np.searchsorted(known, k))
            a, b = known[max(hi - 1, 0)], known[min(hi, len(known) - 1)]
            if k <= known[0] or k >= known[-1] or a == b:
                g.R[k], g.t[k] = self.sfm_poses[int(known[0] if k <= known[0] else known[-1])]
                continue
            g.R[k], g.t[k] = interpolate(*self.sfm_poses[int(a)], *self.sfm_poses[int(b)], (k - a) / (b - a))
        # the model's world becomes the VO's: the first kept frame (the BA's fixed pose) keeps its place
        g.inv_depth[g.patch_ids(kf)] = 1.0 / self.sfm_depth
        if self.hold.enabled:  # the model's scene depth, from its multi-view points: the common depth to hold
            self.hold.common_inv = 1.0 / self.sfm_depth
        self._optimize(8, poses=False, reject=False)
        return self._settle()

    def _finish_initialization(self) -> None:
        self.initialized = True
        self.graph.poses_valid = True

    def _initialize_from_depth(self) -> str | None:
        """Start the model from the depth prior (no parallax needed): the first kept frame's patches take
        their depths from its map as they are (``alpha = 1``: the map's scale becomes the model's, and this
        frame's prior keeps it in every BA), each later kept frame is localised by PnP on the patches
        before it and its own map aligned and sampled (:meth:`_align_frame_depth`), then the BA with the
        prior refines all.  Returns None on success, else why it failed (the graph may have changed; the
        caller then keeps waiting or gives up as for a failed two-view start)."""
        cfg, g = self.cfg, self.graph
        kf = list(g.keyframes)
        a = kf[0]
        missing = [k for k in kf if k not in self._pending_depth]
        if a in missing:
            return f"frame {a} has no depth map"
        depth_a, _mask = self._pending_depth[a]
        ids = g.patch_ids([a])
        D = sample_depth(depth_a, g.centre[ids], pixel_centre=0.0)
        good = np.isfinite(D) & (D > 0)
        if good.sum() < cfg.min_tracked:
            return f"frame {a}: only {int(good.sum())} patches have a prior depth (< min_tracked={cfg.min_tracked})"
        inv, has = prior_inverse_depths(depth_a, g.centre[ids], 1.0, fallback=float(np.median(1.0 / D[good])),
                                        pixel_centre=0.0)
        g.inv_depth[ids] = inv
        self.prior_inv[ids], self.prior_has[ids] = inv, has
        self.depth_alpha[a] = 1.0
        self._scale_frame = a
        localized = 0
        for prev, k in zip(kf[:-1], kf[1:]):
            g.R[k], g.t[k] = g.R[prev], g.t[prev]  # PnP starts from the previous kept frame
            localized += self._localize(k, hosts_before=k)
            if k in self._pending_depth:
                self._align_frame_depth(k, *self._pending_depth[k])
        if localized < (len(kf) - 1) / 2:
            self._scale_frame = None
            return f"PnP on the prior depths localised only {localized} of {len(kf) - 1} kept frames"
        self._optimize(5, poses=False, reject=False)
        failed = self._settle()
        if failed is not None:
            self._scale_frame = None
            return failed
        self._pending_depth.clear()
        return None

    def _two_view(self, a: int, b: int, pa: np.ndarray, xb: np.ndarray) -> str | None:
        """Set poses of all init keyframes and depths of their patches from an essential matrix; returns an
        error message when the geometry is degenerate."""
        cfg, g = self.cfg, self.graph
        if len(pa) < 30:
            return f"only {len(pa)} patches tracked from frame {a} to {b}"
        Kinv = np.linalg.inv(g.K)
        na = g.bearing(pa)[:, :2]
        nb = (np.c_[xb, np.ones(len(xb))] @ Kinv.T)[:, :2]
        E, inl = cv2.findEssentialMat(na, nb, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                      threshold=1.0 / g.K[0, 0])
        if E is None or E.shape != (3, 3):
            return "essential matrix estimation failed"
        n_ok, R, t, inl2, X = cv2.recoverPose(E, na, nb, np.eye(3), distanceThresh=1e6, mask=inl.copy())
        good = inl2.ravel() > 0
        if good.sum() < 20:
            return f"only {int(good.sum())} essential-matrix inliers with positive depth"
        X = (X[:3] / X[3]).T[good]
        ra = np.c_[na[good], np.ones(good.sum())]
        C_b = -R.T @ t.ravel()
        rb = X - C_b
        cosang = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
        parallax = float(np.degrees(np.median(np.arccos(np.clip(cosang, -1, 1)))))
        if parallax < cfg.init_min_parallax_deg:
            return f"median parallax {parallax:.2f} deg < init_min_parallax_deg={cfg.init_min_parallax_deg} (rotation only?)"
        z = X[:, 2]
        if np.any(z <= 0):
            return "triangulated points behind the first camera"
        # poses: frame a at the origin, b from E (|t| = 1), the others inter-/extrapolated by frame index
        kf = np.asarray(g.keyframes)
        s = (kf - a) / max(b - a, 1)
        w = so3_log(R[None])[0]
        g.R[kf] = so3_exp(s[:, None] * w[None])
        g.t[kf] = s[:, None] * t.ravel()[None]
        g.R[a], g.t[a] = np.eye(3), np.zeros(3)
        g.R[b], g.t[b] = R, t.ravel()
        inv_med = float(np.median(1.0 / z))
        g.inv_depth[g.patch_ids(kf)] = inv_med
        g.inv_depth[pa[good]] = 1.0 / z
        return None

    # -- backend -----------------------------------------------------------
    def _problem(self, poses: bool = True, upto: int | None = None
                 ) -> tuple[ba.BAProblem, np.ndarray, np.ndarray, np.ndarray]:
        """The compact BA problem of the current window (only frames <= ``upto`` when given)."""
        g, cfg = self.graph, self.cfg
        ok = g.e_weight > 0
        if upto is not None:
            ok &= (g.host(g.e_patch) <= upto) & (g.e_frame <= upto)
        use = np.flatnonzero(ok)
        window = np.asarray(g.window(cfg.optimization_window if self.initialized else len(g.keyframes)))
        if upto is not None:
            window = window[window <= upto]
        window = window[window != g.keyframes[0]]
        if poses:
            # only patches seen by a free pose matter to the poses (the others' depths are decoupled)
            is_free = np.zeros(len(g.added), dtype=bool)
            is_free[window] = True
            touch = is_free[g.host(g.e_patch[use])] | is_free[g.e_frame[use]]
            relevant = np.zeros(len(g.inv_depth), dtype=bool)
            relevant[g.e_patch[use][touch]] = True
            use = use[relevant[g.e_patch[use]]]
        ep, ef = g.e_patch[use], g.e_frame[use]
        patches, p_idx = np.unique(ep, return_inverse=True)
        hosts = g.host(patches)
        frames, f_idx = np.unique(np.concatenate([hosts, ef]), return_inverse=True)
        free = np.isin(frames, window) if poses else np.zeros(len(frames), dtype=bool)
        if free.all():  # no edge reaches a fixed pose any more: hold the oldest pose in the problem
            free[0] = False
        anchor = None
        fixed = np.flatnonzero(~free)
        if poses and len(fixed) == 1 and free.any():
            anchor = (int(fixed[0]), int(np.flatnonzero(free)[0]))
        pb = ba.BAProblem(R=g.R[frames].copy(), t=g.t[frames].copy(), free=free, host=f_idx[:len(patches)],
                          bearing=g.bearing(patches), inv_depth=g.inv_depth[patches].copy(),
                          edge_patch=p_idx, edge_frame=f_idx[len(patches):], target=g.e_target[use],
                          weight=g.e_weight[use], K=(g.K[0, 0], g.K[1, 1], g.K[0, 2], g.K[1, 2]), scale_anchor=anchor,
                          rotation_only=g.centre_held[frames] if self.hold.enabled and poses else None)
        return pb, use, patches, frames

    def _optimize(self, iterations: int, poses: bool = True, reject: bool = True, upto: int | None = None) -> None:
        g, cfg = self.graph, self.cfg
        if not np.any(g.e_weight > 0):
            return
        with self.timer.stage("ba"):
            pb, use, patches, frames = self._problem(poses, upto)
            if len(use) == 0:
                return
            prior = None
            if self.depth_prior is not None:
                values, weights = self.depth_prior(g, patches)
                has = np.flatnonzero(np.asarray(weights) > 0)
                prior = ba.DepthPrior(patch=has, value=np.asarray(values)[has], weight=np.asarray(weights)[has])
                if self._scale_frame is not None and np.any(g.host(patches[has]) == self._scale_frame):
                    pb.scale_anchor = None  # the scale frame's prior (alpha fixed) holds the scale
            prior = self.hold.depth_prior(patches, prior)
            by_depth = poses and self.hold.choose_gauge(pb, patches)
            res = ba.solve(pb, ba.BAOptions(iterations=iterations, robust=cfg.robust_loss,
                                            robust_scale=cfg.robust_scale), prior)
            if poses and not by_depth:  # the scale is observed: what the next turn in place will hold
                self.hold.observe_scale(patches, res.inv_depth)
            g.R[frames[pb.free]], g.t[frames[pb.free]] = res.R[pb.free], res.t[pb.free]
            g.inv_depth[patches] = res.inv_depth
            if reject:
                bad = np.zeros(len(g.e_weight), dtype=bool)
                # edges made for this frame are judged after one more frame of optimisation
                bad[use] = (res.residual > cfg.outlier_px) & (g.e_created[use] < g.counter)
                g.keep_edges(~bad)

    def _residuals(self) -> np.ndarray:
        g = self.graph
        ok = g.e_weight > 0
        uv, front = g.reproject(g.e_patch[ok], g.e_frame[ok])
        return np.linalg.norm(uv - g.e_target[ok], axis=1)[front]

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
            self._optimize(self.cfg.final_iterations)
        if self.loops is not None:
            with self.timer.stage("loop"):
                self.loops.finish()

    # -- output ------------------------------------------------------------
    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame indices, R, t) of every frame this model accepted."""
        return self.graph.all_poses()
