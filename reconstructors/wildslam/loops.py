"""Loop closure of one wildslam model (paper Sec. III-C): place recognition, Sim(3) check, PGO.

Per model, a :class:`LoopCloser` sees every frame the VO accepted. A keyframe is described once it can no
longer be culled (older than the culling candidate, ``keyframe_index``): one OpenCV SIFT pass on its grey
image gives the verification features, and the strongest ``loop_features`` of them give a VLAD vector
(:mod:`reconstructors.retrieval`, RootSIFT input, ``loop_words`` words); a frame too small for verification at
its own size (upsampled, ``min_side``) gets a second pass at its own size for the VLAD vector. The vocabulary
is trained once, on the model's own first ``loop_vocab_frames`` described keyframes (nothing is downloaded or
shipped); those keyframes are then described with it and every later one as it comes (the keyframe's
verification features and its depth prior at them and at its patch centres are kept then, not its image or
depth map). The vectors go to :class:`~reconstructors.loop.detect.LoopDetector` (skip window, score threshold,
3 consecutive queries with consistent matches, suppression of nearby loops).

A candidate is verified by :func:`~reconstructors.loop.verify.relative_sim3` between the query and the matched
keyframe (SIFT at 2x for small frames, RANSAC Sim(3), reprojection refinement; the edge's scale from the two
frames' patch depths, ``loop_scale_from``), then re-verified against the match's neighbour nearest to the
query (``loop_retarget``: the translation error grows with the baseline). Two plausibility rules follow
(``docs/results.md`` has the measurements that chose them): a loop must be a *revisit* (``loop_max_baseline``:
query-to-match distance small against the path travelled between them; forward co-visibility down a straight
street is not a loop), and must agree with the VO up to a plausible drift (``loop_max_correction``). Depths on
both sides, in the reconstruction's current scale: the frame's depth prior ``alpha * D`` when the run has one
(``alpha`` re-estimated at that moment from the frame's patches, median ratio), else the frame's patch depths
linearly interpolated between patch centres (NaN outside their convex hull); with ``loop_lift=best`` (default)
a run with a prior verifies both ways and keeps the one with more reprojection inliers. An accepted loop adds
the edge ``query <- match`` (the measured ``A_from_B``), then a Sim(3) pose graph over all the model's current
keyframes is optimised: odometry edges from the current poses between consecutive keyframes (information
``loop_odometry_weight``), every accepted loop edge (information 1), the **first keyframe fixed** (the model's
origin; the paper's code fixes the current frame instead: here the gauge stays where the VO put it and the
recent window moves with its patches). Poses and patch depths are then updated consistently: rigid pose ``(R,
t / s)``, patch depths of the frame times ``1 / s`` (:meth:`PatchGraph.apply_similarity`), the depth prior
likewise, and culled frames' stored relative translations by the scale of the keyframe they hang on. Every
stored loop measurement is then re-expressed in the keyframes' new scales (otherwise the next PGO applies its
scale once more).

A pair with a rotation-dominant frame (its centre held, ``depth_hold=on``) is refused: that frame's patch
depths were never observed, so they cannot measure a scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

from reconstructors.loop.detect import LoopCandidate, LoopDetector, LoopDetectorConfig
from reconstructors.loop.pgo import PoseGraph, odometry_edges, optimize, se3_from_sim3
from reconstructors.loop.sim3 import Sim3
from reconstructors.loop.verify import Features, VerifyConfig, keypoint_depth_lookup, relative_sim3, upsampling
from reconstructors.priors.scale import align_scale_pairs, sample_depth
from reconstructors.retrieval import make_descriptor
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.graph import PatchGraph


@dataclass(frozen=True)
class _StoredKeyframe:
    """What loop verification keeps of a described keyframe instead of its image and depth map: the
    verification features and the depth prior sampled at them and at the frame's patch centres."""

    features: Features
    prior_at_keypoints: np.ndarray | None  # z-depth of the prior at each keypoint (NaN: none)
    prior_at_patches: np.ndarray | None  # ... at each patch centre, for the frame's alpha

    @classmethod
    def of(cls, gray: np.ndarray, depth: np.ndarray | None, patch_centres: np.ndarray,
           config: VerifyConfig, first_octave: int) -> "_StoredKeyframe":
        features = Features.from_gray(gray, config, first_octave)
        if depth is None:
            return cls(features=features, prior_at_keypoints=None, prior_at_patches=None)
        return cls(features=features,
                   prior_at_keypoints=sample_depth(depth, features.points, pixel_centre=0.0),
                   prior_at_patches=sample_depth(depth, patch_centres, pixel_centre=0.0))

    def prior_lookup(self, alpha: float):
        """The prior's z-depths at the keypoints, times ``alpha`` (the reconstruction's scale)."""
        return keypoint_depth_lookup(self.features.points, alpha * self.prior_at_keypoints)


class LoopCloser:
    """Place recognition and Sim(3) loop closure over one model's patch graph.

    ``map_moved(keyframes, depth_scale)`` is told after a pose-graph optimisation moved (and scaled) the
    graph's keyframes, so that the state kept beside the graph (the depth prior, the ground plane) follows.
    """

    def __init__(self, cfg: WildSlamConfig, graph: PatchGraph, map_moved: Callable[[np.ndarray, np.ndarray], None],
                 seed: int = 0):
        self.cfg, self.graph, self.map_moved, self.seed = cfg, graph, map_moved, seed
        self.detector = LoopDetector(LoopDetectorConfig(skip=cfg.loop_skip, min_score=cfg.loop_min_score,
                                                        suppress=cfg.loop_suppress))
        self.sift = cv2.SIFT_create(nfeatures=cfg.loop_features)  # place recognition on small frames only
        self.vocab = make_descriptor("vlad", cfg.loop_words, input_norm="rootsift")
        self.fitted = False
        self._backlog: list[tuple[int, np.ndarray]] = []
        # grey image and depth map (half precision) of keyframes not described yet (at most the culling window)
        self._pending: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._stored: dict[int, _StoredKeyframe] = {}  # what verification needs of every described keyframe
        self.verify_config: VerifyConfig = cfg.loop_verify
        self._described = -1  # newest described keyframe
        self.edges: list[tuple[int, int, Sim3]] = []
        self.accepted: list[dict] = []
        self.rejected: list[dict] = []
        self.pgo: list[dict] = []

    # -- per frame ------------------------------------------------------------
    def after_step(self, f: int, image: np.ndarray, depth: np.ndarray | None) -> None:
        """Call after frame ``f`` entered the VO's graph (initialised or not)."""
        g = self.graph
        self._pending[f] = (image, None if depth is None else depth.astype(np.float16))
        for k in [k for k in self._pending if not g.is_keyframe[k]]:  # culled: never described
            self._pending.pop(k)
        if not self.graph.poses_valid:
            return
        self._describe_new(g.keyframes[:max(len(g.keyframes) - self.cfg.keyframe_index - 1, 0)])

    def finish(self) -> None:
        """The model ends: describe (and query with) its keyframes still open to culling, which
        :meth:`after_step` holds back while a later frame could remove them."""
        if self.graph.poses_valid:
            self._describe_new(self.graph.keyframes)

    def _describe_new(self, keyframes: list[int]) -> None:
        """Describe the keyframes among ``keyframes`` newer than the last described one, in order."""
        for k in keyframes:
            if k > self._described and k in self._pending:
                self._describe(k)
                self._described = k

    def _describe(self, k: int) -> None:
        gray, depth = self._pending.pop(k)
        self._stored[k] = _StoredKeyframe.of(gray, depth, self.graph.centre[self.graph.patch_ids([k])],
                                             self.verify_config, self.cfg.loop_first_octave)
        des = self._place_descriptors(gray, self._stored[k].features)
        if self.fitted:
            self._add(k, des)
            return
        self._backlog.append((k, des))
        if len(self._backlog) >= self.cfg.loop_vocab_frames:
            self.vocab.fit([d for _, d in self._backlog], seed=self.seed)
            self.fitted = True
            backlog, self._backlog = self._backlog, []
            for kk, dd in backlog:
                self._add(kk, dd)

    def _place_descriptors(self, gray: np.ndarray, features: Features) -> np.ndarray:
        """The SIFT descriptors place recognition describes a keyframe with: the strongest ``loop_features``
        of its verification features when those were taken at the frame's own size (one SIFT pass), else
        (a small frame, upsampled for verification) a SIFT pass at the frame's own size."""
        if upsampling(gray.shape, self.verify_config) == 1:
            return features.strongest(self.cfg.loop_features)
        _kp, des = self.sift.detectAndCompute(gray, None)
        return np.zeros((0, 128), np.float32) if des is None else des

    def _add(self, k: int, des: np.ndarray) -> None:
        vec = self.vocab.describe(des) if len(des) else np.zeros(self.vocab.dim, np.float32)
        candidate = self.detector.add(k, vec)
        if candidate is not None:
            self._close(candidate)

    # -- verification and PGO -------------------------------------------------
    def _lookup(self, f: int):
        """z-depth lookups of keyframe ``f`` in the current reconstruction scale (see the module doc).

        Returns ``(dense, source, patches)``: the lookup matches are lifted with (the scaled depth prior, or
        the patch interpolation when there is no prior), its name, and the patch interpolation itself.
        """
        g = self.graph
        ids = g.patch_ids([f])
        patches = g.depth_lookup(f)

        stored = self._stored[f]
        if stored.prior_at_patches is not None:
            al = align_scale_pairs(stored.prior_at_patches, g.inv_depth[ids])
            if al.ok:
                return stored.prior_lookup(al.alpha), "prior", patches
        return patches, "patches", patches

    def _close(self, c: LoopCandidate) -> None:
        g = self.graph
        q, m = c.query_frame, c.match_frame
        record: dict[str, Any] = {"query": q, "match": m, "score": round(c.score, 4), "support": list(c.support)}
        if q not in self._stored or m not in self._stored or not (g.is_keyframe[q] and g.is_keyframe[m]):
            self.rejected.append({**record, "reason": "a frame of the pair is no longer a keyframe"})
            return
        if g.centre_held[q] or g.centre_held[m]:
            self.rejected.append({**record, "reason": "a frame of the pair is rotation-dominant (its centre held): "
                                  "its patch depths were not observed and cannot measure the scale"})
            return
        ver, src = self._verify(q, m)
        record.update({"depth": src, "reason": ver.reason, "matches": ver.n_matches,
                       "lifted": ver.n_lifted, "inliers": ver.n_inliers})
        if not ver.accepted or ver.a_from_b is None:
            self.rejected.append(record)
            return
        # the matched keyframe is the most *similar* one, not necessarily the *nearest*: the edge's
        # translation comes from the noisy depths and its error grows with the baseline (1.5 m baseline:
        # 0.16 m error on the synthetic loop).  Retarget to the match's neighbour nearest to the query
        # (positions from the verified edge and the VO's local poses) and keep that edge when it verifies.
        near = self._nearest_neighbour(q, m, ver.a_from_b)
        if near is not None:
            ver2, src2 = self._verify(q, near)
            if ver2.accepted and ver2.a_from_b is not None:
                record.update({"retargeted_from": m, "match": near, "depth": src2, "reason": ver2.reason,
                               "matches": ver2.n_matches, "lifted": ver2.n_lifted, "inliers": ver2.n_inliers})
                m, ver = near, ver2
        record["scale"] = float(ver.a_from_b.s[0])
        record["baseline"] = float(np.linalg.norm(ver.a_from_b.inverse().t[0]))
        correction, travelled = self._correction(q, m, ver.a_from_b)
        record["correction"] = round(correction / max(travelled, 1e-12), 4)
        record["revisit"] = round(record["baseline"] / max(travelled, 1e-12), 4)
        if record["baseline"] > self.cfg.loop_max_baseline * travelled:
            record["reason"] += (f"; rejected: not a revisit, the query is {record['baseline']:.3g} from the match "
                                 f"after {travelled:.3g} travelled ({100 * record['revisit']:.0f}%, "
                                 f"loop_max_baseline {self.cfg.loop_max_baseline:g})")
            self.rejected.append(record)
            return
        if correction > self.cfg.loop_max_correction * travelled:
            record["reason"] += (f"; rejected: moves the query {correction:.3g} against the VO, "
                                 f"{100 * record['correction']:.0f}% of the {travelled:.3g} travelled since the match "
                                 f"(loop_max_correction {self.cfg.loop_max_correction:g})")
            self.rejected.append(record)
            return
        self.detector.mark_accepted(c)
        self.accepted.append(record)
        self.edges.append((q, m, ver.a_from_b))
        self._optimize()

    def _correction(self, q: int, m: int, q_from_m: Sim3) -> tuple[float, float]:
        """How far the loop moves the query against the VO, and the path the VO travelled from ``m`` to ``q``.

        Both in the match's camera units: the query centre the edge predicts (in ``m``'s camera frame) against
        the one the VO's poses give, and the length of the keyframe path between them.
        """
        g = self.graph
        kf = [k for k in sorted(g.keyframes) if m <= k <= q]
        C = -np.einsum("nji,nj->ni", g.R[kf], g.t[kf])
        in_m = C @ g.R[m].T + g.t[m]
        travelled = float(np.linalg.norm(np.diff(in_m, axis=0), axis=1).sum())
        predicted = q_from_m.inverse().t[0]
        return float(np.linalg.norm(in_m[-1] - predicted)), travelled

    def _verify(self, q: int, m: int):
        g = self.graph
        look_q, src_q, patch_q = self._lookup(q)
        look_m, src_m, patch_m = self._lookup(m)
        if self.cfg.loop_lift == "patches":
            look_q, src_q, look_m, src_m = patch_q, "patches", patch_m, "patches"
        scale_depths = (patch_q, patch_m) if self.cfg.loop_scale_from == "patches" else None
        fq, fm = self._stored[q].features, self._stored[m].features
        ver = relative_sim3(fq, fm, look_q, look_m, g.K, self.verify_config, seed=self.seed,
                            scale_depths=scale_depths)
        if self.cfg.loop_lift == "best" and src_q == "prior" and src_m == "prior":
            alt = relative_sim3(fq, fm, patch_q, patch_m, g.K, self.verify_config, seed=self.seed,
                                scale_depths=scale_depths)
            if alt.accepted and (not ver.accepted or alt.n_inliers > ver.n_inliers):
                return alt, ["patches", "patches"]
        return ver, [src_q, src_m]

    def _nearest_neighbour(self, q: int, m: int, q_from_m: Sim3) -> int | None:
        """The described keyframe within ``loop_retarget`` frames of ``m`` nearest to query ``q``, if not ``m``."""
        g, w = self.graph, self.cfg.loop_retarget
        if w <= 0:
            return None
        cands = [k for k in self.detector.frames if abs(k - m) <= w and k in self._stored and g.is_keyframe[k]
                 and k <= q - self.cfg.loop_skip and not g.centre_held[k]]
        if len(cands) < 2:
            return None
        centre_q = q_from_m.inverse().t[0]  # query camera centre in m's camera frame
        C = -np.einsum("nji,nj->ni", g.R[cands], g.t[cands])  # world centres
        in_m = C @ g.R[m].T + g.t[m]
        best = int(np.asarray(cands)[np.argmin(np.linalg.norm(in_m - centre_q, axis=1))])
        return None if best == m else best

    def _optimize(self) -> None:
        g = self.graph
        kf = np.asarray(sorted(g.keyframes))
        index = {int(k): i for i, k in enumerate(kf)}
        edges = [(index[q], index[m], S) for q, m, S in self.edges if q in index and m in index]
        poses = Sim3.from_se3(g.R[kf], g.t[kf])
        odo = odometry_edges(poses, weight=self.cfg.loop_odometry_weight)
        loops = PoseGraph(i=np.array([e[0] for e in edges]), j=np.array([e[1] for e in edges]),
                          measurement=Sim3(s=np.concatenate([e[2].s for e in edges]),
                                           R=np.concatenate([e[2].R for e in edges]),
                                           t=np.concatenate([e[2].t for e in edges])),
                          information=np.broadcast_to(self._loop_information(), (len(edges), 7, 7)).copy(),
                          is_loop=np.ones(len(edges), dtype=bool))
        res = optimize(poses, PoseGraph.concat([odo, loops]), fixed=[0])
        R, t, depth_scale = se3_from_sim3(res.poses)
        # the graph's keyframes now live at their own new scales (camera-frame points x_i / s_i): re-express
        # every loop measurement in them, x_q / s_q = (s s_m / s_q) R (x_m / s_m) + t / s_q, so that a satisfied
        # edge reads as the identity next time (kept in the old units, the next PGO would apply its scale
        # again: each PGO shrank the whole map by the loops' scale ratios, 25% over 7 loops)
        s_new = res.poses.s
        for k, (q, m, S) in enumerate(self.edges):
            if q in index and m in index:
                sq, sm = float(s_new[index[q]]), float(s_new[index[m]])
                self.edges[k] = (q, m, Sim3(s=S.s * sm / sq, R=S.R, t=S.t / sq))
        # culled frames hang on a keyframe (possibly through other culled frames): scale their translations
        scale_of = {int(k): float(s) for k, s in zip(kf, depth_scale)}
        frames = np.flatnonzero(g.added)
        for f in frames[~g.is_keyframe[frames]]:
            if g.ref[f] >= 0 and g.interp_next[f] < 0:
                s = scale_of.get(int(g.ref[f]), 1.0)
                scale_of[int(f)] = s
                g.rel_t[f] = g.rel_t[f] * s
        g.apply_similarity(kf, R, t, depth_scale)
        self.map_moved(kf, depth_scale)
        self.pgo.append({"keyframes": len(kf), "loop_edges": len(edges), "initial_cost": res.initial_cost,
                         "final_cost": res.final_cost, "iterations": res.iterations, "converged": res.converged,
                         "scale_range": [float(depth_scale.min()), float(depth_scale.max())]})

    def _loop_information(self) -> np.ndarray:
        """7x7 information of a loop edge (tangent ``[v, w, sigma]``): 1, the log-scale ``loop_scale_weight``."""
        info = np.eye(7)
        info[6, 6] = self.cfg.loop_scale_weight
        return info

    # -- what other models' checks read -----------------------------------------
    def described(self) -> list[int]:
        """The described keyframes (VO frame numbers) that are still keyframes, in order."""
        return [k for k in sorted(self._stored) if self.graph.is_keyframe[k]]

    def features(self, k: int) -> Features:
        """The verification features kept of described keyframe ``k``."""
        return self._stored[k].features

    def depth_lookup(self, k: int):
        """The z-depth lookup keyframe ``k``'s matches are lifted with, in the reconstruction's current scale."""
        return self._lookup(k)[0]

    def described_features(self) -> dict[int, Features]:
        """The verification features of every keyframe described so far, by VO position (in the VO's working
        pixels): what a later stage can reuse instead of extracting SIFT again."""
        return {k: stored.features for k, stored in self._stored.items()}

    def summary(self) -> dict[str, Any]:
        return {"vocabulary": {**self.vocab.info(), "trained_on_keyframes": self.cfg.loop_vocab_frames,
                               "fitted": self.fitted},
                "described": len(self.detector), "accepted": self.accepted, "rejected": self.rejected,
                "pgo": self.pgo}
