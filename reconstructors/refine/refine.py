"""Post-refinement of a finished SLAM model (paper Sec. III-D), through pycolmap.

Steps, each timed as a :class:`wildbench.core.timing.StageTiming`:

1. ``extract``: SIFT on every registered frame of the model into a new
   database in ``workdir``; the database camera has the model's camera model.
   With ``features=reuse`` (default) and the caller's features for the
   keyframes (``reused``: the SLAM's loop closer computed them), those are
   written as they are and the other frames described by the same OpenCV SIFT
   at ``others_scale`` of the keyframes' size
   (:mod:`reconstructors.refine.features`); otherwise, and for keyframes
   without features, COLMAP's extraction as the baselines run it
   (:func:`reconstructors.colmap.common.extract`).  With ``frames=keyframes``
   (default) and the SLAM's keyframes given, only the keyframes are extracted
   as configured; the other frames at ``others_scale`` of that size with
   ``others_max_features``.
2. ``match``: the pairs the SLAM poses say overlap (``pairs``, among the
   keyframes), each other frame with its ``others_pairs`` nearest keyframes,
   plus the SLAM's accepted loop pairs, matched by the shared matching
   (:func:`reconstructors.colmap.common.match`, ``extra_pairs``); no retrieval.
   Matches are verified by the SLAM poses (the epipolar distance,
   :mod:`reconstructors.refine.pose_verify`; ``verify``, by default when the
   poses stay fixed) or by COLMAP's RANSAC.
3. ``triangulate``: the SLAM poses are copied into a new reconstruction whose
   camera and image ids are the database's (images are mapped by name), and
   ``pycolmap.triangulate_points(clear_points=True, refine_intrinsics=True)``
   re-triangulates every track with the poses held fixed while bundle
   adjustment refines the shared focal length (and, with
   ``refine_extra_params``, the distortion; never the principal point;
   with ``refine_focal`` off the camera is held as given).
   Fixed poses cannot correct a focal error the SLAM poses absorbed (a turn
   seen with a too-long focal is tracked as a smaller rotation, which the
   re-triangulation then confirms); ``ba`` reduces it.
4. ``ba`` (``mode="ba"`` only, the paper's optional ``ba_adjuster``): a full
   bundle adjustment of poses, points and the shared focal length with a
   robust loss and COLMAP's gauge fixing, then observations reprojecting
   further than ``max_reproj_error`` are removed; ``ba_rounds`` (2) rounds,
   each after the first re-triangulating every track from the adjusted poses.
   The gauge is the SLAM's (:mod:`reconstructors.refine.gauge_ba`).

With ``single_focal`` (default) a PINHOLE camera with ``fx = fy`` is refined
with one focal length (as SIMPLE_PINHOLE) and handed back as PINHOLE.

A frame whose image ends with fewer than ``min_observations`` triangulated
observations is re-posed, kept as unverified, or lost with its reason
(:mod:`reconstructors.refine.weak`); nothing is dropped silently:
``registered_after == registered_before - len(lost)``.

``mode="off"`` validates the input and returns a copy of it unchanged.

Seeds and determinism: the run's seed goes into COLMAP's global PRNG, the
RANSAC of the two-view verification and the triangulator.  Matching runs on
``match_threads`` threads (default 1: COLMAP's matcher on more threads does
not always write the same matches); with ``threads=1`` every other stage runs
single-threaded too and the whole refinement repeats exactly.
"""

from __future__ import annotations

import functools
import shutil
from pathlib import Path
from typing import Any, Callable, Iterable

import cv2  # noqa: F401  - load before pycolmap (see reconstructors.colmap.common)
import numpy as np

from reconstructors.base import ReconstructionFailed
from reconstructors.colmap.common import LighterSift, _seed, extract, match, pycolmap_version, verified_pairs
from reconstructors.colmap.pairs import sequential_pairs
from reconstructors.colmap.log import ColmapLog
from reconstructors.refine.features import ReusedFeatures, other_frame_features
from reconstructors.refine.config import PAIR_SELECTIONS, PAIR_VERIFICATIONS, REFINE_MODES, RefineConfig, RefineMode
from reconstructors.refine.gauge_ba import anchor_to, bundle_adjust, median_step
from reconstructors.refine.model import (camera_dict, observations, registered, restore_model, triangulation_options,
                                         work_intrinsics)
from reconstructors.refine.pairs import covisible_pairs, keyframe_neighbour_pairs, pair_gaps
from reconstructors.refine.pose_verify import verify_pairs_with_poses
from reconstructors.refine.result import LostFrame, RefineResult
from reconstructors.refine.weak import SlamPath, deregister_weak, rescue_weak, unverifiable
from wildbench.core.colmap_model import build_reconstruction, camera_to_intrinsics, image_name
from wildbench.core.errors import InputError
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import CAMERA_MODELS, Sequence
from wildbench.core.timing import Stopwatch

__all__ = ["PAIR_SELECTIONS", "PAIR_VERIFICATIONS", "REFINE_MODES", "LostFrame", "RefineConfig", "RefineMode",
           "RefineResult", "refine_reconstruction"]


def _select_pairs(cfg: RefineConfig, kept: list[str], index_of: dict[str, int], poses: dict, camera,
                  scene_depth: "dict[int, float] | None") -> tuple[set[tuple[int, int]], dict[str, Any]]:
    """The pairs to match (indices into ``kept``, ``i < j``) and how they were chosen."""
    if cfg.pairs == "sequential":
        return sequential_pairs(len(kept), cfg.overlap), {"method": "sequential", "overlap": cfg.overlap}
    depth = np.array([(scene_depth or {}).get(index_of[n], np.nan) for n in kept], dtype=np.float64)
    if not np.isfinite(depth).any() or np.nanmedian(depth) <= 0:
        return sequential_pairs(len(kept), cfg.overlap), {
            "method": "sequential", "overlap": cfg.overlap,
            "reason": "covisible pairs asked for, but no scene depth was given"}
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nanmedian(depth[depth > 0]))
    R = np.stack([poses[n].rotation.matrix() for n in kept])
    t = np.stack([np.asarray(poses[n].translation) for n in kept])
    K = camera_to_intrinsics(camera).K()
    pairs, counts = covisible_pairs(R, t, K, int(camera.width), int(camera.height), depth, near=cfg.pairs_near,
                                    growth=cfg.pairs_growth, window=cfg.pairs_window,
                                    min_overlap=cfg.pairs_min_overlap)
    return pairs, {"method": "covisible", "gaps": pair_gaps(cfg.pairs_near, cfg.pairs_growth,
                                                             cfg.pairs_window).tolist(), **counts}


def _frame_roles(cfg: RefineConfig, frames: list[int], keyframes: "Iterable[int] | None"
                 ) -> tuple[np.ndarray, dict[str, Any]]:
    """Which of ``frames`` are treated as keyframes (bool per frame) and the record of it (``frames``)."""
    key = np.ones(len(frames), dtype=bool)
    if cfg.frames == "all":
        return key, {"mode": "all"}
    if keyframes is None:
        return key, {"mode": "all", "reason": "frames=keyframes asked for, but no keyframes were given"}
    key = np.isin(np.asarray(frames), np.asarray(sorted({int(f) for f in keyframes}), dtype=np.int64))
    if key.sum() < 2:
        return np.ones(len(frames), dtype=bool), {
            "mode": "all", "reason": f"frames=keyframes asked for, but only {int(key.sum())} of the model's frames "
                                     f"are keyframes"}
    return key, {"mode": "keyframes", "keyframes": int(key.sum()), "others": int((~key).sum()),
                 "others_pairs": cfg.others_pairs}


def _check_input(sequence: Sequence, rec, loop_pairs: Iterable[tuple[int, int]]
                 ) -> tuple[list[int], Any, list[tuple[int, int]]]:
    """Registered frame indices (sorted), the one shared camera, and the loop pairs; InputError if bad."""
    images = registered(rec)
    if not images:
        raise InputError(None, "post-refinement: the reconstruction has no registered images")
    index_of = {image_name(sequence, i): i for i in range(len(sequence))}
    unknown = sorted(im.name for im in images if im.name not in index_of)
    if unknown:
        raise InputError(sequence.root, f"post-refinement: {len(unknown)} registered image(s) of the reconstruction "
                                        f"are not frames of this sequence, first {unknown[0]!r}")
    camera_ids = sorted({im.camera_id for im in images})
    if len(camera_ids) != 1:
        raise InputError(None, f"post-refinement needs one camera shared by all frames, the reconstruction's "
                               f"images use {len(camera_ids)} cameras ({camera_ids})")
    camera = rec.cameras[camera_ids[0]]
    if camera.model.name not in CAMERA_MODELS:
        raise InputError(None, f"post-refinement: camera model {camera.model.name} is not one of "
                               f"{', '.join(CAMERA_MODELS)}")
    if (int(camera.width), int(camera.height)) != (sequence.width, sequence.height):
        raise InputError(sequence.root, f"post-refinement: the reconstruction's camera is {camera.width}x"
                                        f"{camera.height}, the sequence's frames {sequence.width}x{sequence.height}")
    pairs = []
    for pair in loop_pairs:
        i, j = (int(v) for v in pair)
        if not (0 <= i < len(sequence) and 0 <= j < len(sequence)) or i == j:
            raise InputError(None, f"post-refinement: loop pair ({i}, {j}) is not a pair of two frames of the "
                                   f"{len(sequence)}-frame sequence")
        pairs.append((i, j))
    return sorted(index_of[im.name] for im in images), camera, pairs


def refine_reconstruction(sequence: Sequence, reconstruction, workdir: str | Path, *,
                          loop_pairs: Iterable[tuple[int, int]] = (), config: RefineConfig | None = None,
                          seed: int = 0, progress: Progress = null_progress,
                          keep_mask: "Callable[[int], np.ndarray | None] | None" = None,
                          scene_depth: "dict[int, float] | None" = None,
                          keyframes: "Iterable[int] | None" = None,
                          reused: ReusedFeatures | None = None) -> RefineResult:
    """Post-refine a SLAM model of ``sequence`` (see the module docs).

    ``reconstruction``: a ``pycolmap.Reconstruction`` with the SLAM poses and one camera shared by every
    registered image, named as :func:`wildbench.core.colmap_model.image_name` names frames (e.g. built with
    :func:`wildbench.core.colmap_model.build_reconstruction`); it is not modified.  ``loop_pairs``: frame-index
    pairs of accepted loops, matched besides the sequential pairs (pairs with a frame outside the model
    are skipped and counted).  ``keep_mask(frame)``: keep-masks for feature extraction (the run's own masks,
    e.g. classical ones) instead of the sequence's masks/.  ``scene_depth``: frame index -> the scene's
    depth seen from that frame in the reconstruction's units (e.g. the SLAM's median patch depth), for the
    ``covisible`` pair selection.  ``keyframes``: frame indices of the SLAM's keyframes (``frames=keyframes``:
    the pair selection runs over those of them in the model, every other frame is extracted smaller and
    matched with its nearest keyframes; None: every frame is treated as a keyframe).  ``reused``: SIFT features
    the caller already computed (e.g. the SLAM's loop closer), taken for the keyframes with ``features=reuse``
    (:mod:`reconstructors.refine.features`).  ``workdir``: scratch
    folder (``database.db``, ``refine.log``, ``sparse/``; an old database there is replaced).  Bad input
    raises :class:`wildbench.core.errors.InputError`; a refinement that cannot triangulate anything raises
    :class:`ReconstructionFailed`.
    """
    import pycolmap

    cfg = config if config is not None else RefineConfig()
    frames, camera, pairs = _check_input(sequence, reconstruction, loop_pairs)
    timer = Stopwatch()
    names = [image_name(sequence, i) for i in frames]
    index_of = {name: i for name, i in zip(names, frames)}
    before = camera_dict(camera)
    focal_before = float(camera.mean_focal_length())
    details: dict[str, Any] = {"pycolmap_version": pycolmap_version(), "seed": seed, "config": cfg.to_dict(),
                               "deterministic": cfg.threads == 1}

    def result(rec, lost: list[LostFrame]) -> RefineResult:
        cam = next(iter(rec.cameras.values()))
        return RefineResult(reconstruction=rec, mode=cfg.mode, focal_before=focal_before,
                            focal_after=float(cam.mean_focal_length()), camera_before=before,
                            camera_after=camera_dict(cam), registered_before=len(frames),
                            registered_after=int(rec.num_reg_images()), lost=lost, stages=timer.stages,
                            details=details)

    if cfg.mode == "off":
        return result(pycolmap.Reconstruction(reconstruction), [])

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for stale in ("database.db", "database.db-wal", "database.db-shm"):
        (workdir / stale).unlink(missing_ok=True)
    log = ColmapLog(workdir / "refine.log")
    details["log"] = str(log.path)
    pycolmap.set_random_seed(_seed(seed))
    working = work_intrinsics(camera, cfg.single_focal)
    details["working_camera_model"] = working.model
    sfm = cfg.sfm_config(working.model, (sequence.width, sequence.height))
    details["first_octave"] = sfm.first_octave

    is_key, details["frames"] = _frame_roles(cfg, frames, keyframes)
    lighter = None
    if not is_key.all():
        side, octave = cfg.others_sift(sequence.width, sequence.height)
        lighter = LighterSift(names=frozenset(n for n, k in zip(names, is_key) if not k), max_image_size=side,
                              max_num_features=cfg.others_max_features, first_octave=octave)
    given: dict[str, Callable[[], tuple[np.ndarray, np.ndarray]]] = {}
    reusing = cfg.features == "reuse" and reused is not None and any(
        index_of[n] in reused.by_frame for n, key in zip(names, is_key) if key)
    if reusing:
        others_side = max(16, round(cfg.others_scale * reused.side))
        for name, key in zip(names, is_key):
            if key and index_of[name] in reused.by_frame:
                given[name] = functools.partial(reused.strongest, index_of[name], cfg.reuse_max_features)
            elif not key:
                given[name] = functools.partial(other_frame_features, sequence, index_of[name], others_side,
                                                cfg.others_max_features)
    with timer.stage("extract"):
        database, extraction = extract(sequence, workdir, sfm, seed, progress, log, image_names=names,
                                       keep_mask=keep_mask, lighter=None if reusing else lighter, given=given)
    if lighter is not None and not reusing:
        details["frames"]["others_extraction"] = extraction["lighter"]
    details["features"] = {"source": "reuse" if reusing else "colmap",
                           "colmap_extracted": len(names) - len(given), **({
                               "reused_keyframes": sum(1 for n, key in zip(names, is_key) if key and n in given),
                               "reused_max_features": cfg.reuse_max_features, "others_side": others_side,
                               "opencv_keypoints_per_image": extraction["given"]["keypoints_per_image"]}
                               if reusing else {})}
    with pycolmap.Database.open(database) as db:
        id_of = {im.name: int(im.image_id) for im in db.read_all_images()}
        db_cameras = db.read_all_cameras()
        keypoints = {name: int(db.num_keypoints_for_image(id_of[name])) for name in names if name in id_of}
    details["keypoints_per_image"] = extraction["keypoints_per_image"]
    lost: list[LostFrame] = [LostFrame(frame_index=index_of[n], name=n, stage="extract",
                                       reason="COLMAP could not read the image") for n in names if n not in id_of]
    kept = [n for n in names if n in id_of]
    if len(db_cameras) != 1 or int(db_cameras[0].camera_id) != 1:
        raise RuntimeError(f"expected one database camera with id 1, found {[c.camera_id for c in db_cameras]}")
    if not kept or max(keypoints.values()) == 0:
        raise ReconstructionFailed("post-refinement: no SIFT features in any frame, nothing to triangulate",
                                   details=details, stages=timer.stages)

    position = {index_of[n]: k for k, n in enumerate(kept)}
    extra = [(position[i], position[j]) for i, j in pairs if i in position and j in position]
    details["loop_pairs"] = {"given": len(pairs), "used": len(extra), "skipped_outside_model": len(pairs) - len(extra)}
    image_ids = [id_of[n] for n in kept]
    poses = {im.name: im.cam_from_world() for im in registered(reconstruction)}
    kept_is_key = np.array([lighter is None or n not in lighter.names for n in kept], dtype=bool)
    if kept_is_key.sum() < 2:  # keyframes COLMAP could not read: the pairs run over every frame
        kept_is_key[:] = True
    key_positions = np.flatnonzero(kept_is_key)
    key_pairs, details["pair_selection"] = _select_pairs(cfg, [kept[k] for k in key_positions], index_of, poses,
                                                         camera, scene_depth)
    base_pairs = {(int(key_positions[i]), int(key_positions[j])) for i, j in key_pairs}
    if not kept_is_key.all():
        neighbours = keyframe_neighbour_pairs(kept_is_key, cfg.others_pairs)
        details["pair_selection"]["others_with_keyframes"] = len(neighbours)
        base_pairs |= neighbours
    verifier = None
    if cfg.verify_by_poses:
        verifier = functools.partial(verify_pairs_with_poses, poses={id_of[n]: poses[n] for n in kept},
                                     K=camera.calibration_matrix(), max_error=cfg.verify_max_error,
                                     min_inliers=cfg.min_num_inliers)
    with timer.stage("match"):
        matching = match(database, kept, image_ids, sfm, seed, progress, log, workdir, extra_pairs=extra,
                         base_pairs=base_pairs, verifier=verifier)
    details["verification"] = matching["verification_options"]
    details["pairs"] = matching["pairs"]
    details["two_view_configurations"] = matching["two_view_configurations"]
    verified, _ = verified_pairs(database, image_ids, cfg.min_num_inliers)
    pair_counts: dict[str, int] = {}
    for i, j in verified:
        pair_counts[kept[i]] = pair_counts.get(kept[i], 0) + 1
        pair_counts[kept[j]] = pair_counts.get(kept[j], 0) + 1

    path = SlamPath.of({n: poses[n] for n in kept}, index_of)
    R = [poses[n].rotation.matrix() for n in kept]
    t = [poses[n].translation for n in kept]
    rec = build_reconstruction(working, kept, R, t, image_ids=image_ids)
    sparse = workdir / "sparse"
    shutil.rmtree(sparse, ignore_errors=True)
    sparse.mkdir()
    progress("triangulate", 0, 1)
    with timer.stage("triangulate"), log.capture("triangulate"):
        rec = pycolmap.triangulate_points(rec, database, (sequence.root / "images").resolve(), sparse,
                                          clear_points=True, options=triangulation_options(cfg, seed),
                                          refine_intrinsics=cfg.refine_focal)
    progress("triangulate", 1, 1)
    if rec.num_points3D() < max(cfg.min_points, 1):
        details["log_tail"] = log.tail(40)
        n = rec.num_points3D()
        found = "no 3D point" if n == 0 else f"only {n} 3D points (min_points={cfg.min_points})"
        raise ReconstructionFailed(f"post-refinement: {found} could be triangulated from the SLAM poses "
                                   f"({matching['pairs']['verified']} verified pairs of {matching['pairs']['total']}): "
                                   f"too few to refine the camera or check the frames with",
                                   details=details, stages=timer.stages)
    details["triangulation"] = {"points3D": int(rec.num_points3D()),
                                "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
                                "focal": float(next(iter(rec.cameras.values())).mean_focal_length())}
    image_root = (sequence.root / "images").resolve()
    resections: list[dict[str, Any]] = []
    details["resection"] = resections
    with timer.stage("triangulate"):
        rec = rescue_weak(rec, database, image_root, sparse, cfg, seed, index_of, log, resections, path)
    unverified = unverifiable(rec, database, cfg, keypoints, pair_counts, index_of, path)
    details["unverified"] = sorted(index_of[name] for name in unverified)
    details["unverified_support"] = {index_of[name]: s.to_dict() for name, s in unverified.items()}
    lost += deregister_weak(rec, cfg, "triangulate", index_of, keypoints, pair_counts, unverified)

    if cfg.mode == "ba" and rec.num_reg_images() >= 2:
        rounds = []
        sigma = cfg.ba_position_prior * median_step(poses, kept)
        progress("ba", 0, cfg.ba_rounds)
        for k in range(cfg.ba_rounds):
            with timer.stage("ba"), log.capture(f"ba round {k + 1}"):
                if k > 0:  # re-triangulate every track from the adjusted poses (held fixed here)
                    rec = pycolmap.triangulate_points(rec, database, (sequence.root / "images").resolve(), sparse,
                                                      clear_points=True, options=triangulation_options(cfg, seed),
                                                      refine_intrinsics=cfg.refine_focal)
                solve = bundle_adjust(rec, cfg, poses, sigma, index_of)
                filtered = pycolmap.ObservationManager(rec).filter_all_points3D(cfg.max_reproj_error, 0.0)
                rec = rescue_weak(rec, database, image_root, sparse, cfg, seed, index_of, log, resections, path)
            progress("ba", k + 1, cfg.ba_rounds)
            rounds.append({**solve, "points3D": int(rec.num_points3D()), "filtered_observations": int(filtered),
                           "focal": float(next(iter(rec.cameras.values())).mean_focal_length()),
                           "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error())})
            unverified = unverifiable(rec, database, cfg, keypoints, pair_counts, index_of, path)
            details["unverified"] = sorted(set(details["unverified"]) | {index_of[name] for name in unverified})
            details["unverified_support"].update({index_of[name]: s.to_dict() for name, s in unverified.items()})
            lost += deregister_weak(rec, cfg, "ba", index_of, keypoints, pair_counts, unverified)
            if rec.num_reg_images() < 2:
                break
        details["ba"] = {**rounds[-1], "rounds": rounds,
                         "anchor_to_input": anchor_to(rec, poses) if rec.num_reg_images() >= 2 else {}}
    details["observations_per_image"] = {"min": min(observations(rec).values(), default=0),
                                         "mean": float(rec.compute_mean_observations_per_reg_image())}
    lost.sort(key=lambda f: f.frame_index)
    restore_model(rec, camera.model.name)
    return result(rec, lost)
