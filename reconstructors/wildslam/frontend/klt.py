"""Built-in correspondence estimator: pyramidal Lucas-Kanade (OpenCV), classical stand-in for DPVO's network.

For every requested edge (patch -> target frame) the patch is tracked from
its known position nearest to the target (the host centre, or the edge
already measured in the frame just before, so long edges are chained
through short gaps), starting from the current reprojection prediction
(``OPTFLOW_USE_INITIAL_FLOW``); before initialisation, or when fewer than
``retry_below`` of a pair's tracks survive (a sudden turn the motion model
did not predict), the seed is the global image shift from phase correlation
instead.  All points of one (reference frame, target
frame) pair go into one OpenCV call, and one more call tracks them back for
the forward-backward check.  The weight is
``exp(-(fb / fb_sigma)^2) * ncc`` where ``fb`` is the forward-backward error
and ``ncc`` the normalised cross-correlation between the patch's appearance
snippet in its host and the snippet at the target; targets failing either
threshold, leaving the image or landing on a masked pixel get weight 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from reconstructors.wildslam.frontend.base import ESTIMATORS
from reconstructors.wildslam.frontend.patches import ncc, sample_patches
from reconstructors.wildslam.graph import Edges, PatchGraph


@dataclass(kw_only=True)
class KLTOptions:
    window: int = 15
    levels: int = 3
    check_levels: int = -1  # pyramid levels of the backward check (-1: ``levels``)
    iterations: int = 30
    fb_max: float = 1.0
    fb_sigma: float = 0.5
    ncc_min: float = 0.5
    border: float = 2.0
    refine_from_host: bool = False
    refine_max: float = 1.5  # px
    retry_below: float = 0.0  # retry a frame pair from the image shift when fewer tracks than this survive
    max_gap: int = 0  # graph frames a forward track may have missed since its last measurement (0: any)
    lost_retry: str = "every"  # a lost forward track is tracked into every new frame, or "doubling" (see _skipped)


class KLTEstimator:
    """Pyramidal LK seeded by the reprojection, with forward-backward and appearance weights."""

    def __init__(self, options: KLTOptions | None = None):
        self.o = options or KLTOptions()
        self.calls = 0  # OpenCV LK calls made (two per frame pair, one where the forward call kept nothing)

    def _lk(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, init: np.ndarray, levels: int
            ) -> tuple[np.ndarray, np.ndarray]:
        o = self.o
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(
            a, b, pts.astype(np.float32).reshape(-1, 1, 2), init.astype(np.float32).reshape(-1, 1, 2).copy(),
            winSize=(o.window, o.window), maxLevel=levels, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, o.iterations, 0.01))
        self.calls += 1
        return nxt.reshape(-1, 2).astype(np.float64), status.reshape(-1).astype(bool)

    def _track(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, seed: np.ndarray, inside
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward LK from ``seed``, backward check of the tracks it kept (LK tracks each point on its own, so
        the others' are not needed); returns positions, fb errors (inf where not checked), accepted."""
        fwd, ok = self._lk(a, b, pts, seed, self.o.levels)
        ok &= inside(fwd, self.o.border)
        fb = np.full(len(pts), np.inf)
        checked = np.flatnonzero(ok)
        if len(checked):
            back, ok_b = self._lk(b, a, fwd[checked], pts[checked],
                                  self.o.check_levels if self.o.check_levels >= 0 else self.o.levels)
            fb[checked] = np.linalg.norm(back - pts[checked], axis=1)
            ok[checked] &= ok_b & (fb[checked] < self.o.fb_max)
        return fwd, fb, ok

    def _refine(self, graph: PatchGraph, edges: Edges, ref_frame: np.ndarray, targets: np.ndarray,
                weights: np.ndarray) -> None:
        """Re-align chained tracks against the patch's host image (one fine-level LK call per host/target
        pair, seeded by the chained result), so chaining errors do not accumulate along a track; a
        refinement that moves more than ``refine_max`` px is not trusted and the chained target stays."""
        host = graph.host(edges.patch)
        todo = (weights > 0) & (ref_frame != host)
        pair = host * (len(graph.added) + 1) + edges.frame
        o = self.o
        for key in np.unique(pair[todo]):  # one call per (host, target) pair
            sel = np.flatnonzero(todo & (pair == key))
            a, b = graph.images[int(host[sel[0]])], graph.images[int(edges.frame[sel[0]])]
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(
                a, b, graph.centre[edges.patch[sel]].astype(np.float32).reshape(-1, 1, 2),
                targets[sel].astype(np.float32).reshape(-1, 1, 2).copy(), winSize=(o.window, o.window), maxLevel=1,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, o.iterations, 0.01))
            self.calls += 1
            nxt = nxt.reshape(-1, 2).astype(np.float64)
            good = st.reshape(-1).astype(bool) & (np.linalg.norm(nxt - targets[sel], axis=1) < o.refine_max)
            targets[sel[good]] = nxt[good]

    def _skipped(self, graph: PatchGraph, edges: Edges, ref_frame: np.ndarray) -> np.ndarray:
        """Forward edges not tracked: the patch was not measured in ``missed`` of the graph's frames between its
        last measured position (or its host) and the target, and ``missed > max_gap`` (a track lost that long
        is not tried again), or, with ``lost_retry="doubling"``, ``missed + 1`` is not a power of two (a lost
        track is tried again 1, 2, 4, 8, ... frames after its last measurement).  Edges backward in time are
        always tracked."""
        kf = np.asarray(graph.keyframes)
        missed = np.searchsorted(kf, edges.frame, side="left") - np.searchsorted(kf, ref_frame, side="right")
        skip = np.zeros(len(edges), bool)
        if self.o.max_gap > 0:
            skip |= missed > self.o.max_gap
        if self.o.lost_retry == "doubling":
            skip |= (missed & (missed + 1)) != 0
        return (edges.frame > graph.host(edges.patch)) & skip

    def _shift(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Global translation from image ``a`` to ``b`` by phase correlation at 1/4 resolution."""
        k = 4
        size = (max(a.shape[1] // k, 8), max(a.shape[0] // k, 8))
        sa = cv2.resize(a, size, interpolation=cv2.INTER_AREA).astype(np.float32)
        sb = cv2.resize(b, size, interpolation=cv2.INTER_AREA).astype(np.float32)
        window = cv2.createHanningWindow(size, cv2.CV_32F)
        (dx, dy), _ = cv2.phaseCorrelate(sa, sb, window)
        return np.array([dx * a.shape[1] / size[0], dy * a.shape[0] / size[1]])

    def estimate(self, graph: PatchGraph, edges: Edges) -> tuple[np.ndarray, np.ndarray]:
        n = len(edges)
        targets, weights = np.zeros((n, 2)), np.zeros(n)
        if n == 0:
            return targets, weights
        pred, front = graph.reproject(edges.patch, edges.frame)
        ref_frame, ref_pos = graph.observations(edges.patch, edges.frame)
        w, h = graph.width, graph.height
        inside = lambda p, m: (p[:, 0] >= m) & (p[:, 0] <= w - 1 - m) & (p[:, 1] >= m) & (p[:, 1] <= h - 1 - m)
        seed = np.where((front & inside(pred, 0.0))[:, None], pred, ref_pos)
        pair = ref_frame * (len(graph.added) + 1) + edges.frame
        if self.o.max_gap > 0 or self.o.lost_retry != "every":  # lost tracks tried less often, or not again
            pair[self._skipped(graph, edges, ref_frame)] = -1
        for key in np.unique(pair[pair >= 0]):  # one LK call (plus its backward check) per frame pair
            sel = np.flatnonzero(pair == key)
            a, b = graph.images[int(ref_frame[sel[0]])], graph.images[int(edges.frame[sel[0]])]
            if not graph.poses_valid:  # before initialisation poses predict nothing: use the image shift
                seed[sel] = ref_pos[sel] + self._shift(a, b)
            fwd, fb, ok = self._track(a, b, ref_pos[sel], seed[sel], inside)
            if graph.poses_valid and ok.mean() < self.o.retry_below:
                # the prediction failed (e.g. a sudden turn): retry the lost tracks from the image shift
                lost = np.flatnonzero(~ok)
                fwd2, fb2, ok2 = self._track(a, b, ref_pos[sel][lost], ref_pos[sel][lost] + self._shift(a, b), inside)
                fwd[lost], fb[lost], ok[lost] = fwd2, fb2, ok2
            targets[sel] = fwd
            weights[sel] = np.where(ok, np.exp(-(fb / self.o.fb_sigma) ** 2), 0.0)
        if self.o.refine_from_host:
            self._refine(graph, edges, ref_frame, targets, weights)
        # appearance similarity against the host snippet (one remap per target frame)
        host_snip = graph.appearance(edges.patch)
        sim = np.zeros(n)
        for f in np.unique(edges.frame):
            sel = np.flatnonzero((edges.frame == f) & (weights > 0))
            if len(sel):
                sim[sel] = ncc(host_snip[sel], sample_patches(graph.images[int(f)], targets[sel], graph.appearance_size))
            mask = graph.masks.get(int(f))
            if mask is not None and len(sel):
                ij = np.clip(np.round(targets[sel]).astype(int), 0, [w - 1, h - 1])
                sim[sel] *= mask[ij[:, 1], ij[:, 0]]
        weights = np.where(sim >= self.o.ncc_min, weights * sim, 0.0)
        return targets, weights


def _factory(config: Any) -> KLTEstimator:
    return KLTEstimator(KLTOptions(window=config.klt_window, levels=config.klt_levels,
                                   iterations=config.klt_iterations,
                                   check_levels=config.klt_check_levels, fb_max=config.klt_fb_max,
                                   fb_sigma=config.klt_fb_sigma, ncc_min=config.klt_ncc_min,
                                   retry_below=config.klt_retry_below, refine_from_host=config.klt_refine_from_host,
                                   max_gap=config.klt_max_gap, lost_retry=config.klt_lost_retry))


ESTIMATORS["klt"] = _factory
