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
tolerances).  The merge applies ``W`` to B's poses and B's frames join A; then (``pgo``) one Sim(3)
pose-graph optimisation runs over the merged track: consecutive frames of the same side keep their
relative pose (odometry edges, weight ``odometry_weight``), every agreeing pair is a loop edge (its verified
similarity, the log-scale weighted by ``loop_scale_weight``), the first frame holds the gauge.  One pair's
``W`` thus becomes the similarity all agreeing pairs support, and a drift of B's scale along its length is
spread over it.  Every merge (with its PGO) and rejected attempt is recorded.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from reconstructors.loop.pgo import PoseGraph, optimize, relative, se3_from_sim3
from reconstructors.loop.sim3 import Sim3, concat
from reconstructors.loop.verify import relative_sim3
from reconstructors.retrieval import make_descriptor
from reconstructors.wildslam.loops import LoopCloser
from reconstructors.wildslam.bridge import Track, transform_poses
from wildbench.core.geometry import camera_centers


@dataclass(frozen=True, kw_only=True)
class MergeOptions:
    """Settings of the cross-model check (set from the wildslam config)."""

    candidates: int = 8  # most similar cross-model keyframe pairs verified per pair of models
    min_agreeing: int = 2  # verified pairs that must give the same similarity
    max_rotation_deg: float = 3.0
    max_log_scale: float = 0.1
    max_centre_ratio: float = 0.1  # position disagreement / median scene depth of the earlier model
    words: int = 32
    pgo: bool = True  # one Sim(3) pose-graph optimisation over the merged track
    odometry_weight: float = 1.0  # information of an odometry edge (the loop closure's loop_odometry_weight)
    loop_scale_weight: float = 1.0  # log-scale information of a loop edge (the loop closure's loop_scale_weight)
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


def _verify(a: Track, m: _Keyframe, b: Track, q: _Keyframe, seed: int) -> tuple[Sim3 | None, Sim3 | None, dict]:
    """Verify keyframe ``q`` of ``b`` against ``m`` of ``a``; when accepted the world similarity b -> a and the
    verified ``q_from_m`` (camera m to camera q, the tracks' units)."""
    look_q = _scaled(q.closer.depth_lookup(q.key), q.scale)
    look_m = _scaled(m.closer.depth_lookup(m.key), m.scale)
    fq, fm = q.closer.features(q.key), m.closer.features(m.key)
    ver = relative_sim3(fq, fm, look_q, look_m, q.closer.graph.K, q.closer.verify_config, seed=seed)
    rec = {"query": q.frame, "match": m.frame, "matches": ver.n_matches, "inliers": ver.n_inliers,
           "reason": ver.reason}
    if not ver.accepted or ver.a_from_b is None:
        return None, None, rec
    W = _pose(a, m.frame).inverse().compose(ver.a_from_b.inverse()).compose(_pose(b, q.frame))
    rec["scale"] = float(W.s[0])
    return W, ver.a_from_b, rec


def _agree(W1: Sim3, W2: Sim3, probe: np.ndarray, depth: float, options: MergeOptions) -> bool:
    """Whether two world similarities agree (rotation, log-scale, and where they put ``probe`` points)."""
    dR = W1.R[0].T @ W2.R[0]
    angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    dist = np.max(np.linalg.norm(W1.apply(probe) - W2.apply(probe), axis=1))
    return (angle <= options.max_rotation_deg and abs(np.log(W1.s[0] / W2.s[0])) <= options.max_log_scale
            and dist <= options.max_centre_ratio * depth)


@dataclass(frozen=True)
class _Edge:
    """An agreeing verified pair: query frame of the later model, match frame of the earlier, ``q_from_m``."""

    query: int
    match: int
    q_from_m: Sim3


def _try_pair(a: Track, b: Track, vectors: dict[int, np.ndarray], kfs: dict[int, list[_Keyframe]],
              options: MergeOptions) -> tuple[Sim3 | None, list[_Edge], dict]:
    """The agreed similarity b -> a (None: no merge) and the agreeing pairs, with the attempt's record."""
    ka, kb = kfs[id(a)], kfs[id(b)]
    rec: dict = {"models": [int(a.frames[0]), int(b.frames[0])], "verified": [], "rejected": 0}
    if not ka or not kb:
        rec["reason"] = "a model has no described keyframes (merging needs loop=on)"
        return None, [], rec
    scores = vectors[id(b)] @ vectors[id(a)].T
    flat = np.argsort(-scores, axis=None)[:options.candidates]
    found: list[tuple[Sim3, _Edge, dict]] = []
    for qi, mi in zip(*np.unravel_index(flat, scores.shape)):
        W, q_from_m, ver = _verify(a, ka[mi], b, kb[qi], options.seed)
        ver["score"] = round(float(scores[qi, mi]), 4)
        if W is None or q_from_m is None:
            rec["rejected"] += 1
        else:
            found.append((W, _Edge(query=kb[qi].frame, match=ka[mi].frame, q_from_m=q_from_m), ver))
            rec["verified"].append(ver)
    if len(found) < options.min_agreeing:
        rec["reason"] = f"{len(found)} verified pairs (< min_agreeing={options.min_agreeing})"
        return None, [], rec
    best = max(range(len(found)), key=lambda i: found[i][2]["inliers"])
    W_best = found[best][0]
    probe = camera_centers(b.R, b.t)[[0, len(b.frames) // 2, -1]]  # where b's cameras land in a
    depth = a.median_depth(a.frames)
    depth = depth if np.isfinite(depth) else 1.0
    agreeing = [edge for W, edge, _ in found if _agree(W_best, W, probe, depth, options)]
    rec["agreeing"] = len(agreeing)
    if len(agreeing) < options.min_agreeing:
        rec["reason"] = f"only {len(agreeing)} of {len(found)} verified pairs agree (< min_agreeing)"
        return None, [], rec
    return W_best, agreeing, rec


def _optimize_merged(track: Track, later: np.ndarray, edges: list[_Edge], options: MergeOptions) -> dict:
    """The merged track's pose-graph optimisation (module doc); ``later[k]``: frame k of the track came from
    the merged model.  Poses change in place, each part's scale follows its frames' median scale change;
    returns the record."""
    poses = Sim3.from_se3(track.R, track.t)
    k = np.arange(len(track.frames) - 1)
    same = later[:-1] == later[1:]
    odometry = PoseGraph(i=k[same], j=k[same] + 1, measurement=relative(poses, k[same], k[same] + 1),
                         information=np.full(int(same.sum()), options.odometry_weight))
    index = {int(f): n for n, f in enumerate(track.frames)}
    info = np.eye(7)
    info[6, 6] = options.loop_scale_weight
    loops = PoseGraph(i=np.array([index[e.query] for e in edges]), j=np.array([index[e.match] for e in edges]),
                      measurement=concat([e.q_from_m for e in edges]),
                      information=np.broadcast_to(info, (len(edges), 7, 7)).copy(), is_loop=np.ones(len(edges), bool))
    res = optimize(poses, PoseGraph.concat([odometry, loops]), fixed=[0])
    track.R, track.t, depth_scale = se3_from_sim3(res.poses)
    parts = []
    for model, scale in track.parts:
        mine = np.isin(track.frames, np.asarray(model.order))
        parts.append((model, scale * float(np.median(depth_scale[mine])) if mine.any() else scale))
    track.parts = parts
    return {"loop_edges": len(edges), "odometry_edges": int(same.sum()), "initial_cost": res.initial_cost,
            "final_cost": res.final_cost, "iterations": res.iterations, "converged": res.converged,
            "scale_range": [float(depth_scale.min()), float(depth_scale.max())]}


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
                W, agreeing, rec = _try_pair(a, b, vectors, kfs, options)
                attempts.append(rec)
                if W is None:
                    continue
                R, t = transform_poses(W, b.R, b.t)
                before = len(a.frames)
                a.add(b.frames, R, t)
                a.parts.extend((m, sc * float(W.s[0])) for m, sc in b.parts)
                # b's camera coordinates are W's scale larger in a's world
                edges = [dataclasses.replace(e, q_from_m=Sim3(s=e.q_from_m.s * W.s, R=e.q_from_m.R,
                                                              t=e.q_from_m.t * W.s[:, None])) for e in agreeing]
                pgo = (_optimize_merged(a, np.isin(a.frames, b.frames), edges, options) if options.pgo
                       else {"skipped": "pgo off"})
                a.backward_frames.extend(b.backward_frames)
                kfs[id(a)] = kfs[id(a)] + [dataclasses.replace(k, scale=k.scale * float(W.s[0])) for k in kfs[id(b)]]
                vectors[id(a)] = np.vstack([vectors[id(a)], vectors[id(b)]])
                best = max(rec["verified"], key=lambda v: v["inliers"])
                merges.append({"via": "place recognition", "into_start": a.start, "merged_start": b.start,
                               "frames_added": len(a.frames) - before, "query": best["query"],
                               "match": best["match"], "inliers": best["inliers"], "agreeing": rec["agreeing"],
                               "scale": float(W.s[0]), "pgo": pgo})
                tracks.remove(b)
                merged = True
                break
            if merged:
                break
    return tracks, merges, attempts
