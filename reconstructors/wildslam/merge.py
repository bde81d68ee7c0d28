"""Models merged by place recognition: a later model that sees a place of an earlier one joins it.

After a tracking loss the VO starts a new model; DPVO and the paper keep it separate for good.  Here, once
every pass is done, the keyframes of each pair of models are compared: one VLAD vocabulary is trained on the
keyframe features of all models (the loop closers keep each described keyframe's SIFT features), every
keyframe is described with it, and the ``candidates`` most similar cross-model pairs are verified with the
loop closure's Sim(3) check (:func:`~reconstructors.loop.verify.relative_sim3`: matches lifted with each
frame's own depths, RANSAC, reprojection refinement).  A verified pair ``(q in B, m in A)`` gives the
similarity from B's world to A's, ``W = T_m^-1 S_qm^-1 T_q``.  Two models have no common odometry to check a
match against, so one verified pair is not enough (repeated facades verify too): the models are merged only
when at least ``min_agreeing`` verified pairs give the same ``W`` (rotation, scale and position within
tolerances).  The merge applies ``W`` to B's poses; B's frames join A, and every merge and rejected attempt
is recorded.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from reconstructors.loop.sim3 import Sim3
from reconstructors.loop.verify import relative_sim3
from reconstructors.retrieval import make_descriptor
from reconstructors.wildslam.loops import LoopCloser
from reconstructors.wildslam.bridge import Track, transform_poses
from wildbench.geometry import camera_centers


@dataclass(frozen=True, kw_only=True)
class MergeOptions:
    """Settings of the cross-model check (set from the wildslam config)."""

    candidates: int = 8  # most similar cross-model keyframe pairs verified per pair of models
    min_agreeing: int = 2  # verified pairs that must give the same similarity
    max_rotation_deg: float = 3.0
    max_log_scale: float = 0.1
    max_centre_ratio: float = 0.1  # position disagreement / median scene depth of the earlier model
    words: int = 32
    seed: int = 0


@dataclass(frozen=True, kw_only=True)
class _Keyframe:
    frame: int  # sequence frame
    key: int  # its VO frame number, the loop closer's key
    closer: LoopCloser  # the loop closer that described it
    scale: float  # its model's units -> the track's


def _keyframes(track: Track) -> list[_Keyframe]:
    """The described keyframes of a track's forward models (those with a loop closer)."""
    out = []
    for model, scale in track.parts:
        closer = model.vo.loops
        if closer is None:
            continue
        out.extend(_Keyframe(frame=int(model.order[k]), key=k, closer=closer, scale=scale)
                   for k in closer.described())
    return out


def _descriptors(kf: _Keyframe) -> np.ndarray:
    return kf.closer.features(kf.key).descriptors.astype(np.float32)


def _pose(track: Track, frame: int) -> Sim3:
    k = int(np.searchsorted(track.frames, frame))
    return Sim3.from_se3(track.R[k][None], track.t[k][None])


def _scaled(lookup, scale: float):
    return lambda pixels: scale * lookup(pixels)


def _verify(a: Track, m: _Keyframe, b: Track, q: _Keyframe, seed: int) -> tuple[Sim3 | None, dict]:
    """Verify keyframe ``q`` of ``b`` against ``m`` of ``a``; the world similarity b -> a when accepted."""
    look_q = _scaled(q.closer.depth_lookup(q.key), q.scale)
    look_m = _scaled(m.closer.depth_lookup(m.key), m.scale)
    fq, fm = q.closer.features(q.key), m.closer.features(m.key)
    ver = relative_sim3(fq, fm, look_q, look_m, q.closer.vo.graph.K, q.closer.verify_config, seed=seed)
    rec = {"query": q.frame, "match": m.frame, "matches": ver.n_matches, "inliers": ver.n_inliers,
           "reason": ver.reason}
    if not ver.accepted or ver.a_from_b is None:
        return None, rec
    W = _pose(a, m.frame).inverse().compose(ver.a_from_b.inverse()).compose(_pose(b, q.frame))
    rec["scale"] = float(W.s[0])
    return W, rec


def _agree(W1: Sim3, W2: Sim3, probe: np.ndarray, depth: float, options: MergeOptions) -> bool:
    """Whether two world similarities agree (rotation, log-scale, and where they put ``probe`` points)."""
    dR = W1.R[0].T @ W2.R[0]
    angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    dist = np.max(np.linalg.norm(W1.apply(probe) - W2.apply(probe), axis=1))
    return (angle <= options.max_rotation_deg and abs(np.log(W1.s[0] / W2.s[0])) <= options.max_log_scale
            and dist <= options.max_centre_ratio * depth)


def _try_pair(a: Track, b: Track, vectors: dict[int, np.ndarray], kfs: dict[int, list[_Keyframe]],
              options: MergeOptions) -> tuple[Sim3 | None, dict]:
    """The agreed similarity b -> a, or None, with the attempt's record."""
    ka, kb = kfs[id(a)], kfs[id(b)]
    rec: dict = {"models": [int(a.frames[0]), int(b.frames[0])], "verified": [], "rejected": 0}
    if not ka or not kb:
        rec["reason"] = "a model has no described keyframes (merging needs loop=on)"
        return None, rec
    scores = vectors[id(b)] @ vectors[id(a)].T
    flat = np.argsort(-scores, axis=None)[:options.candidates]
    found: list[tuple[Sim3, dict]] = []
    for qi, mi in zip(*np.unravel_index(flat, scores.shape)):
        W, ver = _verify(a, ka[mi], b, kb[qi], options.seed)
        ver["score"] = round(float(scores[qi, mi]), 4)
        if W is None:
            rec["rejected"] += 1
        else:
            found.append((W, ver))
            rec["verified"].append(ver)
    if len(found) < options.min_agreeing:
        rec["reason"] = f"{len(found)} verified pairs (< min_agreeing={options.min_agreeing})"
        return None, rec
    best = max(range(len(found)), key=lambda i: found[i][1]["inliers"])
    W_best = found[best][0]
    probe = camera_centers(b.R, b.t)[[0, len(b.frames) // 2, -1]]  # where b's cameras land in a
    depth = a.median_depth(a.frames)
    depth = depth if np.isfinite(depth) else 1.0
    agreeing = [v for W, v in found if _agree(W_best, W, probe, depth, options)]
    rec["agreeing"] = len(agreeing)
    if len(agreeing) < options.min_agreeing:
        rec["reason"] = f"only {len(agreeing)} of {len(found)} verified pairs agree (< min_agreeing)"
        return None, rec
    return W_best, rec


def merge_tracks(tracks: list[Track], options: MergeOptions) -> tuple[list[Track], list[dict], list[dict]]:
    """Merge tracks that see each other's places (module doc).  Returns the tracks left (larger first stays
    the reference of a merge), the merges and every attempt."""
    tracks = sorted(tracks, key=lambda tr: int(tr.frames[0]))
    kfs = {id(tr): _keyframes(tr) for tr in tracks}
    everyone = [kf for tr in tracks for kf in kfs[id(tr)]]
    merges: list[dict] = []
    attempts: list[dict] = []
    if len(tracks) < 2 or len({id(kf.closer) for kf in everyone}) < 2:
        return tracks, merges, attempts
    vocab = make_descriptor("vlad", options.words, input_norm="rootsift")
    vocab.fit([_descriptors(kf) for kf in everyone if len(kf.closer.features(kf.key).descriptors)],
              seed=options.seed)
    vectors = {id(tr): (vocab.describe_all([_descriptors(kf) for kf in kfs[id(tr)]]) if kfs[id(tr)]
                        else np.zeros((0, vocab.dim), np.float32)) for tr in tracks}
    merged = True
    while merged and len(tracks) > 1:
        merged = False
        for i in range(len(tracks)):
            for j in range(i + 1, len(tracks)):
                a, b = (tracks[i], tracks[j]) if len(tracks[i].frames) >= len(tracks[j].frames) else (tracks[j], tracks[i])
                W, rec = _try_pair(a, b, vectors, kfs, options)
                attempts.append(rec)
                if W is None:
                    continue
                R, t = transform_poses(W, b.R, b.t)
                before = len(a.frames)
                a.add(b.frames, R, t)
                a.parts.extend((m, sc * float(W.s[0])) for m, sc in b.parts)
                a.backward_frames.extend(b.backward_frames)
                kfs[id(a)] = kfs[id(a)] + [dataclasses.replace(k, scale=k.scale * float(W.s[0])) for k in kfs[id(b)]]
                vectors[id(a)] = np.vstack([vectors[id(a)], vectors[id(b)]])
                best = max(rec["verified"], key=lambda v: v["inliers"])
                merges.append({"via": "place recognition", "into_start": a.start, "merged_start": b.start,
                               "frames_added": len(a.frames) - before, "query": best["query"],
                               "match": best["match"], "inliers": best["inliers"], "agreeing": rec["agreeing"],
                               "scale": float(W.s[0])})
                tracks.remove(b)
                merged = True
                break
            if merged:
                break
    return tracks, merges, attempts
