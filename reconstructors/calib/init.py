"""Intrinsics initialisation from the images (paper Sec. III-A).

The camera of an in-the-wild video is unknown.  Following the paper, a short
stretch at the start of the video is used to estimate it:

1. **Frame selection** (:func:`~reconstructors.calib.select.select_init_frames`).  Frames are scanned in
   order from the start (at most ``max_scan`` of them).  A frame is a
   candidate when it is sharp: its variance of the Laplacian (on a grey image
   resized to ``analysis_size`` on the longer side) is at least
   ``sharpness_ratio`` times the median over its ``sharpness_window``
   neighbours (blur is a frame worse than its neighbours).  A sharp
   candidate is selected when the median optical-flow magnitude (OpenCV DIS,
   or Farnebäck) from the previously selected frame is at least
   ``min_flow`` (a fraction of the analysis image's longer side); the paper
   uses RAFT for this.  Selection stops at ``n_init`` frames (paper code: 50);
   when it found more than ``max_frames``, that many evenly spread over them
   are used.  A camera that barely moves (fewer frames than ``min_registered``)
   is scanned again with ``min_flow`` halved, at most ``min_flow_halvings``
   times, so that its small motion calibrates it rather than the prior.
2. **GLOMAP** (``pycolmap.global_mapping``) on the selected frames, SIFT
   matched on the pairs a screen of every pair chose (``matching=screened``:
   each frame's ``screen_features`` largest-scale features matched against
   every other frame's, then each frame fully matched with its
   ``screen_partners`` best-screened frames and the next one; frames of a
   turn that do not overlap are never matched, frames that all overlap are
   not matched 35 ways), one shared ``SIMPLE_PINHOLE`` camera (the paper's
   pinhole without distortion; ``SIMPLE_RADIAL`` on request) with the
   principal point fixed at the image centre.  Focal priors come from the
   fundamental matrices (``pycolmap.calibrate_view_graph``, starting from
   COLMAP's ``1.2 * max(W, H)``), then GLOMAP's bundle adjustment refines the
   focal length.  ``max_H_inlier_ratio`` is raised to 0.95, as in the
   baselines (:mod:`reconstructors.colmap.common`).  ``SIMPLE_PINHOLE`` is the
   default because the distortion term of ``SIMPLE_RADIAL`` trades off against
   the focal length.
3. **Incremental mapping** (``pycolmap.incremental_mapping``) on the same
   database when GLOMAP fails or registers too few frames, and by default
   (``cross_check``) always, as a check of GLOMAP's camera.  With
   ``cross_check`` and ``mappers_side_by_side`` the mappers run on threads of
   their own (each single-threaded, the GIL released): the incremental mapper
   starts on a copy of the database as soon as GLOMAP's view-graph
   calibration has rewritten it, which is the database it would have read
   after GLOMAP, so the models are the same (when GLOMAP runs again for a
   degenerate model, the incremental mapper has the first calibration's
   database).
4. **Choice between answers** (``cross_check``): the answers registering at
   least ``good_registered_ratio`` of the most frames any answer registered
   are scored on common ground: each is cut to the frames all of them
   registered, its points are re-triangulated from the same database matches
   (``pycolmap.triangulate_points``) and bundle-adjusted with the focal length
   free; the lowest mean reprojection error wins (the mappers' own
   reprojection errors come from different points and different filters).
   With ``cross_check`` off, the next mapper only runs when an answer
   registers fewer than ``good_registered_ratio`` of the selected frames, and
   the mappers' own errors decide.  ``docs/results.md`` has the measurements
   behind these choices.
5. **A turning camera** when both fail (``rotation``): the focal length that makes the verified pairs'
   homographies rotations (:mod:`reconstructors.calib.rotation`); a pan the mappers cannot triangulate still
   fixes it.  Refused when the homographies are not a turning camera's.
6. **Field-of-view prior** when that fails too: ``f = (max(W, H) / 2) / tan(fov / 2)``
   with ``fov_prior_deg`` = 65° on the longer side, about a phone's main camera
   in landscape video (COLMAP's own default, 1.2 * max(W, H), is 45°).

A mapper's answer is accepted when its largest model registers at least
``min_registered`` frames and ``min_registered_ratio`` of the selected ones,
and its focal length gives a field of view between ``min_fov_deg`` and
``max_fov_deg``.  :class:`CalibResult` says which path was taken and why,
with per-stage timing, ready for ``result.json``.
"""

from __future__ import annotations

import math
import shutil
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np

from reconstructors.calib.config import CalibConfig
from reconstructors.calib.fov import focal_for_fov, fov_deg
from reconstructors.calib.rotation import rotation_calibration
from reconstructors.calib.select import select_init_frames
from reconstructors.colmap.common import match_listed_pairs, sift_first_octave
from reconstructors.colmap.pairs import read_largest_features, screen_matches, screened_pairs, sequential_pairs
from reconstructors.priors.errors import FrameUnusable
from wildbench.core.colmap_model import camera_to_intrinsics, image_name, import_in_name_order
from wildbench.core.errors import ConfigError
from wildbench.core.logs import collapsed_stderr
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.core.timing import StageTiming, Stopwatch

CalibPath = Literal["given", "sequence", "glomap", "incremental", "rotation", "fov_prior"]


@dataclass(frozen=True, kw_only=True)
class SfmStart:
    """The chosen mapper's poses of the selected frames (world-to-camera, the model's own world and scale)
    and the median depth of its points in those cameras: a start for a SLAM that needs no parallax of its own."""

    frames: np.ndarray  # (N,) sequence frame indices, sorted
    R: np.ndarray  # (N, 3, 3)
    t: np.ndarray  # (N, 3)
    median_depth: float

    @classmethod
    def from_model(cls, model: Any, sequence: Sequence) -> "SfmStart | None":
        from wildbench.core.colmap_model import model_poses

        poses = model_poses(model, sequence)
        if len(poses) < 2:
            return None
        xyz = np.array([p.xyz for p in model.points3D.values()], dtype=np.float64).reshape(-1, 3)
        z = (np.einsum("nij,mj->nmi", poses.R, xyz) + poses.t[:, None, :])[..., 2] if len(xyz) else np.zeros((1, 0))
        z = z[z > 0]
        if len(z) == 0:
            return None
        return cls(frames=poses.frame_indices, R=poses.R, t=poses.t, median_depth=float(np.median(z)))


@dataclass(kw_only=True)
class CalibResult:
    """Outcome of :func:`resolve_intrinsics`: the camera, the path taken and why, with timing."""

    intrinsics: Intrinsics
    path: CalibPath
    reason: str
    frames: list[int] = field(default_factory=list)  # frames used by the mappers
    n_registered: int = 0
    attempts: list[dict[str, Any]] = field(default_factory=list)  # one entry per mapper tried
    selection: dict[str, Any] = field(default_factory=dict)  # frame-selection statistics
    matching: dict[str, Any] = field(default_factory=dict)  # which pairs of the frames were matched
    stages: list[StageTiming] = field(default_factory=list)
    wall_s: float = 0.0
    #: The chosen mapper's model as a start (:class:`SfmStart`), when a mapper's answer was used.
    start: SfmStart | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for ``result.json``."""
        return {"path": self.path, "reason": self.reason, "intrinsics": self.intrinsics.to_dict(),
                "focal": self.intrinsics.focal, "frames": list(self.frames), "n_registered": self.n_registered,
                "attempts": list(self.attempts), "selection": dict(self.selection), "matching": dict(self.matching),
                "stages": [asdict(s) for s in self.stages], "wall_s": self.wall_s}


def focal_intrinsics(width: int, height: int, focal: float, model: str = "SIMPLE_PINHOLE") -> Intrinsics:
    """A camera of focal length ``focal`` (pixels), principal point at the centre, no distortion."""
    params = (float(focal), width / 2.0, height / 2.0) + ((0.0,) if model == "SIMPLE_RADIAL" else ())
    return Intrinsics(model=model, width=width, height=height, params=params)


def fov_prior_intrinsics(width: int, height: int, fov_deg: float, model: str = "SIMPLE_PINHOLE") -> Intrinsics:
    """The documented fallback: ``f = (max(W, H) / 2) / tan(fov / 2)``, principal point at the centre."""
    return focal_intrinsics(width, height, focal_for_fov(fov_deg, width, height), model)


def _build_database(sequence: Sequence, frames: list[int], work: Path, config: CalibConfig, seed: int,
                    mask_provider: Any | None, record: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """SIFT + matching (``matching``) of ``frames`` into ``work/database.db``; returns (database, image folder).
    ``record``, when given, receives which pairs were matched."""
    database, image_root, names = _extract_features(sequence, frames, work, config, mask_provider)
    info = _match_frames(database, names, work, config, seed)
    if record is not None:
        record.update(info)
    return database, image_root


def _extract_features(sequence: Sequence, frames: list[int], work: Path, config: CalibConfig,
                      mask_provider: Any | None) -> tuple[Path, Path, list[str]]:
    """SIFT of ``frames`` (masked by ``mask_provider``) into a new ``work/database.db``; returns (database, image
    folder, the frames' image names)."""
    import cv2
    import pycolmap

    database = work / "database.db"
    database.unlink(missing_ok=True)
    names = [image_name(sequence, i) for i in frames]
    image_root = sequence.root / "images"
    reader = pycolmap.ImageReaderOptions(camera_model=config.camera_model, camera_params="")
    if mask_provider is not None:
        mask_dir = work / "masks"
        shutil.rmtree(mask_dir, ignore_errors=True)
        for i, name in zip(frames, names):
            try:
                keep = mask_provider.keep_mask(i)
            except FrameUnusable:  # nothing to take features from: the frame is mapped without any
                keep = np.zeros((sequence.height, sequence.width), bool)
            target = mask_dir / f"{name}.png"
            target.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(target), keep.astype(np.uint8) * 255)
        reader.mask_path = str(mask_dir)
    threads = max(config.num_threads, config.feature_threads)
    import_in_name_order(database, image_root, names, reader)  # the same database for any thread count
    extraction = pycolmap.FeatureExtractionOptions(num_threads=threads, max_image_size=config.max_image_size)
    extraction.sift.max_num_features = config.max_num_features
    extraction.sift.first_octave = sift_first_octave(sequence.width, sequence.height, config.first_octave,
                                                     config.double_below, config.max_image_size)
    pycolmap.extract_features(database, image_root, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extraction, device=pycolmap.Device.cpu)
    return database, image_root, names


def _match_frames(database: Path, names: list[str], work: Path, config: CalibConfig, seed: int) -> dict[str, Any]:
    """Match (``matching``) and verify the extracted frames ``names`` in ``database``; returns which pairs."""
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions(num_threads=config.match_threads)
    verification = _verification_options(config, seed)
    n = len(names)
    if config.matching == "screened":
        pairs, info = _screened_pairs(database, names, config)
        match_listed_pairs(database, names, sorted(pairs), work / "pairs.txt", matching, verification)
        return info
    if config.matching == "sequential" and names == sorted(names):  # COLMAP pairs frames in the names' order
        pairing = pycolmap.SequentialPairingOptions(overlap=config.overlap, quadratic_overlap=True)
        pycolmap.match_sequential(database, matching_options=matching, pairing_options=pairing,
                                  verification_options=verification, device=pycolmap.Device.cpu)
        return {"method": "sequential", "pairs": len(sequential_pairs(n, config.overlap, quadratic=True))}
    pycolmap.match_exhaustive(database, matching_options=matching, verification_options=verification,
                              device=pycolmap.Device.cpu)
    return {"method": "exhaustive", "pairs": n * (n - 1) // 2}


def _verification_options(config: CalibConfig, seed: int) -> Any:
    """The two-view geometry options of the self-calibration's matching (COLMAP's, planar above
    ``max_H_inlier_ratio``, seeded RANSAC)."""
    import pycolmap

    verification = pycolmap.TwoViewGeometryOptions(max_H_inlier_ratio=config.max_H_inlier_ratio)
    verification.ransac.random_seed = seed
    return verification


def _screened_pairs(database: Path, names: list[str], config: CalibConfig) -> tuple[set[tuple[int, int]],
                                                                                       dict[str, Any]]:
    """The pairs (indices into ``names``) that ``matching=screened`` matches, and its record: every pair screened
    by the frames' ``screen_features`` largest-scale features, each frame then matched with its
    ``screen_partners`` best-screened frames and the next one."""
    import pycolmap

    with pycolmap.Database.open(database) as db:
        ids = {image.name: image.image_id for image in db.read_all_images()}
    counts = screen_matches(read_largest_features(database, [ids[name] for name in names], config.screen_features))
    pairs = screened_pairs(counts, config.screen_min_matches, config.screen_partners)
    n = len(names)
    return pairs, {"method": "screened", "pairs": len(pairs), "of": n * (n - 1) // 2,
                   "screened_overlapping": int(np.sum(np.triu(counts, 1) >= config.screen_min_matches)),
                   "screen_features": config.screen_features, "screen_min_matches": config.screen_min_matches,
                   "screen_partners": config.screen_partners}


def _run_mapper(mapper: str, database: Path, image_root: Path, out: Path, config: CalibConfig, seed: int,
                database_ready: Callable[[], None] = lambda: None) -> dict:
    """One mapper's models (pycolmap's dict); ``database_ready`` is called once the database holds what the
    mappers after this one read (GLOMAP rewrites it by its view-graph calibration first)."""
    import pycolmap

    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    if mapper == "glomap":
        if config.view_graph_calibration:
            calib = pycolmap.ViewGraphCalibrationOptions(random_seed=seed)
            if not pycolmap.calibrate_view_graph(database, calib):
                raise RuntimeError("view-graph calibration failed")
        database_ready()
        options = pycolmap.GlobalPipelineOptions(num_threads=config.num_threads, random_seed=seed)
        options.mapper.num_threads = config.num_threads
        options.mapper.random_seed = seed
        if config.glomap_tracks_per_view > 0:
            options.mapper.track_required_tracks_per_view = config.glomap_tracks_per_view
        return pycolmap.global_mapping(database, image_root, out, options)
    database_ready()  # the incremental mapper does not write to the database
    options = pycolmap.IncrementalPipelineOptions(num_threads=config.num_threads, random_seed=seed)
    options.min_model_size = config.min_registered
    options.ba_global_frames_ratio = options.ba_global_points_ratio = config.incremental_ba_global_ratio
    return pycolmap.incremental_mapping(database, image_root, out, options)


def _attempt_mapper(mapper: str, sequence: Sequence, frames: list[int], database: Path, image_root: Path,
                    work: Path, config: CalibConfig, seed: int, need: int, watch: Stopwatch,
                    database_ready: Callable[[], None] = lambda: None
                    ) -> tuple[dict[str, Any], Intrinsics | None, Any]:
    """Run one mapper, again with the next seeds while its model is degenerate (``degenerate_retries``), unless
    the pairs it got are a turning camera's (:func:`_turning_focal`: no seed triangulates those); returns (the
    attempt's record, its camera, its largest model); ``ok`` says if accepted.  ``database_ready``: see
    :func:`_run_mapper`."""
    refused: list[dict[str, Any]] = []
    pristine = work / f"{database.name}.before-{mapper}"
    keep = config.degenerate_retries > 0 and database.is_file()
    if keep:  # a retry starts from the database this mapper got (view-graph calibration rewrites it)
        shutil.copyfile(database, pristine)
    for retry in range(config.degenerate_retries + 1):
        if retry and keep:
            shutil.copyfile(pristine, database)
        attempt, camera, best = _run_attempt(mapper, sequence, frames, database, image_root, work, config,
                                             seed + retry, need, watch, database_ready)
        if not attempt.get("degenerate") or retry == config.degenerate_retries:
            break
        if config.rotation:
            turning, record = _turning_focal(pristine if keep else database, sequence.width, sequence.height,
                                             config)
            if turning is not None:
                attempt["retries_skipped"] = f"the pairs are a turning camera's ({record['reason']})"
                break
        refused.append({k: attempt[k] for k in ("seed", "reason", "focal", "n_points", "n_registered")})
    pristine.unlink(missing_ok=True)
    if refused:
        attempt["degenerate_runs"] = refused
    return attempt, camera, best


def _turning_focal(database: Path, width: int, height: int, config: CalibConfig) -> tuple[float | None, dict[str, Any]]:
    """The focal length that makes the database's verified pairs' homographies rotations (a camera that only
    turns), or None when they are not, with the record (:func:`rotation_calibration`)."""
    return rotation_calibration(database, width, height, min_inliers=config.rotation_min_inliers,
                                min_pairs=config.rotation_min_pairs, max_residual=config.rotation_max_residual,
                                min_fov_deg=config.min_fov_deg, max_fov_deg=config.max_fov_deg)


def _once(action: Callable[[], None]) -> Callable[[], None]:
    """``action`` run on the first call only."""
    done: list[bool] = []

    def call() -> None:
        if not done:
            done.append(True)
            action()
    return call


def _run_mappers_side_by_side(sequence: Sequence, frames: list[int], database: Path, image_root: Path,
                              work: Path, config: CalibConfig, seed: int,
                              need: int) -> list[tuple[dict[str, Any], Intrinsics | None, Any]]:
    """Every mapper of ``config.mappers`` on a thread of its own, as :func:`_attempt_mapper` would run them one
    after the other: the first on ``database``, each later one on a copy of the database made when the
    mapper before it calls its ``database_ready`` (the copy holds what it would have read).  The caller times
    the whole as one stage (each attempt's record keeps its own wall time)."""
    from concurrent.futures import ThreadPoolExecutor

    mappers = list(config.mappers)
    databases = [database] + [work / f"{database.stem}.{m}{database.suffix}" for m in mappers[1:]]
    ready = [threading.Event() for _ in mappers]

    def run(k: int) -> tuple[dict[str, Any], Intrinsics | None, Any]:
        if k:
            ready[k - 1].wait()

        def copy_for_the_next() -> None:
            try:
                if k + 1 < len(mappers) and databases[k].is_file():
                    shutil.copyfile(databases[k], databases[k + 1])
            finally:
                ready[k].set()  # never leave the next mapper waiting
        hand_on = _once(copy_for_the_next)  # a retry does not hand on again
        try:
            return _attempt_mapper(mappers[k], sequence, frames, databases[k], image_root, work, config, seed,
                                   need, Stopwatch(), hand_on)
        finally:
            hand_on()  # also when the mapper failed before its database was ready

    with ThreadPoolExecutor(max_workers=len(mappers)) as pool:
        answers = [f.result() for f in [pool.submit(run, k) for k in range(len(mappers))]]
    for later in databases[1:]:
        later.unlink(missing_ok=True)
    return answers


def _run_attempt(mapper: str, sequence: Sequence, frames: list[int], database: Path, image_root: Path,
                 work: Path, config: CalibConfig, seed: int, need: int, watch: Stopwatch,
                 database_ready: Callable[[], None] = lambda: None) -> tuple[dict[str, Any], Intrinsics | None, Any]:
    """One run of one mapper with one seed and its verdict (``ok``; ``degenerate`` for too few points)."""
    m0 = time.perf_counter()
    attempt: dict[str, Any] = {"mapper": mapper, "ok": False, "seed": seed}
    try:
        with watch.stage(f"calib.{mapper}"):
            models = _run_mapper(mapper, database, image_root, work / mapper, config, seed, database_ready)
    except Exception as exc:  # pycolmap raises plain RuntimeErrors
        models = {}
        attempt["reason"] = f"{mapper} raised: {exc}"
    attempt["wall_s"] = time.perf_counter() - m0
    attempt["n_models"] = len(models)
    if not models:
        attempt.setdefault("reason", f"{mapper} produced no model")
        return attempt, None, None
    best = max(models.values(), key=lambda r: r.num_reg_images())
    n_reg = int(best.num_reg_images())
    camera = camera_to_intrinsics(next(iter(best.cameras.values())))
    W, H = sequence.width, sequence.height
    fov = fov_deg(camera.focal, W, H)
    index_of = {image_name(sequence, i): i for i in frames}
    registered = sorted(index_of[im.name] for im in best.images.values() if im.has_pose and im.name in index_of)
    n_points = int(best.num_points3D())
    attempt.update(n_registered=n_reg, focal=camera.focal, fov_deg=fov, intrinsics=camera.to_dict(),
                   registered=registered, n_points=n_points,
                   reprojection_error_px=float(best.compute_mean_reprojection_error()))
    if n_reg < need:
        attempt["reason"] = f"{mapper} registered {n_reg} of {len(frames)} frames (need {need})"
    elif n_points < config.min_points_per_frame * n_reg:
        attempt["degenerate"] = True
        attempt["reason"] = (f"{mapper} (seed {seed}) is degenerate: {n_points} points for {n_reg} frames "
                             f"(< {config.min_points_per_frame:g} per frame)")
    elif not config.min_fov_deg <= fov <= config.max_fov_deg:
        attempt["reason"] = (f"{mapper} focal {camera.focal:.1f} px gives a {fov:.1f}° field of view, "
                             f"outside [{config.min_fov_deg}, {config.max_fov_deg}]")
    else:
        attempt["ok"] = True
        attempt["reason"] = f"{mapper} registered {n_reg} of {len(frames)} frames"
    return attempt, camera, best


def common_ground_score(model: Any, keep_names: set[str], database: Path, image_root: Path, out: Path, *,
                        seed: int, num_threads: int) -> dict[str, Any]:
    """Score a mapper's answer on given frames: its poses for ``keep_names`` only, points re-triangulated from
    the database's matches, bundle adjustment with the intrinsics free; mean reprojection error and counts."""
    import pycolmap

    cut = pycolmap.Reconstruction(model)
    for frame_id in {im.frame_id for im in cut.images.values() if im.has_pose and im.name not in keep_names}:
        cut.deregister_frame(frame_id)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    options = pycolmap.IncrementalPipelineOptions(num_threads=num_threads, random_seed=seed)
    refined = pycolmap.triangulate_points(cut, database, image_root, out, clear_points=True, options=options,
                                          refine_intrinsics=True)
    n_obs = int(sum(p.track.length() for p in refined.points3D.values()))
    return {"reprojection_error_px": float(refined.compute_mean_reprojection_error()), "n_observations": n_obs,
            "n_points": int(refined.num_points3D()), "n_frames": int(refined.num_reg_images()),
            "focal": float(camera_to_intrinsics(next(iter(refined.cameras.values()))).focal)}


def _cross_check(accepted: list[tuple[dict[str, Any], Intrinsics, Any]], sequence: Sequence, database: Path,
                 image_root: Path, work: Path, config: CalibConfig,
                 seed: int) -> tuple[dict[str, Any], Intrinsics, str]:
    """The accepted answer whose camera explains the common frames best (see the module doc)."""
    most = max(a["n_registered"] for a, _, _ in accepted)
    eligible = []
    for answer in accepted:
        if answer[0]["n_registered"] >= config.good_registered_ratio * most:
            eligible.append(answer)
        else:
            answer[0]["cross_check"] = {"excluded": f"registered {answer[0]['n_registered']} < "
                                                    f"{config.good_registered_ratio:g} x {most}"}
    largest_attempt, largest_camera, _ = max(eligible, key=lambda a: a[0]["n_registered"])
    if len(eligible) == 1:
        return largest_attempt, largest_camera, (f"cross-check: only {largest_attempt['mapper']} registered "
                                                 "enough frames")
    common = set.intersection(*(set(a["registered"]) for a, _, _ in eligible))
    if len(common) < config.min_registered:
        return largest_attempt, largest_camera, (f"cross-check: the answers share {len(common)} frames "
                                                 f"(< {config.min_registered}), the one registering most is used")
    keep = {image_name(sequence, i) for i in common}
    scored = []
    for attempt, camera, model in eligible:
        try:
            score = common_ground_score(model, keep, database, image_root, work / f"{attempt['mapper']}_check",
                                        seed=seed, num_threads=config.num_threads)
        except Exception as exc:  # pycolmap raises plain RuntimeErrors
            attempt["cross_check"] = {"failed": str(exc)}
            continue
        attempt["cross_check"] = score
        scored.append((score["reprojection_error_px"], attempt, camera))
    if not scored:
        return largest_attempt, largest_camera, "cross-check failed for every answer; the one registering most is used"
    error, attempt, camera = min(scored, key=lambda s: s[0])
    table = ", ".join(f"{a['mapper']} {e:.3f} px" for e, a, _ in scored)
    return attempt, camera, (f"cross-check on the {len(common)} common frames (re-triangulated, bundle-adjusted "
                             f"mean reprojection error): {table}")


def initialise_intrinsics(sequence: Sequence, workdir: str | Path, config: CalibConfig | None = None, *,
                          seed: int = 0, progress: Progress = null_progress,
                          mask_provider: Any | None = None) -> CalibResult:
    """Estimate the shared camera from the images: selection, GLOMAP, incremental, field-of-view prior.

    ``mask_provider`` (optional, a :class:`reconstructors.priors.masks.MaskProvider`)
    keeps SIFT features off masked pixels (dynamic objects, sky).
    Scratch files go to ``workdir / "calib"``; what COLMAP and Ceres print
    meanwhile is kept in ``calib/calib.log`` and printed afterwards with
    repeated lines collapsed.  Never raises for a failed mapper: the fallback
    path and the reason are in the result.
    """
    config = config or CalibConfig()
    work = Path(workdir) / "calib"
    work.mkdir(parents=True, exist_ok=True)
    with collapsed_stderr(work / "calib.log"):
        return _initialise_intrinsics(sequence, work, config, seed=seed, progress=progress,
                                      mask_provider=mask_provider)


def _initialise_intrinsics(sequence: Sequence, work: Path, config: CalibConfig, *, seed: int, progress: Progress,
                           mask_provider: Any | None) -> CalibResult:
    t0 = time.perf_counter()
    watch = Stopwatch()
    W, H = sequence.width, sequence.height
    with watch.stage("calib.select"):
        frames, selection = select_init_frames(sequence, config, progress)
    attempts: list[dict[str, Any]] = []
    reasons: list[str] = []
    matching: dict[str, Any] = {}
    database: Path | None = None
    if len(frames) < config.frames_to_map:
        reasons.append(f"only {len(frames)} frames with enough parallax and sharpness "
                       f"(need {config.frames_to_map}; flow at least {selection['min_flow']:g} of the "
                       f"longer side)")
    else:
        try:
            with watch.stage("calib.features"):
                database, image_root = _build_database(sequence, frames, work, config, seed, mask_provider,
                                                       record=matching)
        except Exception as exc:  # pycolmap raises plain RuntimeErrors
            reasons.append(f"feature extraction/matching failed: {exc}")
            database = None
        if database is not None:
            need = max(config.min_registered, math.ceil(config.min_registered_ratio * len(frames)))
            good = math.ceil(config.good_registered_ratio * len(frames))
            accepted: list[tuple[dict[str, Any], Intrinsics, Any]] = []
            side_by_side = config.cross_check and config.mappers_side_by_side and len(config.mappers) > 1
            answers: list[tuple[dict[str, Any], Intrinsics | None, Any]] = []
            if side_by_side:
                with watch.stage("calib.mapping"):  # both mappers at once: one stage, the process's CPU
                    answers = _run_mappers_side_by_side(sequence, frames, database, image_root, work, config, seed,
                                                        need)
            for k, mapper in enumerate(config.mappers):
                attempt, camera, model = answers[k] if side_by_side else _attempt_mapper(
                    mapper, sequence, frames, database, image_root, work, config, seed, need, watch)
                attempts.append(attempt)
                if not attempt["ok"]:
                    reasons.append(attempt["reason"])
                    continue
                accepted.append((attempt, camera, model))
                if config.cross_check:
                    continue
                if attempt["n_registered"] >= good:
                    break
                reasons.append(f"{attempt['reason']} (< {good}: trying the next mapper too)")
            if accepted:
                if config.cross_check and len(accepted) > 1:
                    with watch.stage("calib.cross_check"):
                        attempt, camera, why = _cross_check(accepted, sequence, database, image_root, work,
                                                            config, seed)
                    reasons.append(why)
                else:
                    # more frames wins; between equals, the lower mean reprojection error (same frames, better fit)
                    attempt, camera, _ = max(accepted, key=lambda a: (a[0]["n_registered"],
                                                                      -a[0]["reprojection_error_px"]))
                why = "; ".join(reasons + [f"using {attempt['mapper']}: {attempt['reason']}"])
                model = next(m for a, _c, m in accepted if a is attempt)
                return CalibResult(intrinsics=camera, path=attempt["mapper"], reason=why, frames=frames,
                                   n_registered=attempt["n_registered"], attempts=attempts, selection=selection,
                                   matching=matching, stages=watch.stages, wall_s=time.perf_counter() - t0,
                                   start=SfmStart.from_model(model, sequence))
    if database is not None and config.rotation:
        with watch.stage("calib.rotation"):
            focal, record = _turning_focal(database, W, H, config)
        attempts.append(record)
        reasons.append(record["reason"])
        if focal is not None:
            return CalibResult(intrinsics=focal_intrinsics(W, H, focal, config.camera_model), path="rotation",
                               reason="; ".join(reasons), frames=frames, attempts=attempts, selection=selection,
                               matching=matching, stages=watch.stages, wall_s=time.perf_counter() - t0)
    prior = fov_prior_intrinsics(W, H, config.fov_prior_deg, config.camera_model)
    reasons.append(f"using the {config.fov_prior_deg:g}° field-of-view prior (f = {prior.focal:.1f} px)")
    return CalibResult(intrinsics=prior, path="fov_prior", reason="; ".join(reasons), frames=frames,
                       attempts=attempts, selection=selection, matching=matching, stages=watch.stages,
                       wall_s=time.perf_counter() - t0)


def parse_intrinsics(text: str, width: int, height: int) -> Intrinsics:
    """Intrinsics from the ``intrinsics=`` config value: ``"f"`` or ``"fx,fy,cx,cy"`` (pixels); ConfigError
    naming the value otherwise."""
    try:
        values = [float(v) for v in str(text).replace(" ", "").split(",") if v != ""]
    except ValueError:
        values = []
    if len(values) == 1:
        values = [values[0], values[0], width / 2.0, height / 2.0]
    if len(values) != 4 or not all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise ConfigError(f"intrinsics={text!r}: expected 'f' or 'fx,fy,cx,cy' with positive focal lengths (pixels)")
    fx, fy, cx, cy = values
    return Intrinsics.pinhole(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height)


def resolve_intrinsics(sequence: Sequence, workdir: str | Path, mode: Literal["auto", "sequence"] = "auto", *,
                       given: Intrinsics | None = None, config: CalibConfig | None = None, seed: int = 0,
                       progress: Progress = null_progress, mask_provider: Any | None = None) -> CalibResult:
    """The camera a reconstructor should use (config key ``calib=auto|sequence``).

    - ``given`` (intrinsics set explicitly, e.g. through ``--set``) wins in both modes: path ``given``.
    - ``sequence``: the intrinsics in ``sequence.json`` (path ``sequence``); ConfigError when it has none.
    - ``auto``: :func:`initialise_intrinsics` from the images, ignoring ``sequence.json``, as on an
      in-the-wild video; this is what the ``calib`` ablation compares against ``sequence``.
    """
    if given is not None:
        if (given.width, given.height) != (sequence.width, sequence.height):
            raise ConfigError(f"given intrinsics are for {given.width}x{given.height}, "
                              f"the sequence is {sequence.width}x{sequence.height}")
        return CalibResult(intrinsics=given, path="given", reason="intrinsics given in the configuration")
    if mode == "sequence":
        if sequence.intrinsics is None:
            raise ConfigError(f"calib=sequence but {sequence.root / 'sequence.json'} has no intrinsics; "
                              f"use calib=auto")
        return CalibResult(intrinsics=sequence.intrinsics, path="sequence", reason="intrinsics from sequence.json")
    if mode != "auto":
        raise ConfigError(f"calib={mode!r} is not one of auto, sequence")
    return initialise_intrinsics(sequence, workdir, config, seed=seed, progress=progress,
                                 mask_provider=mask_provider)
