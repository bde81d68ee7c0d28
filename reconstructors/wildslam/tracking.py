"""A new frame's pose from its tracked patches: robust PnP on the patches at their current depths, with the
safeguards a turn needs (mature patches first, far patches left out, implausible jumps refused)."""

import cv2
import numpy as np

from reconstructors.wildslam.backend import ba
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.hold import TurnHold
from reconstructors.wildslam.vo_stats import VOStats
from wildbench.core.geometry import camera_centers


class PoseTracker:
    """Localises frames in one model's patch graph."""

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph, hold: TurnHold, stats: VOStats):
        self.cfg, self.graph, self.hold, self.stats = cfg, graph, hold, stats

    def localize(self, f: int, hosts_before: int | None = None) -> bool:
        """Refine the current pose of frame ``f`` (the motion model's prediction) by robust PnP on its forward
        edges (only patches hosted before ``hosts_before`` when given); the pose stays when PnP finds too few
        inliers.  Edges PnP marks as outliers are dropped before the BA sees them.  Returns whether PnP
        succeeded."""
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
