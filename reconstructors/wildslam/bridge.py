"""Frames before a model's start, and gaps between models, registered by tracking backwards.

A forward pass keeps a frame only once a model has started, and a model starts only where the camera has
moved enough (parallax) and tracking holds.  Frames before the first start (a still or panning opening, a
person walking through the view), and frames between a break and the next start, would be lost.  For every
such gap this module runs the VO again **backwards** (:func:`~reconstructors.wildslam.sweep.track_frames` on a
reversed frame list): it starts inside the later model (``backward_overlap`` frames after that model's first
frame), from that model's own poses of the frames it begins with when it cannot start by itself (the VO's
``sfm`` start, :meth:`Track.as_start`: no parallax of its own needed, and the later model's world and scale),
tracks back through the gap and on into the earlier model's last frames.  The backward model is brought into the later model's frame by the similarity of their shared
frames (:func:`shared_similarity`); the gap's frames get its poses.  When it also shares frames with the
earlier model, the two forward models are merged (one similarity applied to the later one): the number of
models goes down, and every merge is recorded.

The similarity comes from poses, not points: the rotation is the chordal mean of the world rotations the
shared frames imply; the scale is the ratio of the camera centres' spreads when the shared stretch has
parallax (spread against the scene depth above ``min_baseline_ratio``), else the ratio of the two models'
median patch depths over the shared frames (a pan has no baseline, but its depths still carry the scale);
the translation follows from the centres' means.  A similarity whose rotation residuals exceed
``max_rotation_deg`` or whose centre residuals exceed ``max_centre_ratio`` of the scene depth is rejected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from reconstructors.calib import SfmStart
from reconstructors.loop.sim3 import Sim3
from reconstructors.loop.verify import Features
from reconstructors.wildslam.lie import se3_exp, se3_log
from reconstructors.wildslam.sweep import PassModel, PassResult
from wildbench.core.geometry import camera_centers


@dataclass(frozen=True, kw_only=True)
class BridgeOptions:
    """Settings of the backward passes (set from the wildslam config)."""

    overlap: int = 40  # frames of the later model (and of the earlier one) the backward pass covers
    min_shared: int = 5  # shared frames needed for a similarity
    min_shared_started: int = 2  # ... when the backward model started from the later model's poses (same world)
    min_baseline_ratio: float = 0.02  # centre spread / scene depth above which the spread gives the scale
    max_rotation_deg: float = 5.0
    max_centre_ratio: float = 0.1


@dataclass(kw_only=True, eq=False)
class Track:
    """A model's poses by sequence frame and the VO models it was made of (``parts[k]`` with the scale that
    maps its units to this track's)."""

    frames: np.ndarray
    R: np.ndarray
    t: np.ndarray
    parts: list[tuple[PassModel, float]]
    backward_frames: list[int] = field(default_factory=list)
    start: int = 0  # first frame of the forward model this track grew from

    @classmethod
    def of(cls, model: PassModel) -> "Track":
        frames, R, t = model.poses()
        return cls(frames=frames, R=R, t=t, parts=[(model, 1.0)], start=int(frames[0]))

    def median_depth(self, frames: np.ndarray) -> float:
        """Median patch depth of the track's keyframes among ``frames``, in the track's units (NaN: none)."""
        depths = []
        wanted = set(int(f) for f in frames)
        for model, scale in self.parts:
            g = model.vo.graph
            kf = [k for k in g.keyframes if int(model.order[k]) in wanted]
            ids = g.patch_ids(kf)
            if len(ids):
                depths.append(scale / np.maximum(g.inv_depth[ids], 1e-12))
        return float(np.median(np.concatenate(depths))) if depths else float("nan")

    def keyframes(self) -> list[int]:
        """The sequence frames of the track that were keyframes of one of its VO models (sorted)."""
        frames = set(self.frames.tolist())
        return sorted({int(model.order[k]) for model, _ in self.parts for k in model.vo.graph.keyframes} & frames)

    def loop_features(self) -> dict[int, Features]:
        """The loop closers' SIFT features of the track's keyframes, by sequence frame (points in the VO's working
        pixels); keyframes of a part without a loop closer (a backward pass) have none."""
        features: dict[int, Features] = {}
        frames = set(self.frames.tolist())
        for model, _ in self.parts:
            if model.vo.loops is None:
                continue
            for k, f in model.vo.loops.described_features().items():
                if int(model.order[k]) in frames:
                    features.setdefault(int(model.order[k]), f)
        return features

    def frame_depths(self) -> dict[int, float]:
        """Scene depth seen from each frame of the track, in the track's units: the median depth of the frame's
        own patches, else of the patches of the nearest frame (in frame order) that has some; {} with none."""
        frames, depths = [], []
        for model, scale in self.parts:
            g = model.vo.graph
            valid = g.patch_valid.reshape(-1, g.n_patches)[:len(model.order)]
            inv = g.inv_depth.reshape(-1, g.n_patches)[:len(model.order)]
            rows = np.flatnonzero(valid.any(axis=1))
            depth = np.where(valid[rows], scale / np.maximum(inv[rows], 1e-12), np.nan)
            frames.append(np.asarray(model.order)[rows])
            depths.append(np.nanmedian(depth, axis=1) if len(rows) else np.zeros(0))
        have = np.concatenate(frames) if frames else np.zeros(0, dtype=np.int64)
        if not len(have):
            return {}
        value = np.concatenate(depths)
        order = np.argsort(have, kind="stable")
        have, value = have[order], value[order]
        right = np.clip(np.searchsorted(have, self.frames), 0, len(have) - 1)
        left = np.clip(right - 1, 0, len(have) - 1)
        nearest = np.where(np.abs(have[left] - self.frames) <= np.abs(have[right] - self.frames), left, right)
        return {int(f): float(d) for f, d in zip(self.frames, value[nearest])}

    def as_start(self, frames: np.ndarray) -> SfmStart | None:
        """The track's poses of ``frames`` (and its median depth there) as a VO start; None with fewer than 2."""
        inside = np.isin(self.frames, frames)
        depth = self.median_depth(self.frames[inside])
        if inside.sum() < 2 or not np.isfinite(depth):
            return None
        return SfmStart(frames=self.frames[inside], R=self.R[inside], t=self.t[inside], median_depth=depth)

    def add(self, frames: np.ndarray, R: np.ndarray, t: np.ndarray) -> None:
        """Add poses of frames the track does not have yet."""
        new = ~np.isin(frames, self.frames)
        allf = np.concatenate([self.frames, frames[new]])
        perm = np.argsort(allf)
        self.frames = allf[perm]
        self.R = np.concatenate([self.R, R[new]])[perm]
        self.t = np.concatenate([self.t, t[new]])[perm]


def transform_poses(S: Sim3, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera poses of world b re-expressed in world a, where ``S`` maps points b -> a."""
    Rm, s, T = S.R[0], float(S.s[0]), S.t[0]
    R_new = R @ Rm.T
    t_new = s * t - np.einsum("nij,j->ni", R_new, T)
    return R_new, t_new


def shared_similarity(a: Track, b: Track, options: BridgeOptions, min_shared: int | None = None
                      ) -> tuple[Sim3 | None, dict]:
    """The similarity mapping ``b``'s world into ``a``'s from their shared frames (module doc), with a record;
    at least ``min_shared`` of them (default ``options.min_shared``)."""
    shared, ia, ib = np.intersect1d(a.frames, b.frames, return_indices=True)
    rec: dict = {"shared_frames": int(len(shared))}
    need = options.min_shared if min_shared is None else min_shared
    if len(shared) < need:
        rec["reason"] = f"{len(shared)} shared frames (< {need})"
        return None, rec
    Ra, Rb = a.R[ia], b.R[ib]
    U, _, Vt = np.linalg.svd(np.einsum("nji,njk->ik", Ra, Rb))  # sum of Ra^T Rb
    Rm = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    Ca, Cb = camera_centers(Ra, a.t[ia]), camera_centers(Rb, b.t[ib])
    da, db = a.median_depth(shared), b.median_depth(shared)
    spread_a = float(np.sqrt(np.mean(np.sum((Ca - Ca.mean(0)) ** 2, axis=1))))
    spread_b = float(np.sqrt(np.mean(np.sum((Cb - Cb.mean(0)) ** 2, axis=1))))
    parallax = np.isfinite(da) and np.isfinite(db) and min(spread_a / da, spread_b / db) > options.min_baseline_ratio
    if parallax or not (np.isfinite(da) and np.isfinite(db)):
        cb = (Cb - Cb.mean(0)) @ Rm.T
        den = float(np.sum(cb ** 2))
        s = float(np.sum((Ca - Ca.mean(0)) * cb) / den) if den > 1e-18 else 1.0
        rec["scale_from"] = "centres"
    else:
        s = da / db
        rec["scale_from"] = "depths"
    if not np.isfinite(s) or s <= 0:
        rec["reason"] = f"no valid scale ({s})"
        return None, rec
    T = Ca.mean(0) - s * Rm @ Cb.mean(0)
    S = Sim3(s=np.array([s]), R=Rm[None], t=T[None])
    R_new, t_new = transform_poses(S, Rb, b.t[ib])
    rot_err = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", Ra, R_new) - 1.0) / 2.0, -1.0, 1.0)))
    centre_err = np.linalg.norm(camera_centers(R_new, t_new) - Ca, axis=1)
    depth_a = da if np.isfinite(da) else max(spread_a, 1e-9)
    rec.update(scale=s, rotation_error_deg=float(np.max(rot_err)),
               centre_error_ratio=float(np.max(centre_err) / depth_a))
    if rec["rotation_error_deg"] > options.max_rotation_deg:
        rec["reason"] = f"shared frames disagree in rotation by {rec['rotation_error_deg']:.1f} deg"
        return None, rec
    if rec["centre_error_ratio"] > options.max_centre_ratio:
        rec["reason"] = f"shared frames disagree in position by {rec['centre_error_ratio']:.2f} x the scene depth"
        return None, rec
    return S, rec


def _pose(track: Track, frame: int) -> tuple[np.ndarray, np.ndarray]:
    k = int(np.searchsorted(track.frames, frame))
    return track.R[k], track.t[k]


def _world_correction(target: Track, source: Track, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """The rigid world change ``W`` (as a 6-vector, se(3) log) that makes ``source``'s pose of ``frame`` equal
    ``target``'s: ``T_target = T_source W^-1``."""
    Rt, tt = _pose(target, frame)
    Rs, ts = _pose(source, frame)
    R_w = Rt.T @ Rs  # W = T_t^-1 T_s
    t_w = Rt.T @ (ts - tt)
    return se3_log(R_w, t_w)[0]


def _correct(R: np.ndarray, t: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T W_i^-1`` for per-pose world changes ``W_i = exp(xi_i)``."""
    R_w, t_w = se3_exp(xi)
    R_inv = np.transpose(R_w, (0, 2, 1))
    return R @ R_inv, t - np.einsum("nij,nj->ni", R @ R_inv, t_w)


def _close_gap(back: Track, gap: np.ndarray, upper: Track, lower: Track | None) -> tuple[np.ndarray, np.ndarray]:
    """Poses of the ``gap`` frames from ``back`` (already in ``upper``'s world), continuous at both ends: the
    residual world change at the upper junction (``upper``'s first frame) and, with ``lower``, at the lower one
    (its last frame), spread linearly over the gap (a chain's pose-graph solution)."""
    sel = np.isin(back.frames, gap)
    R, t = back.R[sel], back.t[sel]
    hi = int(upper.frames[0])
    xi_hi = _world_correction(upper, back, hi)
    if lower is None:
        return _correct(R, t, np.repeat(xi_hi[None], len(R), 0))
    lo = int(lower.frames[-1])
    xi_lo = _world_correction(lower, back, lo)
    u = (back.frames[sel] - lo) / max(hi - lo, 1)
    return _correct(R, t, (1.0 - u)[:, None] * xi_lo[None] + u[:, None] * xi_hi[None])


def _append(dst: Track, src: Track, S: Sim3) -> np.ndarray:
    """Add ``src``'s frames that ``dst`` lacks, mapped by ``S`` (src -> dst); returns the frames added."""
    R, t = transform_poses(S, src.R, src.t)
    added = src.frames[~np.isin(src.frames, dst.frames)]
    dst.add(src.frames, R, t)
    return added


def bridge(tracks: list[Track], run_backward: Callable[[np.ndarray, SfmStart | None], PassResult],
           options: BridgeOptions) -> tuple[list[Track], list[dict], list[dict]]:
    """Register the frames before each track's start by a backward pass, merging tracks it connects.

    ``tracks`` are sorted by first frame; ``run_backward(order, known)`` runs the VO over the sequence frames
    ``order`` (descending), with ``known``, the later track's poses of the frames it begins with, as its
    ``sfm`` start.  Returns the tracks left, the merges and one record per backward pass.
    """
    tracks = sorted(tracks, key=lambda tr: int(tr.frames[0]))
    merges: list[dict] = []
    passes: list[dict] = []
    j = 0
    while j < len(tracks):
        cur = tracks[j]
        prev = tracks[j - 1] if j > 0 else None
        first = int(cur.frames[0])
        lowest = int(prev.frames[-1]) + 1 if prev is not None else 0
        if first <= lowest and prev is None:
            j += 1
            continue
        top = int(cur.frames[min(len(cur.frames) - 1, options.overlap)])
        bottom = int(prev.frames[max(0, len(prev.frames) - options.overlap)]) if prev is not None else 0
        order = np.arange(top, bottom - 1, -1)
        known = cur.as_start(order)
        result = run_backward(order, known)
        rec: dict = {"gap": [lowest, first - 1] if first > lowest else [], "frames": [top, bottom], "models": len(result.models),
                     "breaks": result.breaks}
        passes.append(rec)
        backs = [Track.of(m) for m in result.models]
        if not backs:
            rec["reason"] = result.last_error or "the backward pass started no model"
            j += 1
            continue
        back = max(backs, key=lambda tr: len(np.intersect1d(tr.frames, cur.frames)))
        started = back.parts[0][0].vo.start.method
        from_later = known is not None and started == "sfm"
        rec["start"] = "the later model's poses" if from_later else started
        S_cb, sim = shared_similarity(cur, back, options,
                                      options.min_shared_started if from_later else options.min_shared)
        rec["similarity"] = sim
        if S_cb is None:
            rec["reason"] = f"not aligned to the model starting at frame {first}: {sim['reason']}"
            j += 1
            continue
        back.parts = [(m, sc * float(S_cb.s[0])) for m, sc in back.parts]
        back.R, back.t = transform_poses(S_cb, back.R, back.t)
        gap = back.frames[(back.frames >= lowest) & (back.frames < first)]
        S_pc, sim_prev = None, None
        if prev is not None and len(gap) == first - lowest and lowest - 1 in back.frames:
            # back is already in cur's world, so prev <- back is prev <- cur
            S_pc, sim_prev = shared_similarity(prev, back, options)
            rec["similarity_to_earlier"] = sim_prev
        if len(gap):
            lower = None
            if S_pc is not None:
                R_low, t_low = transform_poses(S_pc.inverse(), prev.R, prev.t)
                lower = Track(frames=prev.frames.copy(), R=R_low, t=t_low, parts=[])
            cur.add(gap, *_close_gap(back, gap, cur, lower))
        cur.backward_frames.extend(int(f) for f in gap)
        cur.parts.extend(back.parts)
        rec["registered"] = int(len(gap))
        if S_pc is not None and sim_prev is not None:
            added = _append(prev, cur, S_pc)
            prev.backward_frames.extend(cur.backward_frames)
            prev.parts.extend((m, sc * float(S_pc.s[0])) for m, sc in cur.parts)
            merges.append({"into_start": prev.start, "merged_start": cur.start, "frames_added": int(len(added)),
                           "shared_frames": sim_prev["shared_frames"], "scale": float(S_pc.s[0]),
                           "scale_from": sim_prev["scale_from"], "via": "backward pass"})
            tracks.pop(j)
            continue
        j += 1
    return tracks, merges, passes
