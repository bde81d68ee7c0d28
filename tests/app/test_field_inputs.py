"""Inputs as the field writes them: trajectory files with repeated timestamps, known intrinsics, portrait
videos, image folders without a frame rate, nerfstudio ``transforms.json``."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from wildbench.app.cli import main

# --- ate / rpe on files with repeated timestamps, as evo reads and associates them -------------------------------


def _tum_lines(stamps: np.ndarray, C: np.ndarray, q: np.ndarray) -> str:
    return "".join(" ".join(repr(float(v)) for v in (t, *c, *x)) + "\n" for t, c, x in zip(stamps, C, q))


def _repeated_pair(tmp_path: Path, fmt: str, out_of_order: bool = False) -> tuple[Path, Path, int, int]:
    """A reference and an estimate whose timestamps repeat (both files), and go back (``out_of_order``)."""
    rng = np.random.default_rng(3)
    n = 80
    t = 100.0 + np.arange(n) / 10.0
    C = np.cumsum(rng.normal(0, 0.2, size=(n, 3)), axis=0)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, size=(n, 3)), axis=0)).as_quat()
    ref_t = t.copy()
    ref_t[[10, 11, 40]] = ref_t[[9, 10, 39]]  # 11 repeats 10 repeats 9; 40 repeats 39: 3 poses
    ref_t[11] = ref_t[9]
    est_keep = np.sort(rng.choice(n, size=60, replace=False))
    est_t = t[est_keep] + rng.uniform(-0.004, 0.004, size=60)
    est_t[[20, 21]] = est_t[19]  # 2 repeated
    n_est_bad = 2
    if out_of_order:
        est_t[[30, 31]] = est_t[[31, 30]]  # one pose goes back in time
        n_est_bad += 1
    Q = Rotation.random(random_state=1)
    est_C = 2.5 * Q.apply(C[est_keep] + rng.normal(0, 0.03, size=(60, 3))) + 4.0
    est_q = (Q * Rotation.from_quat(q[est_keep])).as_quat()
    if fmt == "tum":
        ref, est = tmp_path / "ref.txt", tmp_path / "est.txt"
        ref.write_text("# t tx ty tz qx qy qz qw\n" + _tum_lines(ref_t, C, q))
        est.write_text(_tum_lines(est_t, est_C, est_q))
    else:
        ref, est = tmp_path / "ref.csv", tmp_path / "est.csv"
        for path, ts, cs, qs in ((ref, ref_t, C, q), (est, est_t, est_C, est_q)):
            ns = np.round(ts * 1e9).astype(np.int64)
            path.write_text("#timestamp [ns],x,y,z,qw,qx,qy,qz\n" + "".join(
                f"{int(a)}," + ",".join(repr(float(v)) for v in (*c, x[3], x[0], x[1], x[2])) + "\n"
                for a, c, x in zip(ns, cs, qs)))
    return ref, est, 3, n_est_bad


def _evo_pair(ref: Path, est: Path, fmt: str):
    from evo.core import sync
    from evo.tools import file_interface

    read = file_interface.read_tum_trajectory_file if fmt == "tum" else file_interface.read_euroc_csv_trajectory
    return sync.associate_trajectories(read(str(ref)), read(str(est)), max_diff=0.01)


@pytest.mark.parametrize("fmt, out_of_order", [("tum", False), ("tum", True), ("euroc", False)])
def test_ate_rpe_with_repeated_timestamps_equal_evo(tmp_path, fmt, out_of_order):
    from evo import main_ape, main_rpe
    from evo.core import metrics as evo_metrics

    ref, est, n_ref_bad, n_est_bad = _repeated_pair(tmp_path, fmt, out_of_order)
    evo_ref, evo_est = _evo_pair(ref, est, fmt)
    runner = CliRunner()
    for align, flags in (("none", []), ("sim3", ["--align", "sim3"])):
        out = runner.invoke(main, ["ate", str(ref), str(est), "--format", fmt, *flags, "--json"])
        assert out.exit_code == 0, out.output
        ours = json.loads(out.stdout)
        res = main_ape.ape(copy.deepcopy(evo_ref), copy.deepcopy(evo_est),
                           evo_metrics.PoseRelation.translation_part, align=align != "none",
                           correct_scale=align == "sim3")
        assert ours["n_matched"] == evo_ref.num_poses
        for key in ("rmse", "mean", "median", "max", "min", "sse"):
            assert abs(ours[key] - res.stats[key]) <= 1e-6, key
        warnings = [line for line in out.stderr.splitlines() if line.startswith("warning:")]
        assert len(warnings) == 2, out.stderr
        assert f"{ref}: {n_ref_bad} of " in warnings[0] and f"{est}: {n_est_bad} of " in warnings[1]
        out = runner.invoke(main, ["rpe", str(ref), str(est), "--format", fmt, *flags, "--delta", "3", "--json"])
        assert out.exit_code == 0, out.output
        ours = json.loads(out.stdout)
        for relation, prefix in ((evo_metrics.PoseRelation.translation_part, "trans_"),
                                 (evo_metrics.PoseRelation.rotation_angle_deg, "rot_deg_")):
            res = main_rpe.rpe(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), relation, delta=3,
                               delta_unit=evo_metrics.Unit.frames, align=align != "none",
                               correct_scale=align == "sim3")
            assert abs(ours[prefix + "rmse"] - res.stats["rmse"]) <= 1e-6, prefix


def test_association_of_repeated_and_unsorted_stamps_equals_evo():
    from evo.core import sync

    from metrics.io import associate

    rng = np.random.default_rng(7)
    for trial in range(30):
        a = np.round(np.sort(rng.uniform(0, 5, size=int(rng.integers(3, 40)))), 2)
        b = np.round(np.sort(rng.uniform(0, 5, size=int(rng.integers(3, 60)))), 2)  # repeats after rounding
        if trial % 2:
            swap = rng.integers(0, len(b) - 1)
            b[[swap, swap + 1]] = b[[swap + 1, swap]]
        for ref, est in ((a, b), (b, a)):
            short_is_ref = len(est) > len(ref)
            s, long = (ref, est) if short_is_ref else (est, ref)
            i_s, i_l = sync.matching_time_indices(s, long, max_diff=0.03)
            i_ref, i_est = associate(ref, est, 0.03)
            exp_ref, exp_est = (i_s, i_l) if short_is_ref else (i_l, i_s)
            assert i_ref.tolist() == list(exp_ref) and i_est.tolist() == list(exp_est)


def test_sequence_groundtruth_still_refuses_repeated_timestamps(tmp_path):
    from metrics.io import read_trajectory
    from wildbench.core.errors import InputError

    path = tmp_path / "gt.txt"
    path.write_text("0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"line 2: timestamps are not strictly increasing "
                                         r"\(t=0.0 after t=0.0 on line 1\)"):
        read_trajectory(path, "tum")
    assert len(read_trajectory(path, "tum", strict=False)) == 2


# --- datasets ingest: known intrinsics, portrait default size, image folders without --fps ------------------------


def _ingest(*args: str):
    return CliRunner().invoke(main, ["datasets", "ingest", *args])


def _one_error(result) -> str:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.output, result.output
    return lines[0]


def _block_images(folder: Path, n: int, size: tuple[int, int], block: tuple[int, int, int, int]) -> None:
    """``n`` grey images with a white block ``(x0, y0, x1, y1)`` (pixels x0..x1-1, y0..y1-1)."""
    import cv2

    folder.mkdir(parents=True)
    for i in range(n):
        image = np.full((size[1], size[0], 3), 20, np.uint8)
        image[block[1]:block[3], block[0]:block[2]] = 255
        cv2.imwrite(str(folder / f"{i:03d}.png"), image)


def test_ingest_intrinsics_are_scaled_to_the_output_and_make_the_sequence_calibrated(tmp_path):
    from wildbench.core.sequence import Sequence

    # 64x48 source, camera (50, 52, 40, 30): a white block centred on the principal point (pixels 36..43, 26..33)
    _block_images(tmp_path / "imgs", 3, (64, 48), (36, 26, 44, 34))
    result = _ingest(str(tmp_path / "imgs"), "--fps", "10", "--size", "32x16", "--intrinsics", "50,52,40,30",
                     "--out", str(tmp_path / "seq"))
    assert result.exit_code == 0, result.output
    seq = Sequence.load(tmp_path / "seq")
    # crop to 64x32 (rows 8..39), then halve: fx 25, fy 26, cx 20, cy (30 - 8) / 2 = 11
    assert seq.intrinsics is not None and seq.intrinsics.model == "PINHOLE"
    np.testing.assert_allclose(seq.intrinsics.params, (25.0, 26.0, 20.0, 11.0))
    assert (seq.intrinsics.width, seq.intrinsics.height) == (32, 16)
    info = json.loads((tmp_path / "seq" / "sequence.json").read_text())
    assert info["ground_truth"]["intrinsics"] is True and "--intrinsics" in info["extra"]["intrinsics_source"]
    # the block's centroid in the output (COLMAP pixel convention: a pixel's centre is at +0.5) is (cx, cy)
    grey = seq.read_image(0, gray=True).astype(float)
    weight = np.clip(grey - 20, 0, None)
    ys, xs = np.mgrid[:grey.shape[0], :grey.shape[1]] + 0.5
    centre = (float((weight * xs).sum() / weight.sum()), float((weight * ys).sum() / weight.sum()))
    np.testing.assert_allclose(centre, (20.0, 11.0), atol=1e-6)
    # a single focal: principal point at the source's centre
    result = _ingest(str(tmp_path / "imgs"), "--fps", "10", "--size", "32x24", "--intrinsics", "60",
                     "--out", str(tmp_path / "f"))
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose(Sequence.load(tmp_path / "f").intrinsics.params, (30.0, 30.0, 16.0, 12.0))


def test_ingest_with_intrinsics_is_not_self_calibrated(tmp_path):
    """Reconstructors take the ingested camera as known: calib=auto resolves to the sequence's camera."""
    from reconstructors.calib.init import resolve_intrinsics
    from wildbench.core.sequence import Sequence

    _block_images(tmp_path / "imgs", 2, (64, 48), (30, 20, 34, 24))
    assert _ingest(str(tmp_path / "imgs"), "--fps", "5", "--intrinsics", "70,70,32,24", "--size", "64x48",
                   "--out", str(tmp_path / "seq")).exit_code == 0
    seq = Sequence.load(tmp_path / "seq")
    assert seq.intrinsics is not None  # what calib=auto (wildslam) and known_intrinsics (colmap) look at
    result = resolve_intrinsics(seq, tmp_path / "calib", mode="sequence")
    assert result.path == "sequence" and result.intrinsics.params == (70.0, 70.0, 32.0, 24.0)


@pytest.mark.parametrize("value, message", [
    ("abc", "expected numbers"), ("50,50", "got 2 values"), ("0", "focal length f = 0 must be positive"),
    ("-5,5,3,3", "fx = -5 must be positive"), ("50,nan,32,24", "must be finite"), ("50,,32,24", "expected numbers"),
    ("50,50,100,24", "cx = 100 is outside the 64x48 source"), ("50,50,32,-1", "cy = -1 is outside"),
])
def test_ingest_bad_intrinsics_exit_2_with_one_line(tmp_path, value, message):
    _block_images(tmp_path / "imgs", 2, (64, 48), (30, 20, 34, 24))
    line = _one_error(_ingest(str(tmp_path / "imgs"), "--fps", "5", "--intrinsics", value,
                              "--out", str(tmp_path / "seq")))
    assert "--intrinsics" in line and message in line, line
    assert not (tmp_path / "seq").exists() and not any(p.name.startswith(".seq") for p in tmp_path.iterdir())


def test_portrait_source_gets_a_portrait_default_size(tmp_path):
    from tests.helpers.video import make_video
    from wildbench.data.ingest.core import IngestConfig, ingest

    video = make_video(tmp_path / "tall.mp4", n=6, size=(48, 64))
    seq = ingest(video, tmp_path / "tall", IngestConfig(fps=30))
    assert (seq.width, seq.height) == (288, 512)
    wide = ingest(make_video(tmp_path / "wide.mp4", n=6, size=(64, 48)), tmp_path / "wide", IngestConfig(fps=30))
    assert (wide.width, wide.height) == (512, 288)
    _block_images(tmp_path / "imgs", 2, (30, 40), (10, 10, 12, 12))
    result = _ingest(str(tmp_path / "imgs"), "--fps", "5", "--out", str(tmp_path / "folder"))
    assert result.exit_code == 0 and "288x512" in result.stdout, result.output
    # an explicit --size is kept as given
    result = _ingest(str(tmp_path / "imgs"), "--fps", "5", "--size", "64x32", "--out", str(tmp_path / "given"))
    assert result.exit_code == 0 and "64x32" in result.stdout, result.output


def test_image_folder_without_fps_assumes_the_default_and_says_so(tmp_path):
    from wildbench.core.sequence import Sequence
    from wildbench.data.ingest.core import DEFAULT_FOLDER_FPS

    _block_images(tmp_path / "imgs", 4, (64, 48), (30, 20, 34, 24))
    result = _ingest(str(tmp_path / "imgs"), "--size", "64x48", "--out", str(tmp_path / "seq"))
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and f"assumed {DEFAULT_FOLDER_FPS:g} fps" in warnings[0]
    seq = Sequence.load(tmp_path / "seq")
    info = json.loads((tmp_path / "seq" / "sequence.json").read_text())
    assert info["fps"] == DEFAULT_FOLDER_FPS and "assumed" in info["extra"]["fps_source"]
    np.testing.assert_allclose(seq.timestamps, np.arange(4) / DEFAULT_FOLDER_FPS)
    # the same command again: already ingested, nothing redone
    again = _ingest(str(tmp_path / "imgs"), "--size", "64x48", "--out", str(tmp_path / "seq"))
    assert again.exit_code == 0 and "already ingested" in again.stderr, again.output


# --- datasets import nerfstudio: transforms.json (OpenGL camera-to-world) as reference poses ---------------------


def test_opengl_c2w_to_w2c_known_pose_and_round_trip():
    from wildbench.core.geometry import opengl_c2w_to_w2c, w2c_to_opengl_c2w

    # an OpenGL camera at (1, 2, 3) with the world's axes: it looks down world -z, its up is world +y
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    R, t = opengl_c2w_to_w2c(T)
    np.testing.assert_allclose(R[0], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(t[0], (-1.0, 2.0, 3.0), atol=1e-12)
    np.testing.assert_allclose(R[0] @ (1.0, 2.0, 2.0) + t[0], (0, 0, 1), atol=1e-12)  # ahead: OpenCV +z
    np.testing.assert_allclose(R[0] @ (1.0, 3.0, 3.0) + t[0], (0, -1, 0), atol=1e-12)  # up: OpenCV -y
    np.testing.assert_allclose(R[0] @ (2.0, 2.0, 3.0) + t[0], (1, 0, 0), atol=1e-12)  # right: OpenCV +x
    rng = np.random.default_rng(0)
    Rs = Rotation.random(20, random_state=2).as_matrix()
    ts = rng.normal(size=(20, 3))
    R2, t2 = opengl_c2w_to_w2c(w2c_to_opengl_c2w(Rs, ts))
    np.testing.assert_allclose(R2, Rs, atol=1e-12)
    np.testing.assert_allclose(t2, ts, atol=1e-12)


def _transforms_scene(root: Path, names: list[str], size=(64, 48)) -> np.ndarray:
    """Images ``names`` under ``root`` (each a different grey) and OpenGL camera-to-world matrices for them."""
    import cv2

    for k, name in enumerate(names):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / name), np.full((size[1], size[0], 3), 20 + 30 * k, np.uint8))
    rng = np.random.default_rng(4)
    T = np.tile(np.eye(4), (len(names), 1, 1))
    T[:, :3, :3] = Rotation.random(len(names), random_state=3).as_matrix()
    T[:, :3, 3] = rng.normal(size=(len(names), 3))
    return T


def test_import_nerfstudio_transforms_with_its_poses_and_camera(tmp_path):
    from wildbench.core.geometry import opengl_c2w_to_w2c
    from wildbench.core.sequence import Sequence

    names = ["images/frame_1.png", "images/frame_2.png", "images/frame_10.png", "images/frame_11.jpg"]
    T = _transforms_scene(tmp_path / "ns", names)
    listed = [2, 0, 3, 1]  # out of order in the file; file_path with and without an extension
    frames = [{"file_path": names[k] if k % 2 else names[k].rsplit(".", 1)[0], "transform_matrix": T[k].tolist()}
              for k in listed]
    (tmp_path / "ns" / "transforms.json").write_text(json.dumps(
        {"camera_model": "OPENCV", "fl_x": 60.0, "fl_y": 61.0, "cx": 31.0, "cy": 23.0, "w": 64, "h": 48,
         "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0, "frames": frames}))
    result = CliRunner().invoke(main, ["datasets", "import", "nerfstudio", str(tmp_path / "ns"),
                                       "--out", str(tmp_path / "seq")])
    assert result.exit_code == 0, result.output
    seq = Sequence.load(tmp_path / "seq")
    assert seq.info.extra["file_paths"][0] == "images/frame_1" and len(seq) == 4  # natural order
    assert [round(float(seq.read_image(i).mean())) for i in range(4)] == [20, 50, 80, 110]
    gt = seq.groundtruth()
    R, t = opengl_c2w_to_w2c(T)
    np.testing.assert_allclose(gt.R, R, atol=1e-9)
    np.testing.assert_allclose(gt.t, t, atol=1e-9)
    assert seq.intrinsics.model == "PINHOLE" and seq.intrinsics.params == (60.0, 61.0, 31.0, 23.0)


def test_import_nerf_synthetic_camera_angle_and_per_frame_intrinsics(tmp_path):
    from wildbench.data.ingest.readers import READERS

    names = ["train/r_0.png", "train/r_1.png", "train/r_2.png"]
    T = _transforms_scene(tmp_path / "lego", names, size=(40, 30))
    angle = 0.69
    frames = [{"file_path": f"./train/r_{k}", "rotation": 0.01, "transform_matrix": T[k].tolist()} for k in range(3)]
    (tmp_path / "lego" / "transforms_train.json").write_text(json.dumps({"camera_angle_x": angle, "frames": frames}))
    seq = READERS["nerfstudio"](tmp_path / "lego" / "transforms_train.json", tmp_path / "seq")
    f = 0.5 * 40 / np.tan(0.5 * angle)
    np.testing.assert_allclose(seq.intrinsics.params, (f, f, 20.0, 15.0))
    # per-frame intrinsics that differ: no shared camera; k1 makes it OPENCV
    frames[1].update({"fl_x": 30.0, "fl_y": 30.0, "k1": 0.1})
    (tmp_path / "lego" / "mixed.json").write_text(json.dumps({"camera_angle_x": angle, "frames": frames}))
    mixed = READERS["nerfstudio"](tmp_path / "lego" / "mixed.json", tmp_path / "mixed")
    assert mixed.intrinsics is None and "differ" in mixed.info.extra["intrinsics_note"]
    frames = [dict(fr, fl_x=30.0, fl_y=30.0, k1=0.1) for fr in frames]
    (tmp_path / "lego" / "k1.json").write_text(json.dumps({"w": 80, "h": 60, "frames": frames}))
    k1 = READERS["nerfstudio"](tmp_path / "lego" / "k1.json", tmp_path / "k1")  # camera for 80x60: halved
    assert k1.intrinsics.model == "OPENCV"
    np.testing.assert_allclose(k1.intrinsics.params, (15.0, 15.0, 20.0, 15.0, 0.1, 0, 0, 0))


NS_BAD = [
    ("missing", None, "missing transforms.json"),
    ("not json", "{frames: ", "cannot parse transforms.json"),
    ("no frames", {"fl_x": 50}, "frames: expected a non-empty list"),
    ("no matrix", {"fl_x": 50, "frames": [{"file_path": "a.png"}]}, "frames[0]: expected an object"),
    ("3x3 matrix", {"fl_x": 50, "frames": [{"file_path": "a.png", "transform_matrix": np.eye(3).tolist()}]},
     "frames[0].transform_matrix: expected a 4x4"),
    ("scaled", {"fl_x": 50, "frames": [{"file_path": "a.png", "transform_matrix": (2 * np.eye(4)).tolist()}]},
     "frames[0].transform_matrix: the 3x3 part is not a rotation"),
    ("text in matrix", {"fl_x": 50, "frames": [{"file_path": "a.png", "transform_matrix": [["x"] * 4] * 4}]},
     "frames[0].transform_matrix: expected a 4x4 matrix of numbers"),
    ("no image", {"fl_x": 50, "frames": [{"file_path": "nope", "transform_matrix": np.eye(4).tolist()}]},
     "frames[0].file_path: no image 'nope'"),
    ("no focal", {"frames": [{"file_path": "a", "transform_matrix": np.eye(4).tolist()}]}, "no focal length"),
    ("zero focal", {"fl_x": 0, "frames": [{"file_path": "a", "transform_matrix": np.eye(4).tolist()}]},
     "fl_x: focal length 0 must be positive"),
    ("text focal", {"fl_x": "big", "frames": [{"file_path": "a", "transform_matrix": np.eye(4).tolist()}]},
     "fl_x: expected a finite number"),
    ("fisheye", {"fl_x": 50, "camera_model": "OPENCV_FISHEYE",
                 "frames": [{"file_path": "a", "transform_matrix": np.eye(4).tolist()}]}, "is not supported"),
    ("wrong aspect", {"fl_x": 50, "w": 64, "h": 64,
                      "frames": [{"file_path": "a", "transform_matrix": np.eye(4).tolist()}]},
     "w/h: the camera is for 64x64 images, the images are 64x48"),
]


@pytest.mark.parametrize("label, content, message", NS_BAD, ids=[b[0] for b in NS_BAD])
def test_import_nerfstudio_bad_files_exit_2_with_one_line(tmp_path, label, content, message):
    import cv2

    root = tmp_path / "ns"
    root.mkdir()
    cv2.imwrite(str(root / "a.png"), np.zeros((48, 64, 3), np.uint8))
    if content is not None:
        (root / "transforms.json").write_text(content if isinstance(content, str) else json.dumps(content))
    result = CliRunner().invoke(main, ["datasets", "import", "nerfstudio", str(root), "--out", str(tmp_path / "seq")])
    line = _one_error(result)
    assert "transforms.json" in line and message in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ns"]


@pytest.mark.parametrize("fps", ["-1", "0", "nan", "inf"])
def test_import_bad_fps_exits_2_with_one_line(tmp_path, fps):
    root = tmp_path / "ns"  # the value is refused before the dataset is read
    root.mkdir()
    result = CliRunner().invoke(main, ["datasets", "import", "nerfstudio", str(root), "--out", str(tmp_path / "seq"),
                                       "--fps", fps])
    assert result.exit_code == 2, result.output
    assert "--fps must be a positive number" in _one_error(result)
    assert not (tmp_path / "seq").exists()
