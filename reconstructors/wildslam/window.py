"""The sliding-window bundle adjustment of one model: the patch graph's recent edges as a
:class:`~reconstructors.wildslam.backend.ba.BAProblem`, solved, written back, outliers dropped."""

import numpy as np

from reconstructors.wildslam.backend import ba
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.depth_state import BAPrior, DepthPriorState
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.hold import TurnHold
from wildbench.core.timing import Stopwatch


class WindowBA:
    """Builds and solves the window's BA over the graph, with the depth prior or the hold's terms."""

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph, hold: TurnHold, depth: DepthPriorState,
                 timer: Stopwatch):
        self.cfg, self.graph, self.hold, self.depth, self.timer = cfg, graph, hold, depth, timer
        #: The BA's per-patch inverse-depth prior (part 2's depth-regularised BA, paper Eq. 2), or None.
        self.depth_prior: BAPrior | None = None

    def problem(self, poses: bool = True, upto: int | None = None
                ) -> tuple[ba.BAProblem, np.ndarray, np.ndarray, np.ndarray]:
        """The compact BA problem of the current window (the whole graph before the model started; only frames
        <= ``upto`` when given): ``(problem, edge ids, patch ids, frames)``."""
        g, cfg = self.graph, self.cfg
        ok = g.e_weight > 0
        if upto is not None:
            ok &= (g.host(g.e_patch) <= upto) & (g.e_frame <= upto)
        use = np.flatnonzero(ok)
        window = np.asarray(g.window(cfg.optimization_window if g.poses_valid else len(g.keyframes)))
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

    def optimize(self, iterations: int, poses: bool = True, reject: bool = True, upto: int | None = None) -> None:
        """``iterations`` LM iterations of the window (depths only unless ``poses``); with ``reject``, edges
        over ``outlier_px`` made before the newest frame are dropped."""
        g, cfg = self.graph, self.cfg
        if not np.any(g.e_weight > 0):
            return
        with self.timer.stage("ba"):
            pb, use, patches, frames = self.problem(poses, upto)
            if len(use) == 0:
                return
            prior = None
            if self.depth_prior is not None:
                values, weights = self.depth_prior(g, patches)
                has = np.flatnonzero(np.asarray(weights) > 0)
                prior = ba.DepthPrior(patch=has, value=np.asarray(values)[has], weight=np.asarray(weights)[has])
                if self.depth.scale_frame is not None and np.any(g.host(patches[has]) == self.depth.scale_frame):
                    pb.scale_anchor = None  # the scale frame's prior (alpha fixed) holds the scale
            prior = self.hold.depth_prior(patches, prior)
            by_depth = poses and self.hold.choose_gauge(pb, patches)
            res = ba.solve(pb, ba.BAOptions(iterations=iterations, robust=cfg.robust_loss,
                                            robust_scale=cfg.robust_scale), prior)
            if poses and not by_depth:  # the scale is observed: what the next turn in place will hold
                self.hold.observe_scale(patches, res.inv_depth, res.R, res.t)
            g.R[frames[pb.free]], g.t[frames[pb.free]] = res.R[pb.free], res.t[pb.free]
            g.inv_depth[patches] = res.inv_depth
            if reject:
                bad = np.zeros(len(g.e_weight), dtype=bool)
                # edges made for this frame are judged after one more frame of optimisation
                bad[use] = (res.residual > cfg.outlier_px) & (g.e_created[use] < g.counter)
                g.keep_edges(~bad)

    def residuals(self) -> np.ndarray:
        """Reprojection errors (px) of every live edge in front of its camera."""
        g = self.graph
        ok = g.e_weight > 0
        uv, front = g.reproject(g.e_patch[ok], g.e_frame[ok])
        return np.linalg.norm(uv - g.e_target[ok], axis=1)[front]
