"""The ``colmap`` (incremental) and ``glomap`` (global) baselines through pycolmap."""

from __future__ import annotations

import json
from pathlib import Path

import cv2  # noqa: F401  - before pycolmap: the other order crashes cv2's PNG writer
import numpy as np
import pytest

from reconstructors.colmap.common import (SfmConfig, camera_params, extract, matching_options, prepared_from_database,
                                          reads_mask_folder)
from reconstructors.colmap.log import ColmapLog, log_reason_lines
from reconstructors.colmap.pairs import screen_matches, screened_pairs, sequential_pairs
from reconstructors.colmap.incremental import FAST_PROFILE, ColmapConfig, incremental_options
from reconstructors.colmap import incremental as incremental_module
from wildbench.app import registry
from wildbench.app.execute import execute
from wildbench.core.colmap_model import model_poses
from wildbench.core.errors import ConfigError
from wildbench.core.geometry import camera_centers
from wildbench.core.run import RunFolder
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter
from wildbench.core.timing import Stopwatch

METHODS = ("colmap", "glomap")


class Recorder:
    """A progress callback that remembers every call."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, int, int | None]] = []

    def __call__(self, stage: str, done: int, total: int | None = None, **info: object) -> None:
        self.calls.append((stage, done, total))

    def last(self, stage: str) -> tuple[int, int | None]:
        done = [(d, t) for s, d, t in self.calls if s == stage]
        assert done, f"no progress for stage {stage!r}"
        return done[-1]


def _umeyama_sim3(x: np.ndarray, y: np.ndarray):
    """``s, R, t`` mapping ``x`` onto ``y`` (metrics.align when it exists, else the same formula here)."""
    try:
        from metrics.align import umeyama
    except ImportError:
        umeyama = None
    if umeyama is not None:
        sim = umeyama(x, y, with_scale=True)
        return sim.s, sim.R, sim.t
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, d, vt = np.linalg.svd(yc.T @ xc / len(x))
    S = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        S[2, 2] = -1
    R = u @ S @ vt
    s = float(np.trace(np.diag(d) @ S) / ((xc ** 2).sum() / len(x)))
    return s, R, my - s * R @ mx


def ate_pct_of_path(rec, sequence: Sequence) -> tuple[int, float]:
    """Registered frames and Sim(3)-aligned ATE RMSE of ``rec`` in percent of the ground-truth path length."""
    gt = sequence.groundtruth()
    poses = model_poses(rec, sequence)
    C_gt_all = camera_centers(gt.R, gt.t)
    C_gt = C_gt_all[poses.frame_indices]
    s, R, t = _umeyama_sim3(poses.centers, C_gt)
    err = np.linalg.norm(s * poses.centers @ R.T + t - C_gt, axis=1)
    path = np.linalg.norm(np.diff(C_gt_all, axis=0), axis=1).sum()
    return len(poses), 100.0 * float(np.sqrt(np.mean(err ** 2))) / path


def _write_sequence(root, images: list[np.ndarray], intrinsics: Intrinsics | None) -> Sequence:
    h, w = images[0].shape[:2]
    with SequenceWriter(root, name=root.name, source="test", fps=10.0, width=w, height=h,
                        intrinsics=intrinsics) as writer:
        for i, image in enumerate(images):
            writer.add_frame(timestamp=i / 10.0, image=image)
    return Sequence.load(root)


def _check_run_folder(run_dir, result, sequence: Sequence) -> None:
    """What every finished baseline run folder must hold."""
    folder = RunFolder(run_dir)
    data = json.loads((run_dir / "result.json").read_text())
    assert data["status"] == result.status
    details = data["details"]
    assert details["pycolmap_version"] == __import__("pycolmap").__version__
    assert isinstance(details["deterministic"], bool) and details["determinism_note"]
    for key in ("extraction_options", "reader_options"):
        assert key in details
    stage_names = [s["name"] for s in data["stages"]]
    assert stage_names[:1] == ["extract"]
    if result.status != "ok":
        assert result.error
        return
    assert stage_names == ["extract", "match", "map"]
    assert all(s["wall_s"] > 0 and s["cpu_s"] >= 0 for s in data["stages"])
    assert data["peak_rss_mb"] > 0
    for key in ("matching_options", "verification_options", "mapper_options", "pairs", "models"):
        assert key in details
    assert details["verification_options"]["max_H_inlier_ratio"] == pytest.approx(0.95)
    recs = folder.reconstructions()
    sizes = [r.num_reg_images() for r in recs]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] > 0
    assert [m.n_images for m in result.models] == sizes
    assert [m["n_images"] for m in details["models"]] == sizes
    names = {f.image.split("/", 1)[1] for f in sequence.frames}
    for rec in recs:
        assert {im.name for im in rec.images.values() if im.has_pose} <= names
    trajectory = folder.trajectory()
    assert len(trajectory) == sizes[0]
    largest = model_poses(recs[0], sequence)
    np.testing.assert_allclose(trajectory.timestamps, sequence.timestamps[largest.frame_indices])


# -- cheap unit tests --------------------------------------------------------------------------------

def test_registered_with_documented_options():
    assert {"colmap", "glomap"} <= set(registry.available())
    rec = registry.build("colmap", {"profile": "fast", "max_image_size": "1024", "threads": "1",
                                    "camera_model": "PINHOLE", "known_intrinsics": "false"})
    assert rec.config.profile == "fast" and rec.config.threads == 1 and rec.config.max_image_size == 1024
    assert registry.build("glomap", {"camera_model": "OPENCV"}).config.camera_model == "OPENCV"
    for method in METHODS:
        helps = registry.get(method).Config.field_help()
        assert all(text for _, text in helps.values()), f"{method}: undocumented option"
        for key in ("max_image_size", "threads", "camera_model", "known_intrinsics", "overlap", "loop_candidates",
                    "max_H_inlier_ratio"):
            assert key in helps
    for bad in ({"profile": "fastest"}, {"threads": "0"}, {"camera_model": "FISHEYE"}, {"max_H_inlier_ratio": "2"},
                {"overlap": "0"}):
        with pytest.raises(ConfigError):
            registry.build("colmap", bad)
    with pytest.raises(ConfigError):
        registry.build("glomap", {"profile": "fast"})  # the profile is the incremental mapper's


def test_fast_profile_changes_real_options_and_documents_each():
    default, none = incremental_options(ColmapConfig(), 0, fixed_intrinsics=False)
    fast, changes = incremental_options(ColmapConfig(profile="fast"), 0, fixed_intrinsics=False)
    assert none == {}
    assert set(changes) == set(FAST_PROFILE)
    doc = incremental_module.__doc__
    for key, (value, why) in FAST_PROFILE.items():
        assert getattr(fast, key) == pytest.approx(value)
        assert getattr(default, key) != pytest.approx(value), f"{key}: the fast value is COLMAP's default"
        assert changes[key]["default"] == pytest.approx(getattr(default, key))
        assert f"``{key}``" in doc and why
    assert fast.ba_global_frames_ratio > default.ba_global_frames_ratio  # larger BA intervals
    assert fast.ba_local_max_refinements < default.ba_local_max_refinements  # relaxed local BA


def test_threads_and_seed_reach_the_mapper_and_intrinsics_can_be_fixed():
    opts, _ = incremental_options(ColmapConfig(threads=1), 7, fixed_intrinsics=True)
    assert opts.num_threads == 1 and opts.mapper.num_threads == 1
    assert opts.random_seed == 7 and opts.mapper.random_seed == 7
    assert not opts.ba_refine_focal_length and not opts.mapper.abs_pose_refine_focal_length
    free, _ = incremental_options(ColmapConfig(), -1, fixed_intrinsics=False)
    assert free.ba_refine_focal_length and free.random_seed >= 0  # negative seeds mean 'random' to COLMAP


def test_matching_threads_follow_threads_unless_given():
    """The baselines match on ``threads``; the refinement on one thread (repeatable matches)."""
    from reconstructors.refine.config import RefineConfig

    assert matching_options(SfmConfig(threads=2)).num_threads == 2
    assert matching_options(SfmConfig(threads=2, match_threads=1)).num_threads == 1
    assert matching_options(RefineConfig().sfm_config("SIMPLE_RADIAL")).num_threads == 1
    assert matching_options(RefineConfig(match_threads=-1).sfm_config("SIMPLE_RADIAL")).num_threads == -1
    with pytest.raises(ValueError, match="match_threads"):
        SfmConfig(match_threads=-2)
    with pytest.raises(ValueError, match="match_threads"):
        RefineConfig(match_threads=0)


def test_camera_params_conversion():
    pinhole = Intrinsics.pinhole(fx=400.0, fy=410.0, cx=160.0, cy=120.0, width=320, height=240)
    assert camera_params(pinhole, "PINHOLE")[0] == [400.0, 410.0, 160.0, 120.0]
    params, notes = camera_params(pinhole, "SIMPLE_RADIAL")
    assert params == [405.0, 160.0, 120.0, 0.0] and notes  # the differing fx/fy is noted
    opencv = Intrinsics(model="OPENCV", width=320, height=240, params=(400, 400, 160, 120, 0.1, 0.01, 0.001, 0.0))
    params, notes = camera_params(opencv, "RADIAL")
    assert params == [400.0, 160.0, 120.0, 0.1, 0.01] and any("p1" in n for n in notes)
    assert camera_params(opencv, "OPENCV")[0][4:] == [0.1, 0.01, 0.001, 0.0]


def test_sequential_pairs_reach_overlap_frames_both_ways():
    pairs = sequential_pairs(50, 20)
    for i in (0, 25, 49):
        neighbours = {j for a, b in pairs for j in (a, b) if i in (a, b) and j != i}
        assert neighbours == {j for j in range(50) if 0 < abs(j - i) <= 20}
    assert len(pairs) == sum(min(20, 49 - i) for i in range(50))
    quadratic = sequential_pairs(50, 20, quadratic=True)
    assert pairs < quadratic and (0, 32) in quadratic


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def test_the_screen_counts_shared_features_and_not_unrelated_ones():
    rng = np.random.default_rng(0)
    scene = _unit(rng.random((120, 128)))
    seen_twice = _unit(scene[:80] + 0.01 * rng.standard_normal((80, 128)))  # 80 of the features, a little noise
    other_scene = _unit(rng.random((100, 128)))
    counts = screen_matches([scene, seen_twice, other_scene, scene[:60]])
    assert counts.shape == (4, 4) and np.all(np.diag(counts) == 0) and np.array_equal(counts, counts.T)
    assert counts[0, 1] >= 75 and counts[0, 3] == 60 and counts[1, 3] >= 55
    assert counts[0, 2] <= 5 and counts[1, 2] <= 5 and counts[2, 3] <= 5
    assert screen_matches([scene]).shape == (1, 1) and screen_matches([scene, scene[:0]])[0, 1] == 0


def test_screened_pairs_keep_the_chain_and_each_frames_best_partners():
    counts = np.zeros((5, 5))
    for i, j, c in [(0, 4, 50), (0, 2, 30), (0, 3, 5), (1, 3, 40), (2, 4, 9)]:
        counts[i, j] = counts[j, i] = c
    chain = {(0, 1), (1, 2), (2, 3), (3, 4)}
    assert screened_pairs(counts, min_matches=8, partners=1) == chain | {(0, 4), (1, 3), (0, 2)}  # 2's best is 0
    assert screened_pairs(counts, min_matches=8, partners=2) == chain | {(0, 4), (1, 3), (0, 2), (2, 4)}
    assert (0, 3) not in screened_pairs(counts, min_matches=8, partners=4)


def test_log_reason_lines():
    text = "\n".join([
        "I20261213 06:36:19.129039 1 incremental_pipeline.cc:472] => No good initial image pair found.",
        "I20261213 06:36:19.129085 1 incremental_pipeline.cc:800] Discarding reconstruction due to no initial pair",
        "I20261213 06:36:19.129157 1 incremental_pipeline.cc:429] => Relaxing the initialization constraints.",
        "I20261213 06:36:20.401968 1 incremental_pipeline.cc:472] => No good initial image pair found.",
        "E20261213 06:36:22.848466 1 sfm.cc:310] Failed to create any sparse model",
        "not a glog line: failed",
    ])
    assert log_reason_lines(text) == ["Discarding reconstruction due to no initial pair",
                                      "No good initial image pair found.", "Failed to create any sparse model"]


def test_extraction_masks_size_cap_and_known_intrinsics(tiny_copy, tmp_path):
    import pycolmap

    seq = Sequence.load(tiny_copy)
    (tiny_copy / "masks").mkdir()
    keep = np.zeros((seq.height, seq.width), np.uint8)
    keep[:, seq.width // 2:] = 255
    for frame in seq.frames:
        cv2.imwrite(str(tiny_copy / "masks" / f"{frame.stem}.png"), keep)
    cfg = SfmConfig(max_image_size=100, camera_model="SIMPLE_RADIAL", threads=1, use_masks=True)
    work = tmp_path / "work"
    work.mkdir()
    progress = Recorder()
    database, details = extract(seq, work, cfg, 0, progress, ColmapLog(work / "log.txt"))
    assert progress.last("extract") == (len(seq), len(seq))
    assert details["masks"] is True and details["fixed_intrinsics"] is True
    assert details["extraction_options"]["max_image_size"] == 100
    f = seq.intrinsics.focal
    assert details["initial_camera"]["params"] == pytest.approx([f, seq.width / 2, seq.height / 2, 0.0])
    assert details["initial_camera"]["width"] == seq.width  # keypoints come back in full-size pixels
    with pycolmap.Database.open(database) as db:
        xy = np.concatenate([np.asarray(db.read_keypoints(im.image_id))[:, :2] for im in db.read_all_images()])
    assert len(xy) > 50
    assert xy[:, 0].min() >= seq.width / 2 - 2  # nothing detected in the masked-out half
    assert xy[:, 0].max() > 0.8 * seq.width  # coordinates are full-size although extraction ran at 100 px

    free, free_details = extract(seq, tmp_path, SfmConfig(known_intrinsics=False, use_masks=False, threads=1),
                                 0, Recorder(), ColmapLog(tmp_path / "log2.txt"))
    assert free_details["fixed_intrinsics"] is False and free_details["masks"] is False
    assert free_details["focal_prior"]["has_prior_focal_length"] is False
    assert free_details["initial_camera"]["params"][0] == pytest.approx(1.2 * max(seq.width, seq.height))


def test_use_masks_auto_skips_rendered_ground_truth_masks_only(tiny_copy):
    """use_masks=auto (default): a rendered sequence's masks/ is ground truth (not used, as on a real video),
    the same folder in a recorded sequence is used; true and false force it."""
    (tiny_copy / "masks").mkdir()
    keep = np.full((8, 8), 255, np.uint8)
    for frame in Sequence.load(tiny_copy).frames:
        cv2.imwrite(str(tiny_copy / "masks" / f"{frame.stem}.png"), keep)
    rendered = Sequence.load(tiny_copy)
    assert not reads_mask_folder("auto", rendered) and reads_mask_folder(True, rendered)
    meta = json.loads((tiny_copy / "sequence.json").read_text())
    meta.get("extra", {}).pop("generator", None)
    (tiny_copy / "sequence.json").write_text(json.dumps(meta))
    recorded = Sequence.load(tiny_copy)
    assert reads_mask_folder("auto", recorded) and not reads_mask_folder(False, recorded)
    assert SfmConfig().use_masks == "auto" and SfmConfig.from_overrides({"use_masks": "false"}).use_masks is False


# -- failures ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_static_camera_fails_with_the_mappers_reason(method, tiny_sequence_dir, tmp_path):
    tiny = Sequence.load(tiny_sequence_dir)
    rng = np.random.default_rng(0)
    image = tiny.read_image(5).astype(np.float32)
    frames = [np.clip(image + rng.normal(0, 1.0, image.shape), 0, 255).astype(np.uint8) for _ in range(6)]
    seq = _write_sequence(tmp_path / "static", frames, tiny.intrinsics)
    result = execute(registry.build(method, {"threads": "1"}), seq, tmp_path / "run")
    assert result.status == "failed"
    assert "produced no model" in result.error
    assert "Failed" in result.error or "failed" in result.error  # COLMAP's own words are carried over
    _check_run_folder(tmp_path / "run", result, seq)
    details = json.loads((tmp_path / "run" / "result.json").read_text())["details"]
    assert details["pairs"]["verified"] > 0 and details["colmap_log_tail"]
    assert not (tmp_path / "run" / "models").exists()


def test_textureless_frames_fail_with_a_reason(tmp_path):
    frames = [np.full((90, 160, 3), 128, np.uint8) for _ in range(6)]
    seq = _write_sequence(tmp_path / "flat", frames, None)
    for method in METHODS:
        result = execute(registry.build(method, {"threads": "1"}), seq, tmp_path / method)
        assert result.status == "failed" and "no SIFT features" in result.error
        _check_run_folder(tmp_path / method, result, seq)


# -- determinism -------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_single_thread_runs_are_repeatable(method, tmp_path):
    from wildbench.data.tiny import make_tiny_sequence

    seq = make_tiny_sequence(tmp_path / "seq", frames=16, width=192, height=144)
    runs = []
    for k in range(2):
        result = execute(registry.build(method, {"threads": "1"}), seq, tmp_path / f"run{k}", seed=3)
        assert result.status == "ok", result.error
        assert result.details["deterministic"] is True and result.details["colmap_seed"] == 3
        runs.append(RunFolder(tmp_path / f"run{k}"))
    a, b = (r.trajectory() for r in runs)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.R, b.R)
    assert [m.n_points for m in runs[0].result.models] == [m.n_points for m in runs[1].result.models]


# -- synthetic world ---------------------------------------------------------------------------------

@pytest.mark.slow
def test_forward_preset_one_model_accurate(synth_sequence, tmp_path):
    """Both mappers: >= 95 % of the frames in one model, Sim(3) ATE < 1 % of the path length, with the rendered
    masks (``use_masks=true``: this checks the wrappers, not the baselines' real-video condition, which the CI
    gate records with ``use_masks=auto``).

    ``colmap`` runs end to end; ``glomap`` maps the same database (the same features and matches, as
    the baselines share them) to save a second extraction and matching; its full run is covered by
    the rotation test.
    """
    import shutil

    seq = Sequence.load(synth_sequence("forward", frames=100, size=(512, 288)))
    progress = Recorder()
    result = execute(registry.build("colmap", {"use_masks": "true"}), seq, tmp_path / "run", progress=progress,
                     keep_work=True)
    workdir = Path(result.details["workdir"])
    try:
        assert result.status == "ok", result.error
        _check_run_folder(tmp_path / "run", result, seq)
        rec = RunFolder(tmp_path / "run").reconstructions()[0]
        n_registered, ate_pct = ate_pct_of_path(rec, seq)
        assert n_registered >= 0.95 * len(seq), "colmap"
        assert ate_pct < 1.0, f"colmap: ATE {ate_pct:.2f} % of the path"
        assert progress.last("extract") == (len(seq), len(seq))
        done, total = progress.last("match")
        assert done == total == result.details["pairs"]["total"]
        assert progress.last("map") == (n_registered, len(seq))
        assert result.details["pairs"]["loop_candidates"] > 0  # retrieval ran and added non-sequential pairs
        camera = rec.cameras[next(iter(rec.cameras))]
        assert list(camera.params) == pytest.approx(result.details["initial_camera"]["params"])  # kept fixed

        prepared = prepared_from_database(seq, workdir / "database.db", result.details)
        glomap = registry.build("glomap", {"use_masks": "true"})
        (tmp_path / "glomap").mkdir()
        glomap_progress = Recorder()
        out = glomap.map_prepared(prepared, tmp_path / "glomap", 0, glomap_progress, Stopwatch(),
                                  ColmapLog(tmp_path / "glomap" / "log.txt"), dict(result.details))
        largest = max(out.reconstructions, key=lambda r: r.num_reg_images())
        n_registered, ate_pct = ate_pct_of_path(largest, seq)
        assert n_registered >= 0.95 * len(seq), "glomap"
        assert ate_pct < 1.0, f"glomap: ATE {ate_pct:.2f} % of the path"
        assert glomap_progress.last("map") == (n_registered, len(seq))
        assert [s.name for s in out.stages] == ["map"]
        assert out.details["focal_prior"]["mapper_warning"] is None  # the sequence's focal is a prior
        camera = largest.cameras[next(iter(largest.cameras))]
        assert list(camera.params) == pytest.approx(result.details["initial_camera"]["params"])
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_rotation_preset_outputs_are_well_formed(method, synth_sequence, tmp_path):
    seq = Sequence.load(synth_sequence("rotation", frames=40, size=(320, 180)))
    result = execute(registry.build(method, {"known_intrinsics": "false"}), seq, tmp_path / "run")
    assert result.status in ("ok", "failed")
    _check_run_folder(tmp_path / "run", result, seq)
    assert result.details["focal_prior"]["has_prior_focal_length"] is False
    if method == "glomap" and result.status == "ok":
        assert "prior focal" in result.details["focal_prior"]["mapper_warning"]  # GLOMAP's own warning, kept
    try:
        from metrics.evaluate import evaluate_run
    except ImportError:
        return
    m = evaluate_run(tmp_path / "run", seq)
    assert m.status == result.status
    assert m.n_models == len([x for x in result.models if x.n_images > 0])
    assert m.n_registered == (result.models[0].n_images if result.models else 0)
