"""The low-parallax hold (``depth_hold=on``): what keeps a model's centre, depths and scale through a turn in
place or a pan, where the images carry no parallax.

Four parts, all over the patch graph:

* a frame that a rotation alone explains keeps the previous keyframe's centre (:meth:`TurnHold.hold_centre`);
* patches born in such a frame that still show no parallax are held in the BA at a common inverse depth,
  the scene's median when the scale was last observed (:meth:`TurnHold.depth_prior`);
* when no baseline fixes the BA's scale (its fixed cameras share one centre), the common depth does
  (:meth:`TurnHold.choose_gauge`);
* the ground plane fitted below the camera to the walk before the turn gives the depths of the rays that meet
  it after the turn, in the model's own scale (:mod:`reconstructors.wildslam.ground`): held patches on it are
  held, and start, at its depth, and the free scale is the one that puts them there.

The VO calls these from its per-frame step and its BA (:mod:`reconstructors.wildslam.vo`); never with a depth
prior, which holds depths and scale by itself (:attr:`TurnHold.enabled`).
"""

from __future__ import annotations

import numpy as np

from reconstructors.wildslam.backend import ba
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.ground import GroundPlane, fit_ground_plane, ground_inv_depth
from reconstructors.wildslam.vo_stats import VOStats
from wildbench.core.geometry import camera_centers


class TurnHold:
    """The hold's state for one model: the common inverse depth, the ground plane, the last BA's held patches."""

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph, stats: VOStats):
        self.cfg, self.graph, self.stats = cfg, graph, stats
        #: Whether the hold applies (``depth_hold=on`` and no depth prior).
        self.enabled = cfg.depth_hold == "on"
        #: The scene's median inverse depth when the scale was last observed: low-parallax patches are held
        #: at it (:meth:`depth_prior`) and it fixes the scale while no baseline does (:meth:`choose_gauge`).
        self.common_inv: float | None = None
        self.held = np.zeros(0, dtype=bool)  # patches of the last BA problem held at their hold depth
        self.low_parallax = np.zeros(0, dtype=bool)  # ... explained by rotation alone (depth_hold_px)
        self.held_share = 0.0
        #: The plane under the camera when the scale was last observed (``depth_hold_ground``), or None.
        self.ground: GroundPlane | None = None
        #: (frame, normal in its camera axes, its height) of the keyframe :attr:`ground` was fitted from.
        self._ground_seen_from: tuple[int, np.ndarray, float] = (-1, np.zeros(3), 0.0)

    # -- per frame ------------------------------------------------------------
    def hold_centre(self, f: int) -> bool:
        """Rotation-dominant frame: when a rotation alone (the previous keyframe's centre kept) explains the
        frame's tracked patches as well as its full pose does (median within ``depth_hold_px``, or at least 90%
        as many edges within twice that), take the rotation and hold the centre in the BA: in a turn in place a
        translation fitted to tracking noise would only drift.  Returns whether it did."""
        cfg, g = self.cfg, self.graph
        if not self.enabled or self.common_inv is None:
            return False
        C_prev = camera_centers(g.R[g.keyframes[-2]][None], g.t[g.keyframes[-2]][None])[0]
        sel = np.flatnonzero((g.e_frame == f) & (g.e_weight > 0))
        if len(sel) < cfg.min_tracked:
            return False
        p, target = g.e_patch[sel], g.e_target[sel]
        world = np.einsum("nji,nj->ni", g.R[g.host(p)], g.bearing(p))  # directions, host rotation undone
        world /= np.linalg.norm(world, axis=1, keepdims=True)
        seen = np.c_[target, np.ones(len(sel))] @ np.linalg.inv(g.K).T
        seen /= np.linalg.norm(seen, axis=1, keepdims=True)
        uv, front = g.reproject(p, np.full(len(p), f))
        err_pose = np.where(front, np.linalg.norm(uv - target, axis=1), np.inf)
        use = np.ones(len(sel), dtype=bool)
        for _ in range(4):  # rotation-only fit (Kabsch) on all edges, then on the half or more it explains
            U, _, Vt = np.linalg.svd(seen[use].T @ world[use])
            R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
            err = self._rotation_error(R, world, target)
            use = err <= max(3.0 * cfg.depth_hold_px, np.median(err))
        near = 2.0 * cfg.depth_hold_px
        n_rot = int(np.sum(err < near))
        if n_rot < 6 or (np.median(err) >= cfg.depth_hold_px and n_rot < 0.9 * np.sum(err_pose < near)):
            return False
        g.R[f], g.t[f] = R, -R @ C_prev
        g.centre_held[f] = True
        return True

    def _rotation_error(self, R: np.ndarray, world: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Pixel distance between ``target`` and the world directions ``world`` seen through rotation ``R``."""
        K = self.graph.K
        ray = world @ R.T
        z = np.where(ray[:, 2] > 1e-9, ray[:, 2], np.nan)
        uv = np.stack([K[0, 0] * ray[:, 0] / z + K[0, 2], K[1, 1] * ray[:, 1] / z + K[1, 2]], axis=1)
        return np.nan_to_num(np.linalg.norm(uv - target, axis=1), nan=np.inf)

    def after_turn(self) -> bool:
        """Whether the keyframe before the newest one kept its centre (the newest frame is in a turn in place
        or the first one after it)."""
        g = self.graph
        return self.enabled and len(g.keyframes) > 1 and bool(g.centre_held[g.keyframes[-2]])

    def start_on_ground(self, f: int) -> None:
        """The new patches of frame ``f`` (in a turn in place, or just after it) whose rays meet :attr:`ground`
        start at its depth (the others at the recent median): they then agree with the ground gauge, which
        fixes the scale from them, from their first BA."""
        ids = self.graph.patch_ids([f])
        target = self.ground_targets(ids)
        has = np.isfinite(target)
        self.graph.inv_depth[ids[has]] = target[has]

    def jump_allowance(self) -> float:
        """How far (model units) a PnP pose may always move in the walk after a turn in place, whose recent
        steps are 0: a tenth of the common depth; 0 otherwise."""
        if self.common_inv is None or not self.after_turn():
            return 0.0
        return 0.1 / self.common_inv

    # -- in the BA --------------------------------------------------------------
    def depth_prior(self, patches: np.ndarray, prior: "ba.DepthPrior | None") -> "ba.DepthPrior | None":
        """Add the hold to the BA's depth prior: patches of the problem (indices into ``patches``) born in a
        held frame whose observations all lie within ``depth_hold_px`` of their infinite-depth position are
        pulled to the ground's depth where their ray meets it, else to the common inverse depth, with
        ``depth_hold_weight``."""
        cfg, g = self.cfg, self.graph
        self.held = np.zeros(len(patches), dtype=bool)
        self.low_parallax = np.zeros(len(patches), dtype=bool)
        self.held_share = 0.0
        if not self.enabled or cfg.depth_hold_weight <= 0 or len(patches) == 0:
            return prior
        if self.common_inv is None:
            self.common_inv = float(np.median(g.inv_depth[patches]))
        self.low_parallax = g.rotation_parallax(patches) < cfg.depth_hold_px
        # only patches born in a held frame (a turn in place): elsewhere a small parallax still carries depth
        self.held = g.centre_held[g.host(patches)] & self.low_parallax
        idx = np.flatnonzero(self.held)
        self.held_share = len(idx) / len(patches)
        if len(idx) == 0:
            return prior
        value = np.full(len(idx), self.common_inv)
        on_ground = self.ground_targets(patches[idx])
        has = np.isfinite(on_ground)
        value[has] = on_ground[has]
        weight = (cfg.depth_hold_weight / value) ** 2
        if prior is None:
            return ba.DepthPrior(patch=idx, value=value, weight=weight)
        return ba.DepthPrior(patch=np.concatenate([prior.patch, idx]), value=np.concatenate([prior.value, value]),
                             weight=np.concatenate([prior.weight, weight]))

    def choose_gauge(self, pb: ba.BAProblem, patches: np.ndarray) -> bool:
        """Fix the scale by the common depth when neither the scale anchor nor the fixed poses have a
        baseline of at least ``depth_hold_baseline`` times the common depth (their cameras share one centre,
        as after a turn in place: the scale is free); by the ground plane's depths instead when at least
        ``min_tracked`` of the problem's patches look at it.  Returns whether it did."""
        if not self.enabled or self.common_inv is None or pb.free.all() or not pb.free.any():
            return False
        tol = self.cfg.depth_hold_baseline / self.common_inv
        C = camera_centers(pb.R, pb.t)
        if pb.scale_anchor is not None:
            a, b = pb.scale_anchor
            if np.linalg.norm(C[b] - C[a]) > tol:
                return False
        else:
            fixed = C[~pb.free]
            if np.max(np.linalg.norm(fixed - fixed.mean(axis=0), axis=1)) > tol:
                return False
        pb.scale_anchor = None
        pb.gauge_inv_depth = self.common_inv
        targets = self.ground_targets(patches)
        if np.isfinite(targets).sum() >= self.cfg.min_tracked:
            pb.gauge_targets = targets
            self.stats.ground_gauges += 1
        return True

    def observe_scale(self, patches: np.ndarray, inv_depth: np.ndarray, R: np.ndarray, t: np.ndarray) -> None:
        """After a BA whose scale a baseline fixed: the scene's depth now, for the next turn, from the patches
        not held; and the ground plane refitted to those that show parallax.  Not while most of them show no
        parallax (a pan: depths fitted to tracking noise say nothing), nor when the BA's cameras (``R``,
        ``t``) are too close together for that depth to show ``depth_hold_px`` of parallax (the widest
        baseline over the depth, in pixels): such a depth is not observed.  ``inv_depth`` are the BA's
        depths; the plane is placed with the graph's poses from before the BA's update (docs/results.md,
        "The ground plane carries the scale through a turn in place")."""
        if not self.enabled:
            return
        free = ~self.held
        if (free & ~self.low_parallax).sum() < 0.5 * free.sum():
            return
        seen = free if free.sum() >= self.cfg.min_tracked else np.ones(len(patches), dtype=bool)
        common_inv = float(np.median(inv_depth[seen]))
        C = camera_centers(R, t)
        baseline = float(np.max(np.linalg.norm(C[:, None, :] - C[None, :, :], axis=2)))
        if self.graph.K[0, 0] * baseline * common_inv < self.cfg.depth_hold_px:
            return
        self.common_inv = common_inv
        self._fit_ground(patches, inv_depth, free & ~self.low_parallax)

    def _fit_ground(self, patches: np.ndarray, inv_depth: np.ndarray, use: np.ndarray) -> None:
        """Refit :attr:`ground` to the world points of ``patches[use]`` (inverse depths ``inv_depth``) below
        the newest keyframe; a failed fit keeps the last plane."""
        if self.cfg.depth_hold_ground != "on" or use.sum() < 3:
            return
        g = self.graph
        p, d = patches[use], inv_depth[use]
        h = g.host(p)
        Xc = g.bearing(p) / d[:, None]
        Xw = np.einsum("nji,nj->ni", g.R[h], Xc - g.t[h])
        f = g.keyframes[-1]
        centre = camera_centers(g.R[f][None], g.t[f][None])[0]
        plane = fit_ground_plane(Xw, centre, g.R[f][1], seed=g.counter)
        if plane is not None:
            self.ground = plane
            self._ground_seen_from = (f, *plane.in_camera(g.R[f], g.t[f]))

    def ground_targets(self, patches: np.ndarray) -> np.ndarray:
        """Inverse depth at which each patch's ray (from its host) meets :attr:`ground`; NaN where it does not
        (or with no plane, or ``depth_hold_ground=off``)."""
        if self.ground is None or self.cfg.depth_hold_ground != "on" or len(patches) == 0:
            return np.full(len(patches), np.nan)
        g = self.graph
        h = g.host(patches)
        return ground_inv_depth(self.ground, g.R[h], g.t[h], g.bearing(patches), self.cfg.depth_hold_ground_deg)

    # -- after a pose-graph optimisation -------------------------------------------
    def map_moved(self, frames: np.ndarray, scale: np.ndarray) -> None:
        """The graph's keyframes ``frames`` were moved and their depths scaled by ``scale``: the ground plane
        moves with the keyframe it was fitted from (or is dropped when that frame is no keyframe any more:
        the next walk fits it again)."""
        if self.ground is None:
            return
        f, normal_cam, height = self._ground_seen_from
        hit = np.flatnonzero(np.asarray(frames) == f)
        g = self.graph
        if len(hit):
            self.ground = self.ground.moved_with(g.R[f], g.t[f], normal_cam, height, float(np.asarray(scale)[hit[0]]))
            self._ground_seen_from = (f, *self.ground.in_camera(g.R[f], g.t[f]))
        elif not g.is_keyframe[f]:
            self.ground = None
