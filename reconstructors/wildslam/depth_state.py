"""The depth prior's state in one model (paper Sec. III-B.3, Eq. 2): per-frame alignment, patch depths, the
BA's prior term.

Each new frame's map ``D_i`` is aligned once its pose is localised: ``alpha_i = median_k(z_k / D_i(x_k))``
over the earlier keyframes' patches tracked into it (``z_k`` their depth in frame i, ``x_k`` their tracked
pixel; :func:`~reconstructors.priors.scale.align_scale_pairs`), falling back to the paper's ``median(1 /
P[d]) / median(D_i)`` over the last 3 keyframes' patches and the kept pixels (:func:`align_scale_median`; it
biased each new frame's depths by the difference between patch and whole-image depth statistics and drifted
the scale).  Its patches start at ``1 / (alpha_i * D_i(x))`` (nearest pixel, OpenCV pixel centres), the others
at DPVO's median.  Frames kept before the model starts are aligned after it, per patch
(:func:`align_scale_pairs`), without changing their depths.  The BA adds ``mu * (P[d] - v) / v`` per patch
with a prior ``v`` (``depth_weight`` = mu).
"""

from typing import Callable

import numpy as np

from reconstructors.priors.scale import align_scale_median, align_scale_pairs, prior_inverse_depths, sample_depth
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.graph import PatchGraph
from reconstructors.wildslam.lie import relative

#: ``prior(graph, patch_ids) -> (values, weights)`` of the BA's depth term; weight 0 = no prior for that patch.
BAPrior = Callable[[PatchGraph, np.ndarray], tuple[np.ndarray, np.ndarray]]


class DepthPriorState:
    """The aligned prior inverse depth of every patch, each frame's alignment, the maps kept before the start."""

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph):
        self.cfg, self.graph = cfg, graph
        n = len(graph.inv_depth)
        self.inv = np.zeros(n)  # aligned prior inverse depth per patch
        self.has = np.zeros(n, dtype=bool)
        self.alpha: dict[int, float] = {}  # frame -> alpha_i (z ~= alpha_i * D_i)
        #: Depth maps (and masks) of the frames kept before the model started, by frame.
        self.pending: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        #: Whether the run gives depth maps (:meth:`enable`).
        self.enabled = False
        #: Frame whose prior keeps its alpha (1) in every BA: it carries the scale of a model started from the
        #: depth prior (:meth:`start_first_frame`); None otherwise.
        self.scale_frame: int | None = None

    def enable(self) -> BAPrior | None:
        """Use the depth maps from now on; returns the BA's prior term, or None when ``depth_weight`` is 0
        (the maps then only initialise depths)."""
        self.enabled = True
        return self.ba_prior if self.cfg.depth_weight > 0 else None

    def ba_prior(self, graph: PatchGraph, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Prior inverse depths and weights of patches ``ids`` (``depth_realign``: each host frame's alpha
        re-estimated from its patches' current depths; ``depth_robust``: a Cauchy IRLS weight)."""
        mu = float(self.cfg.depth_weight)
        v = self.inv[ids].copy()
        has = self.has[ids] & (v > 0)
        if self.cfg.depth_realign:
            hosts = graph.host(ids)
            for h in np.unique(hosts[has]):
                if h == self.scale_frame:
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

    def attach(self, f: int, depth: np.ndarray | None, mask: np.ndarray | None) -> None:
        """Frame ``f``'s map: kept until the model starts, aligned at once after that."""
        if not self.enabled or depth is None:
            return
        if not self.graph.poses_valid:
            self.pending[f] = (depth, mask)
            return
        self.align_frame(f, depth, mask)

    def align_frame(self, f: int, depth: np.ndarray, mask: np.ndarray | None) -> bool:
        """Align ``D_f`` to the localised frame ``f`` and initialise its patches from it; False when neither
        alignment has enough samples."""
        g = self.graph
        # alpha_f from the tracked patches of earlier keyframes: their depth in frame f (localised pose)
        # against D_f at their tracked pixels (per-pair median); the paper's whole-image median as fallback
        # (earlier hosts only: before the start, later kept frames also have edges into f)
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
        self.inv[ids], self.has[ids] = inv, has
        self.alpha[f] = alpha
        return True

    def align_pending(self) -> None:
        """After a start without the prior: priors for the kept frames, aligned per patch to the start's depths."""
        g = self.graph
        for k, (depth, _mask) in self.pending.items():
            if not g.is_keyframe[k]:
                continue
            ids = g.patch_ids([k])
            D = sample_depth(depth, g.centre[ids], pixel_centre=0.0)
            al = align_scale_pairs(D, g.inv_depth[ids])
            if not al.ok:
                continue
            has = np.isfinite(D)
            self.inv[ids[has]] = 1.0 / (al.alpha * D[has])
            self.has[ids[has]] = True
            self.alpha[k] = float(al.alpha)
        self.pending.clear()

    def start_first_frame(self, a: int) -> str | None:
        """The start from the prior: frame ``a``'s patches take their depths from its map as they are (``alpha
        = 1``: the map's scale becomes the model's, and this frame's prior keeps it in every BA).  Returns None,
        or why it cannot (no map, too few patches with a depth)."""
        if a not in self.pending:
            return f"frame {a} has no depth map"
        g = self.graph
        depth_a, _mask = self.pending[a]
        ids = g.patch_ids([a])
        D = sample_depth(depth_a, g.centre[ids], pixel_centre=0.0)
        good = np.isfinite(D) & (D > 0)
        if good.sum() < self.cfg.min_tracked:
            return f"frame {a}: only {int(good.sum())} patches have a prior depth (< min_tracked={self.cfg.min_tracked})"
        inv, has = prior_inverse_depths(depth_a, g.centre[ids], 1.0, fallback=float(np.median(1.0 / D[good])),
                                        pixel_centre=0.0)
        g.inv_depth[ids] = inv
        self.inv[ids], self.has[ids] = inv, has
        self.alpha[a] = 1.0
        self.scale_frame = a
        return None

    def scale(self, frames: np.ndarray, scale: np.ndarray) -> None:
        """Keep the prior consistent with :meth:`PatchGraph.apply_similarity` (depths of frame i times s_i)."""
        n = self.graph.n_patches
        for f, s in zip(np.asarray(frames).tolist(), np.asarray(scale, dtype=np.float64).tolist()):
            self.inv[f * n:(f + 1) * n] /= s
            if f in self.alpha:
                self.alpha[f] *= s
