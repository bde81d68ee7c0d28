"""What the ``colmap`` and ``glomap`` baselines share: config, SIFT extraction, pair generation and matching.

Extraction (pycolmap SIFT on the CPU):

* one camera shared by every frame (``CameraMode.SINGLE``), model
  ``camera_model`` (``SIMPLE_RADIAL`` by default);
* with ``known_intrinsics=true`` and intrinsics in ``sequence.json`` the camera
  starts from them (converted to ``camera_model``) and the mappers keep them
  fixed; otherwise the focal length starts from COLMAP's prior
  ``1.2 max(W, H)`` and is self-calibrated;
* ``max_image_size`` caps the longer image side used for extraction (0: the
  sequence's size); keypoints are scaled back, so models keep the sequence's
  resolution;
* the sequence's ``masks/`` (nonzero = keep) are passed to COLMAP when present
  and ``use_masks=true``, or with ``use_masks=auto`` (default) when the sequence
  is not rendered by wildbench (a rendered sequence's masks are ground truth,
  which a real video does not have).

Matching, as the paper ran the baselines (Sec. IV-A.4):

* sequential pairs: every frame with the ``overlap`` (20) frames after it, so
  each frame meets 20 frames before and after (``quadratic_overlap`` adds
  COLMAP's extra ``i + 2^k`` pairs; off by default);
* loop candidates: COLMAP's vocabulary tree needs a vocabulary file that is not
  available offline, so candidate pairs come from the project's own retrieval
  (:mod:`reconstructors.retrieval`): a VLAD (or bag-of-words) descriptor over
  the frames' RootSIFT descriptors read back from the database, with a
  vocabulary trained by seeded k-means on this sequence, and the
  ``loop_candidates`` most similar frames outside the sequential window;
* all pairs are matched and geometrically verified by pycolmap
  (``match_image_pairs``) in chunks, so progress can be reported;
* ``max_H_inlier_ratio`` is 0.95 instead of COLMAP's 0.8: a pair is labelled
  planar/panoramic when the homography explains more than this fraction of
  the fundamental-matrix inliers.  Man-made (and synthetic box) scenes are
  mostly planes, and with 0.8 many good pairs are labelled planar
  (``docs/results.md`` has what that did to the global mapper).

Determinism: COLMAP's multi-threaded matching and mapping are not
deterministic between identical runs.  With ``threads=1`` every stage runs on
one thread with the run's seed in every RANSAC/mapper PRNG, which makes the
output repeatable; ``details.deterministic`` records which case a run is.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Literal, Mapping

import cv2  # noqa: F401  - must be loaded before pycolmap: the other order crashes cv2's PNG writer
import numpy as np

from reconstructors.base import ReconstructionFailed, ReconstructionOutput, Reconstructor, ReconstructorConfig
from reconstructors.colmap.log import ColmapLog
from reconstructors.colmap.pairs import loop_candidate_pairs, sequential_pairs
from reconstructors.priors.settings import is_synthetic
from wildbench.core.colmap_model import image_name, import_in_name_order
from wildbench.core.config import help_text as _help
from wildbench.core.progress import Progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.core.timing import Stopwatch

CameraModel = Literal["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"]
#: COLMAP's focal prior when nothing is known: ``default_focal_length_factor`` times max(W, H).
FOCAL_PRIOR_FACTOR = 1.2


def reads_mask_folder(use_masks: bool | str, sequence: Sequence) -> bool:
    """Whether extraction keeps features only inside ``sequence``'s ``masks/`` (``use_masks``, see module doc)."""
    if not sequence.has("masks") or use_masks is False:
        return False
    return use_masks is True or not is_synthetic(sequence)


@dataclass(kw_only=True)
class SfmConfig(ReconstructorConfig):
    """Options shared by the pycolmap baselines (feature extraction and matching)."""

    max_image_size: int = field(default=0, metadata=_help(
        "longest image side for SIFT extraction, 0 = the sequence's size (the paper ran the baselines at 2K)"))
    threads: int = field(default=-1, metadata=_help(
        "threads for every stage, -1 = all cores; 1 makes the run deterministic (multi-threaded COLMAP is not)"))
    match_threads: int = field(default=0, metadata=_help(
        "threads for matching, 0 = as threads; 1 makes the matches repeatable (COLMAP's matcher on more threads "
        "does not always write the same ones; its geometric verification runs beside it either way)"))
    camera_model: CameraModel = field(default="SIMPLE_RADIAL", metadata=_help(
        "COLMAP camera model of the one camera shared by all frames"))
    known_intrinsics: bool = field(default=True, metadata=_help(
        "start from the sequence's intrinsics and keep them fixed when it has them; false: self-calibrate"))
    use_masks: bool | Literal["auto"] = field(default="auto", metadata=_help(
        "ignore features outside the sequence's masks/ when it has them: true, false, or auto (default: a "
        "recorded or user-made masks/ folder yes, a rendered sequence's ground-truth masks no, as on a real video)"))
    max_num_features: int = field(default=8192, metadata=_help("SIFT features per image (COLMAP's default)"))
    first_octave: int = field(default=-1, metadata=_help(
        "SIFT's first octave: -1 (COLMAP's default) doubles the image first (about 3x the keypoints at 4x the "
        "cost on 512x288 frames), 0 starts at the image's own size"))
    overlap: int = field(default=20, metadata=_help("sequential matching: frames matched before and after each frame"))
    quadratic_overlap: bool = field(default=False, metadata=_help(
        "also match frame i with i + 2^k (COLMAP's quadratic overlap)"))
    loop_candidates: int = field(default=5, metadata=_help(
        "retrieval loop candidates per frame outside the sequential window, 0 = sequential matching only"))
    retrieval: Literal["vlad", "bow"] = field(default="vlad", metadata=_help(
        "global descriptor for loop candidates: VLAD or tf-idf bag of words over RootSIFT"))
    vocabulary_size: int = field(default=64, metadata=_help(
        "visual words of the retrieval vocabulary (k-means on this sequence's descriptors)"))
    max_H_inlier_ratio: float = field(default=0.95, metadata=_help(
        "two-view geometry: above this H/F inlier ratio a pair counts as planar (COLMAP default 0.8, see docs)"))
    min_num_inliers: int = field(default=15, metadata=_help("two-view geometry: inliers for a verified pair"))
    match_chunk: int = field(default=400, metadata=_help("pairs per matching call (progress granularity)"))

    def __post_init__(self) -> None:
        if self.max_image_size < 0:
            raise ValueError(f"max_image_size={self.max_image_size} must be >= 0")
        if self.threads == 0 or self.threads < -1:
            raise ValueError(f"threads={self.threads} must be -1 (all cores) or positive")
        if self.match_threads < -1:
            raise ValueError(f"match_threads={self.match_threads} must be -1 (all cores), 0 (as threads) or positive")
        if self.overlap < 1:
            raise ValueError(f"overlap={self.overlap} must be positive")
        if self.loop_candidates < 0:
            raise ValueError(f"loop_candidates={self.loop_candidates} must be >= 0")
        if not 0.0 < self.max_H_inlier_ratio <= 1.0:
            raise ValueError(f"max_H_inlier_ratio={self.max_H_inlier_ratio} must be in (0, 1]")
        if self.first_octave < -1:
            raise ValueError(f"first_octave={self.first_octave} must be >= -1")
        if self.vocabulary_size < 1 or self.match_chunk < 1 or self.max_num_features < 1:
            raise ValueError("vocabulary_size, match_chunk and max_num_features must be positive")


def plain(value: Any) -> Any:
    """pycolmap option dicts (enums, arrays) as JSON-ready values."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return getattr(value, "name", str(value))


def pycolmap_version() -> str:
    import pycolmap

    return str(pycolmap.__version__)


# -- camera ------------------------------------------------------------------

def camera_params(intrinsics: Intrinsics, model: str) -> tuple[list[float], list[str]]:
    """``intrinsics`` expressed in COLMAP ``model``; also notes on distortion that could not be carried over."""
    K = intrinsics.K()
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    p = intrinsics.params
    source = {"SIMPLE_RADIAL": {"k1": p[3]} if intrinsics.model == "SIMPLE_RADIAL" else {},
              "RADIAL": {"k1": p[3], "k2": p[4]} if intrinsics.model == "RADIAL" else {},
              "OPENCV": dict(zip(("k1", "k2", "p1", "p2"), p[4:8])) if intrinsics.model == "OPENCV" else {}}
    dist = source.get(intrinsics.model, {})
    notes = []
    if model == "SIMPLE_PINHOLE":
        params, kept = [(fx + fy) / 2, cx, cy], ()
    elif model == "PINHOLE":
        params, kept = [fx, fy, cx, cy], ()
    elif model == "SIMPLE_RADIAL":
        params, kept = [(fx + fy) / 2, cx, cy, dist.get("k1", 0.0)], ("k1",)
    elif model == "RADIAL":
        params, kept = [(fx + fy) / 2, cx, cy, dist.get("k1", 0.0), dist.get("k2", 0.0)], ("k1", "k2")
    elif model == "OPENCV":
        params, kept = [fx, fy, cx, cy] + [dist.get(k, 0.0) for k in ("k1", "k2", "p1", "p2")], ("k1", "k2", "p1",
                                                                                                 "p2")
    else:
        raise ValueError(f"unsupported camera model {model!r}")
    dropped = {k: v for k, v in dist.items() if k not in kept and abs(v) > 0}
    if dropped:
        notes.append(f"distortion {dropped} of the sequence's {intrinsics.model} camera is not representable "
                     f"in {model} and was dropped")
    if model.startswith("SIMPLE") and abs(fx - fy) > 1e-6 * max(fx, fy):
        notes.append(f"fx={fx:g} and fy={fy:g} differ; {model} uses their mean")
    return [float(v) for v in params], notes


# -- the pipeline up to the mapper ------------------------------------------

@dataclass(kw_only=True)
class Prepared:
    """Everything the mappers need after extraction and matching."""

    database: Path
    image_root: Path
    names: list[str]
    image_ids: list[int]
    fixed_intrinsics: bool
    details: dict[str, Any]


def sift_first_octave(width: int, height: int, first_octave: int, double_below: int,
                      max_image_size: int = 0) -> int:
    """SIFT's first octave for frames of ``width`` x ``height``: ``first_octave``, but -1 (the image doubled)
    when the shorter side as extracted (after ``max_image_size``, 0 = none) is below ``double_below``."""
    longest = max(width, height)
    scale = min(1.0, max_image_size / longest) if max_image_size > 0 else 1.0
    return -1 if min(width, height) * scale < double_below else first_octave


def _threads(cfg: SfmConfig) -> int:
    return cfg.threads


def matching_options(cfg: SfmConfig) -> Any:
    """pycolmap's matching options for ``cfg``: CPU, on ``match_threads`` threads (0: ``threads``)."""
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = cfg.match_threads or _threads(cfg)
    matching.use_gpu = False
    return matching


def _seed(seed: int) -> int:
    """COLMAP treats negative seeds as 'random': map the run's seed to a valid non-negative one."""
    return int(seed) % (2**31 - 1)


def seeded_incremental_options(threads: int, seed: int, min_num_matches: int):
    """``pycolmap.IncrementalPipelineOptions`` with the run's seed in every random choice, ``threads`` threads,
    pairs of at least ``min_num_matches`` matches, on the CPU and without colours."""
    import pycolmap

    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = threads
    options.random_seed = _seed(seed)
    options.mapper.random_seed = _seed(seed)
    options.triangulation.random_seed = _seed(seed)
    options.min_num_matches = min_num_matches
    options.ba_use_gpu = False
    options.extract_colors = False
    return options


@dataclass(frozen=True)
class LighterSift:
    """SIFT settings for some of the frames that differ from the rest's (e.g. smaller and fewer features)."""

    names: frozenset[str]
    max_image_size: int
    max_num_features: int
    first_octave: int


def extract(sequence: Sequence, workdir: Path, cfg: SfmConfig, seed: int, progress: Progress,
            log: ColmapLog, *, image_names: list[str] | None = None,
            keep_mask: "Callable[[int], np.ndarray | None] | None" = None,
            lighter: LighterSift | None = None,
            given: "Mapping[str, Callable[[], tuple[np.ndarray, np.ndarray]]] | None" = None
            ) -> tuple[Path, dict[str, Any]]:
    """SIFT extraction into a new database; returns it and the extraction details.

    ``image_names`` restricts extraction to those frames (COLMAP image names); default every frame.
    ``keep_mask(frame)`` (a keep-mask, True = usable, or None for no mask) replaces the sequence's masks/.
    ``lighter``: the frames among them extracted with its settings instead of ``cfg``'s (keypoints are in
    the frame's own pixels either way); ``details.lighter`` has their count and keypoints.  ``given``: frames
    whose SIFT comes from elsewhere, name -> a function giving (points, descriptors) as
    :func:`write_opencv_features` takes them, called when the frame is written (one frame in memory at a
    time): imported but not extracted, their keypoints on masked pixels dropped as the extraction drops them;
    ``details.given`` has their count and keypoints."""
    import pycolmap

    database = workdir / "database.db"
    image_root = (sequence.root / "images").resolve()
    names = list(image_names) if image_names is not None else [image_name(sequence, i) for i in range(len(sequence))]
    given = {n: given[n] for n in names if n in given} if given else {}  # in the names' order
    details: dict[str, Any] = {}
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = cfg.camera_model
    reader.default_focal_length_factor = FOCAL_PRIOR_FACTOR
    fixed = False
    if cfg.known_intrinsics and sequence.intrinsics is not None:
        params, notes = camera_params(sequence.intrinsics, cfg.camera_model)
        reader.camera_params = ",".join(f"{v:.17g}" for v in params)
        fixed = True
        details["intrinsics_source"] = "sequence (fixed)"
        if notes:
            details["intrinsics_notes"] = notes
    elif cfg.known_intrinsics:
        details["intrinsics_source"] = f"none in sequence: self-calibrated from f = {FOCAL_PRIOR_FACTOR} max(W, H)"
    else:
        details["intrinsics_source"] = f"known_intrinsics=false: self-calibrated from f = {FOCAL_PRIOR_FACTOR} max(W, H)"
    if keep_mask is None and reads_mask_folder(cfg.use_masks, sequence):
        keep_mask = sequence.read_mask
    index_of = {image_name(sequence, i): i for i in range(len(sequence))}
    if keep_mask is not None:
        mask_dir = workdir / "masks"
        mask_dir.mkdir(parents=True, exist_ok=True)
        for name in (n for n in names if n not in given):  # the given frames' masks are applied here
            keep = keep_mask(index_of[name])
            keep = np.ones((sequence.height, sequence.width), bool) if keep is None else keep
            target = mask_dir / f"{name}.png"
            target.parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(target), keep.astype(np.uint8) * 255):
                raise OSError(f"cannot write {target}")
        reader.mask_path = str(mask_dir)
        details["masks"] = True
    else:
        details["masks"] = False
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = _threads(cfg)
    extraction.use_gpu = False
    extraction.max_image_size = cfg.max_image_size if cfg.max_image_size > 0 else max(sequence.width,
                                                                                      sequence.height)
    extraction.sift.max_num_features = cfg.max_num_features
    extraction.sift.first_octave = cfg.first_octave
    groups = [([n for n in names if (lighter is None or n not in lighter.names) and n not in given], extraction)]
    if lighter is not None:
        light = pycolmap.FeatureExtractionOptions(extraction.todict())
        light.max_image_size = lighter.max_image_size
        light.sift.max_num_features = lighter.max_num_features
        light.sift.first_octave = lighter.first_octave
        groups.append(([n for n in names if n in lighter.names and n not in given], light))
    chunk = max(10, min(100, len(names) // 10 or 1))
    import_in_name_order(database, image_root, names, reader)  # the same database for any thread count
    progress("extract", 0, len(names))
    done = 0
    if given:
        with pycolmap.Database.open(database) as db:
            id_of = {im.name: int(im.image_id) for im in db.read_all_images()}
            for name, features in given.items():
                keep = keep_mask(index_of[name]) if keep_mask is not None else None
                write_opencv_features(db, id_of[name], *features(), keep)
                done += 1
                progress("extract", done, len(names))
    for group, options in groups:
        for start in range(0, len(group), chunk):
            if done > 0:
                reader.existing_camera_id = 1  # every chunk joins the one camera created by the first
            with log.capture("extract"):
                pycolmap.extract_features(database, image_root, image_names=group[start:start + chunk],
                                          camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                          extraction_options=options, device=pycolmap.Device.cpu)
            done += len(group[start:start + chunk])
            progress("extract", done, len(names))
    with pycolmap.Database.open(database) as db:
        cameras = db.read_all_cameras()
        keypoints_of = {im.name: db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()}
        n_keypoints = [keypoints_of[n] for n in groups[0][0] if n in keypoints_of]
        given_keypoints = [keypoints_of[n] for n in given if n in keypoints_of]
    if len(cameras) != 1:
        raise RuntimeError(f"expected one shared camera in the database, found {len(cameras)}")
    camera = cameras[0]
    details.update({
        "camera_model": cfg.camera_model,
        "fixed_intrinsics": fixed,
        "initial_camera": {"params": [float(v) for v in camera.params], "width": int(camera.width),
                           "height": int(camera.height)},
        "focal_prior": {"has_prior_focal_length": bool(camera.has_prior_focal_length),
                        "focal": float(camera.mean_focal_length()),
                        "source": "sequence intrinsics" if fixed else
                        f"COLMAP default {FOCAL_PRIOR_FACTOR} max(W, H) (not a prior: the focal is self-calibrated)"},
        "keypoints_per_image": _count_summary(n_keypoints),
        "extraction_options": plain(extraction.todict()),
        "reader_options": plain(reader.todict()),
    })
    if given:
        details["given"] = {"frames": len(given), "keypoints_per_image": _count_summary(given_keypoints)}
    if lighter is not None:
        light_keypoints = [keypoints_of[n] for n in groups[1][0] if n in keypoints_of]
        details["lighter"] = {
            "frames": len(groups[1][0]), "max_image_size": lighter.max_image_size,
            "max_num_features": lighter.max_num_features, "first_octave": lighter.first_octave,
            "keypoints_per_image": _count_summary(light_keypoints)}
    return database, details


def _count_summary(counts: list[int]) -> dict[str, float | int]:
    return {"mean": float(np.mean(counts)) if counts else 0.0, "min": int(min(counts, default=0)),
            "max": int(max(counts, default=0))}


def colmap_sift_bytes(descriptors: np.ndarray) -> np.ndarray:
    """OpenCV SIFT descriptors (N, 128; L2-normalised times 512) as COLMAP stores its own: L1-root normalised
    (RootSIFT), times 512, rounded and clipped to uint8."""
    d = np.asarray(descriptors, dtype=np.float32).reshape(-1, 128)
    d = np.sqrt(d / np.maximum(d.sum(axis=1, keepdims=True), 1e-12))
    return np.minimum(np.round(512.0 * d), 255).astype(np.uint8)


def write_opencv_features(db: Any, image_id: int, points: np.ndarray, descriptors: np.ndarray,
                          keep: np.ndarray | None = None) -> int:
    """Write OpenCV SIFT features of one image into an open COLMAP database: ``points`` (N, 2) in the image's
    pixels with OpenCV's pixel centres (the first pixel's centre is 0; COLMAP's is 0.5), ``descriptors`` as
    OpenCV gives them; points on pixels where ``keep`` (H, W) is False are dropped, as COLMAP drops masked
    keypoints.  Returns the keypoints written."""
    import pycolmap

    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    descriptors = np.asarray(descriptors).reshape(-1, 128)
    if len(points) != len(descriptors):
        raise ValueError(f"{len(points)} points but {len(descriptors)} descriptors")
    if keep is not None:
        h, w = keep.shape
        col = np.clip(np.floor(points[:, 0] + 0.5).astype(int), 0, w - 1)
        row = np.clip(np.floor(points[:, 1] + 0.5).astype(int), 0, h - 1)
        inside = keep[row, col]
        points, descriptors = points[inside], descriptors[inside]
    db.write_keypoints(image_id, (points + 0.5).astype(np.float32))
    db.write_descriptors(image_id, pycolmap.FeatureDescriptors(type=pycolmap.FeatureExtractorType.SIFT,
                                                               data=colmap_sift_bytes(descriptors)))
    return len(points)


def match(database: Path, names: list[str], image_ids: list[int], cfg: SfmConfig, seed: int, progress: Progress,
          log: ColmapLog, workdir: Path, *, compute_relative_pose: bool = False,
          extra_pairs: Iterable[tuple[int, int]] = (),
          base_pairs: Iterable[tuple[int, int]] | None = None,
          verifier: "Callable[[Path, list[tuple[int, int]]], tuple[dict[str, Any], list[tuple[int, int]]]] | None"
          = None) -> dict[str, Any]:
    """Sequential + loop-candidate matching with geometric verification; returns the matching details.

    ``extra_pairs`` (indices into ``names``, e.g. a SLAM's accepted loops) are matched as well; pairs
    already sequential or retrieved are not matched twice.  ``base_pairs`` (``i < j``) replace the
    sequential window (counted as ``sequential``), e.g. pairs chosen from known poses.  ``verifier(database,
    pairs)`` (database image-id pairs), when given, verifies the matched pairs first (e.g. by known poses),
    writing the two-view geometries of those it verifies; it returns its record (``verification_options``,
    with the RANSAC options added) and the pairs it could not verify, which COLMAP's RANSAC then tries."""
    import pycolmap

    n = len(names)
    sequential = (set(base_pairs) if base_pairs is not None
                  else sequential_pairs(n, cfg.overlap, cfg.quadratic_overlap))
    loop: list[tuple[int, int, float]] = []
    retrieval: dict[str, Any] = {"enabled": cfg.loop_candidates > 0}
    if cfg.loop_candidates > 0 and n > cfg.overlap + 1:
        loop, info = loop_candidate_pairs(database, image_ids, cfg, seed, exclude_within=cfg.overlap)
        retrieval.update(info)
    loop_pairs = sorted({(i, j) for i, j, _ in loop} - sequential)
    extra = sorted({(min(i, j), max(i, j)) for i, j in extra_pairs if i != j} - sequential - set(loop_pairs))
    pairs = sorted(sequential) + loop_pairs + extra
    matching = matching_options(cfg)
    verification = pycolmap.TwoViewGeometryOptions()
    verification.max_H_inlier_ratio = cfg.max_H_inlier_ratio
    verification.min_num_inliers = cfg.min_num_inliers
    verification.compute_relative_pose = compute_relative_pose
    verification.ransac.random_seed = _seed(seed)
    verification.ransac.num_threads = 1
    matching.skip_geometric_verification = verifier is not None
    progress("match", 0, len(pairs))
    pairs_file = workdir / "pairs.txt"
    for start in range(0, len(pairs), cfg.match_chunk):
        chunk = pairs[start:start + cfg.match_chunk]
        with log.capture("match"):
            match_listed_pairs(database, names, chunk, pairs_file, matching, verification)
        progress("match", start + len(chunk), len(pairs))
    by_verifier = None
    if verifier is not None:
        by_verifier, left = verifier(database, [(image_ids[i], image_ids[j]) for i, j in pairs])
        name_of = dict(zip(image_ids, names))
        if left:
            pairs_file.write_text("".join(f"{name_of[a]} {name_of[b]}\n" for a, b in left))
            with log.capture("verify"):
                pycolmap.verify_matches(database, pairs_file, verification)
        by_verifier["ransac_options"] = plain(verification.todict())
    verified, configurations = verified_pairs(database, image_ids, cfg.min_num_inliers)
    loop_verified = [p for p in loop_pairs if p in verified]
    extra_verified = [p for p in extra if p in verified]
    return {
        "pairs": {"sequential": len(sequential), "loop_candidates": len(loop_pairs), "total": len(pairs),
                  "verified": len(verified), "loop_verified": len(loop_verified), "extra": len(extra),
                  "extra_verified": len(extra_verified)},
        "two_view_configurations": configurations,
        "loop_verified_pairs": [[int(i), int(j)] for i, j in loop_verified[:200]],
        "retrieval": retrieval,
        "matching_options": plain(matching.todict()),
        "verification_options": plain(verification.todict()) if by_verifier is None else by_verifier,
    }


def match_listed_pairs(database: Path, names: list[str], pairs: Iterable[tuple[int, int]], pairs_file: Path,
                       matching: Any, verification: Any) -> None:
    """Match (and verify) exactly ``pairs`` (indices into ``names``), listed in ``pairs_file`` for COLMAP."""
    import pycolmap

    pairs_file.write_text("".join(f"{names[i]} {names[j]}\n" for i, j in pairs))
    pairing = pycolmap.ImportedPairingOptions()
    pairing.match_list_path = str(pairs_file)
    pycolmap.match_image_pairs(database, matching_options=matching, pairing_options=pairing,
                               verification_options=verification, device=pycolmap.Device.cpu)


def verified_pairs(database: Path, image_ids: list[int],
                   min_inliers: int) -> tuple[set[tuple[int, int]], dict[str, int]]:
    """Frame-index pairs whose verified geometry has at least ``min_inliers`` inlier matches, and how many
    pairs COLMAP labelled with each two-view configuration (CALIBRATED, PLANAR, PANORAMIC, DEGENERATE ...)."""
    import pycolmap

    index_of = {image_id: k for k, image_id in enumerate(image_ids)}
    out: set[tuple[int, int]] = set()
    configurations: dict[str, int] = {}
    with pycolmap.Database.open(database) as db:
        pair_ids, geometries = db.read_two_view_geometries()
        for pair_id, geometry in zip(pair_ids, geometries):
            try:
                label = pycolmap.TwoViewGeometryConfiguration(int(geometry.config)).name
            except (TypeError, ValueError):
                label = getattr(geometry.config, "name", str(geometry.config))
            configurations[label] = configurations.get(label, 0) + 1
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            if len(geometry.inlier_matches) >= min_inliers and a in index_of and b in index_of:
                i, j = sorted((index_of[a], index_of[b]))
                out.add((i, j))
    return out, configurations


def prepare(sequence: Sequence, workdir: Path, cfg: SfmConfig, seed: int, progress: Progress, timer: Stopwatch,
            log: ColmapLog, *, compute_relative_pose: bool = False) -> Prepared:
    """Extraction and matching, timed as the ``extract`` and ``match`` stages."""
    import pycolmap

    pycolmap.set_random_seed(_seed(seed))
    with timer.stage("extract"):
        database, details = extract(sequence, workdir, cfg, seed, progress, log)
    names = [image_name(sequence, i) for i in range(len(sequence))]
    with pycolmap.Database.open(database) as db:
        id_of = {im.name: im.image_id for im in db.read_all_images()}
    missing = [n for n in names if n not in id_of]
    if missing:
        raise ReconstructionFailed(f"COLMAP could not read {len(missing)} image(s), first {missing[0]}",
                                   details=details, stages=timer.stages)
    image_ids = [int(id_of[n]) for n in names]
    if details["keypoints_per_image"]["max"] == 0:
        raise ReconstructionFailed("no SIFT features in any frame (textureless images?): nothing to match",
                                   details=details, stages=timer.stages)
    with timer.stage("match"):
        details.update(match(database, names, image_ids, cfg, seed, progress, log, workdir,
                             compute_relative_pose=compute_relative_pose))
    return Prepared(database=database, image_root=(sequence.root / "images").resolve(), names=names,
                    image_ids=image_ids, fixed_intrinsics=bool(details["fixed_intrinsics"]), details=details)


def prepared_from_database(sequence: Sequence, database: Path, details: dict[str, Any]) -> Prepared:
    """A :class:`Prepared` for an existing database of ``sequence`` (e.g. a kept work folder), so another
    mapper can run on exactly the same features and matches; ``details`` are the run's extraction details."""
    import pycolmap

    names = [image_name(sequence, i) for i in range(len(sequence))]
    with pycolmap.Database.open(database) as db:
        id_of = {im.name: im.image_id for im in db.read_all_images()}
    return Prepared(database=Path(database), image_root=(sequence.root / "images").resolve(), names=names,
                    image_ids=[int(id_of[n]) for n in names], fixed_intrinsics=bool(details["fixed_intrinsics"]),
                    details=dict(details))


def common_details(cfg: SfmConfig, seed: int) -> dict[str, Any]:
    """Version and determinism facts every baseline run records."""
    deterministic = cfg.threads == 1
    return {
        "pycolmap_version": pycolmap_version(),
        "seed": seed,
        "colmap_seed": _seed(seed),
        "threads": cfg.threads,
        "deterministic": deterministic,
        "determinism_note": ("threads=1: single-threaded with seeded PRNGs, repeatable" if deterministic else
                             "multi-threaded COLMAP matching and mapping are not deterministic between identical "
                             "runs; use threads=1 for a repeatable run"),
        "device": "cpu",
    }


def models_summary(reconstructions: list) -> list[dict[str, Any]]:
    """Registered images, points and camera of each model, largest first."""
    out = []
    for rec in sorted(reconstructions, key=lambda r: r.num_reg_images(), reverse=True):
        cams = [{"model": c.model.name, "params": [float(v) for v in c.params]} for c in rec.cameras.values()]
        out.append({"n_images": int(rec.num_reg_images()), "n_points": int(rec.num_points3D()), "cameras": cams})
    return out


class SfmReconstructor(Reconstructor):
    """What the pycolmap mappers share: extraction and matching (``prepare``), then ``map_prepared``."""

    @abstractmethod
    def mapper_details(self) -> dict[str, Any]:
        """Facts about the mapper recorded first in the run's details."""

    @abstractmethod
    def map_prepared(self, prepared: Prepared, workdir: Path, seed: int, progress: Progress, timer: Stopwatch,
                     log: ColmapLog, details: dict[str, Any]) -> ReconstructionOutput:
        """The ``map`` stage on an extracted and matched database."""

    def reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        cfg: SfmConfig = self.config  # type: ignore[assignment]
        timer = Stopwatch()
        log = ColmapLog(workdir / "colmap.log")
        details: dict[str, Any] = {**self.mapper_details(), **common_details(cfg, seed)}
        try:
            prepared = prepare(sequence, workdir, cfg, seed, progress, timer, log)
        except ReconstructionFailed as exc:
            exc.details = {**details, **exc.details}
            raise
        details.update(prepared.details)
        return self.map_prepared(prepared, workdir, seed, progress, timer, log, details)
