"""How a model starts from its kept frames (``init=``): from the depth prior, from two views (essential
matrix), or from the self-calibration's structure-from-motion model.  Each start sets the kept frames' poses
and their patches' depths, then the window BA settles them; the model is started once one succeeds."""

import cv2
import numpy as np

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.depth_state import DepthPriorState
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.hold import TurnHold
from reconstructors.wildslam.lie import interpolate, so3_exp, so3_log
from reconstructors.wildslam.tracking import PoseTracker
from reconstructors.wildslam.vo_stats import TrackingLost, VOStats
from reconstructors.wildslam.window import WindowBA
from wildbench.core.timing import Stopwatch


class ModelStart:
    """The starts of one model over its patch graph."""

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph, depth: DepthPriorState, hold: TurnHold,
                 window: WindowBA, tracker: PoseTracker, stats: VOStats, timer: Stopwatch):
        self.cfg, self.graph, self.depth, self.hold = cfg, graph, depth, hold
        self.window, self.tracker, self.stats, self.timer = window, tracker, stats, timer
        #: How the model started: "depth", "two_view" or "sfm"; empty before.
        self.method = ""
        #: Poses of a structure-from-motion model by VO frame number, and its median scene depth, for
        #: ``init=sfm`` (:meth:`from_sfm`); empty when the run has none.
        self.sfm_poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.sfm_depth = 1.0
        #: The median parallax (degrees) of the last two-view geometry tested; None before one was.
        self.two_view_parallax_deg: float | None = None

    def attempt(self, f: int) -> bool:
        """Start the model from the kept frames (``f`` the newest), by the methods ``init`` names, in order:
        ``auto`` starts from the depth maps when the run has a depth prior (:meth:`from_depth`, no parallax
        needed) and falls back to the two-view start (:meth:`two_view`), then to the SfM model
        (:meth:`from_sfm`).  Returns whether the model started; while every method fails the model waits for
        more kept frames, up to ``init_max_frames``, then raises :class:`TrackingLost`."""
        cfg, g = self.cfg, self.graph
        if cfg.init == "auto":
            methods = ("depth", "two_view", "sfm") if self.depth.enabled else ("two_view", "sfm")
        else:
            methods = (cfg.init,)
        starts = {"depth": self.from_depth, "two_view": self.two_view, "sfm": self.from_sfm}
        failures: list[str] = []
        for method in methods:
            if method == "depth" and not self.depth.enabled:
                failures.append("depth: the run has no depth prior")
                continue
            if method == "sfm" and not self.sfm_poses:
                failures.append("sfm: the run has no structure-from-motion model (the camera was given, or the "
                                "self-calibration made it from homographies or the field-of-view prior)")
                continue
            with self.timer.stage("init"):
                reason = starts[method]()
            if reason is None:
                self.stats.init_error = "; ".join(failures)
                self.method = method
                g.poses_valid = True
                if method == "two_view" and self.depth.enabled:
                    self.depth.align_pending()
                return True
            failures.append(f"{method.replace('_', '-')}: {reason}")
        self.stats.init_error = "; ".join(failures)
        if len(g.keyframes) >= cfg.init_max_frames:
            raise TrackingLost(f, f"initialisation failed after {len(g.keyframes)} frames: {self.stats.init_error}")
        return False

    def two_view(self) -> str | None:
        """Two-view start between the first kept frame and the newest one that still shares enough tracks
        and parallax with it, then a BA over all kept frames; None on success, else why it failed."""
        cfg, g = self.cfg, self.graph
        kf = g.keyframes
        a = kf[0]
        reason = "no frame shares tracks with the first one"
        for b in reversed(kf[1:]):
            sel = (g.e_frame == b) & (g.host(g.e_patch) == a) & (g.e_weight > 0)
            reason = self._essential(a, b, g.e_patch[sel], g.e_target[sel])
            if reason is None or reason.startswith("median parallax"):
                break  # an older b has even less parallax
        if reason is not None:
            return reason
        # frames up to b: depths first (poses fixed), then everything; the kept frames after b are then
        # resected one by one (PnP on the patches already reconstructed) and refined; outliers are
        # judged only at the end
        self.window.optimize(5, poses=False, reject=False, upto=b)
        self.window.optimize(cfg.init_iterations, reject=False, upto=b)
        for k in [k for k in kf if k > b]:
            self.tracker.localize(k, hosts_before=k)
            self.window.optimize(5, poses=False, reject=False, upto=k)
            self.window.optimize(3, reject=False, upto=k)
        return self._settle()

    def from_sfm(self) -> str | None:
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
        self.window.optimize(8, poses=False, reject=False)
        return self._settle()

    def from_depth(self) -> str | None:
        """Start from the depth prior (no parallax needed): the first kept frame's patches take their depths
        from its map as they are (:meth:`DepthPriorState.start_first_frame`), each later kept frame is
        localised by PnP on the patches before it and its own map aligned and sampled, then the BA with the
        prior refines all.  Returns None on success, else why it failed (the graph may have changed; the
        caller then keeps waiting or gives up as for a failed two-view start)."""
        g, depth = self.graph, self.depth
        kf = list(g.keyframes)
        reason = depth.start_first_frame(kf[0])
        if reason is not None:
            return reason
        localized = 0
        for prev, k in zip(kf[:-1], kf[1:]):
            g.R[k], g.t[k] = g.R[prev], g.t[prev]  # PnP starts from the previous kept frame
            localized += self.tracker.localize(k, hosts_before=k)
            if k in depth.pending:
                depth.align_frame(k, *depth.pending[k])
        if localized < (len(kf) - 1) / 2:
            depth.scale_frame = None
            return f"PnP on the prior depths localised only {localized} of {len(kf) - 1} kept frames"
        self.window.optimize(5, poses=False, reject=False)
        failed = self._settle()
        if failed is not None:
            depth.scale_frame = None
            return failed
        depth.pending.clear()
        return None

    def _settle(self) -> str | None:
        """The last BA of every start: all kept frames, then once more with outliers dropped; None when it
        converged, else why not."""
        self.window.optimize(self.cfg.init_iterations, reject=False)
        self.window.optimize(self.cfg.init_iterations)
        res = self.window.residuals()
        if len(res) == 0 or np.median(res) > 1.0:
            return f"initial BA did not converge (median residual {np.median(res) if len(res) else np.inf:.2f} px)"
        return None

    def _essential(self, a: int, b: int, pa: np.ndarray, xb: np.ndarray) -> str | None:
        """Set poses of all kept frames and depths of their patches from the essential matrix between frames
        ``a`` and ``b`` (patches ``pa`` of ``a`` seen at ``xb`` in ``b``); returns why when the geometry is
        degenerate."""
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
        self.two_view_parallax_deg = parallax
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
