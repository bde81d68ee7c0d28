"""Dataset readers on small fixtures written in each format, and on the real 7-Scenes slice."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import run_cli
from wildbench.core.errors import InputError
from wildbench.core.geometry import camera_centers, invert
from wildbench.core.sequence import Sequence
from wildbench.core.trajectory import read_tum
from wildbench.data.ingest.readers import READERS, ReaderConfig

W, H = 64, 48


def Rz(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("z", np.atleast_1d(angle)[:, None]).as_matrix()


def c2w_of(seq: Sequence) -> tuple[np.ndarray, np.ndarray]:
    gt = seq.groundtruth()
    R_c2w, C = invert(gt.R, gt.t)
    return R_c2w, C


def gray(value: int, size=(W, H)) -> np.ndarray:
    return np.full((size[1], size[0]), value % 256, np.uint8)


# -- TUM RGB-D --------------------------------------------------------------------
def make_tum(root: Path, n: int = 8) -> dict:
    """Colour at ~30 Hz, mocap at 100 Hz (linear motion, constant yaw rate), depth at +5 ms."""
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    t0, omega, v = 1305031100.0, 0.5, np.array([0.1, 0.2, 0.05])
    stamps = t0 + 0.2 + np.arange(n) / 30 + 0.003
    stamps[0] = t0 - 0.5  # before the ground truth starts: no pose
    rgb, depth = ["# color images", "# timestamp filename"], ["# depth"]
    for i, t in enumerate(stamps):
        cv2.imwrite(str(root / "rgb" / f"{t:.6f}.png"), np.dstack([gray(20 * i)] * 3))
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        d = np.full((H, W), int(1.5 * 5000), np.uint16)
        d[:4, :4] = 0
        cv2.imwrite(str(root / "depth" / f"{t + 0.005:.6f}.png"), d)
        depth.append(f"{t + 0.005:.6f} depth/{t + 0.005:.6f}.png")
    (root / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (root / "depth.txt").write_text("\n".join(depth) + "\n")
    gt_t = t0 + np.arange(0, 1.0, 0.01)
    q = Rotation.from_matrix(Rz(omega * (gt_t - t0))).as_quat()
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    lines += [" ".join(f"{x:.9f}" for x in (t, *(v * (t - t0)), *qi)) for t, qi in zip(gt_t, q)]
    (root / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    return {"stamps": stamps, "t0": t0, "omega": omega, "v": v}


def test_tum_interpolates_ground_truth_and_reads_depth(tmp_path):
    root = tmp_path / "rgbd_dataset_freiburg3_synthetic"
    truth = make_tum(root)
    seq = READERS["tum"](root, tmp_path / "seq")
    assert len(seq) == 8
    np.testing.assert_allclose(seq.timestamps, truth["stamps"])
    gt = seq.groundtruth()
    assert list(gt.frame_indices) == list(range(1, 8))  # frame 0 precedes the mocap
    R_c2w, C = c2w_of(seq)
    dt = truth["stamps"][1:] - truth["t0"]
    np.testing.assert_allclose(C, truth["v"] * dt[:, None], atol=1e-6)
    np.testing.assert_allclose(R_c2w, Rz(truth["omega"] * dt), atol=1e-6)
    assert seq.intrinsics.model == "PINHOLE"
    np.testing.assert_allclose(seq.intrinsics.params, np.array([535.4, 539.2, 320.1, 247.6]) * 0.1)
    copied = (seq.root / seq.frames[3].image).read_bytes()
    assert copied == (root / "rgb" / f"{truth['stamps'][3]:.6f}.png").read_bytes()
    depth = seq.read_depth(2)
    assert depth.dtype == np.float32 and np.isnan(depth[:4, :4]).all()
    np.testing.assert_allclose(depth[10:, 10:], 1.5)


def test_tum_freiburg1_is_undistorted(tmp_path):
    root = tmp_path / "rgbd_dataset_freiburg1_synthetic"
    make_tum(root, n=3)
    seq = READERS["tum"](root, tmp_path / "seq", ReaderConfig(depth=False))
    assert seq.intrinsics.model == "PINHOLE" and seq.info.extra["undistorted"] is True
    assert not seq.has("depth")
    with pytest.raises(InputError, match="k3"):
        READERS["tum"](root, tmp_path / "seq2", ReaderConfig(undistort=False))


def test_tum_missing_list_names_the_file(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"rgb.txt: missing file"):
        READERS["tum"](tmp_path / "empty", tmp_path / "seq")


# -- EuRoC ---------------------------------------------------------------------------
SENSOR_YAML = """# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)
T_BS:
  cols: 4
  rows: 4
  data: [{T}]
rate_hz: 20
resolution: [{W}, {H}]
camera_model: pinhole
intrinsics: [45.8, 45.7, 36.7, 25.1]
distortion_model: {model}
distortion_coefficients: [-0.28, 0.07, 0.0002, 0.00002]
"""


def make_euroc(root: Path, n: int = 6, model: str = "radial-tangential") -> dict:
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    T_BS = np.eye(4)
    T_BS[:3, :3] = Rotation.from_euler("xyz", [0.1, -0.2, 1.5]).as_matrix()
    T_BS[:3, 3] = [-0.02, 0.06, 0.01]
    (cam / "sensor.yaml").write_text(SENSOR_YAML.format(T=", ".join(f"{x:.12f}" for x in T_BS.ravel()), W=W, H=H,
                                                         model=model))
    t0 = 1403636579763555584
    ns = t0 + 10_000_000 + np.arange(n) * 50_000_000 + 1_234_567
    rows = ["#timestamp [ns],filename"] + [f"{t},{t}.png" for t in ns]
    for i, t in enumerate(ns):
        cv2.imwrite(str(cam / "data" / f"{t}.png"), gray(30 * i))
    (cam / "data.csv").write_text("\n".join(rows) + "\n")
    gt_dir = root / "mav0" / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True)
    gt_ns = t0 + np.arange(0, 400) * 5_000_000
    s = (gt_ns - t0) * 1e-9
    q_xyzw = Rotation.from_matrix(Rz(0.8 * s)).as_quat()
    header = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []," \
             " v_x, v_y, v_z, bw_x, bw_y, bw_z, ba_x, ba_y, ba_z"
    lines = [header] + [",".join([str(t), f"{0.5 * si:.9f}", "0.0", "1.0",
                                  *(f"{x:.12f}" for x in (q[3], q[0], q[1], q[2])), *["0.0"] * 9])
                        for t, si, q in zip(gt_ns, s, q_xyzw)]
    (gt_dir / "data.csv").write_text("\n".join(lines) + "\n")
    return {"ns": ns, "t0": t0, "T_BS": T_BS}


def test_euroc_cam0_pose_and_calibration(tmp_path):
    truth = make_euroc(tmp_path / "MH_01")
    seq = READERS["euroc"](tmp_path / "MH_01", tmp_path / "seq")
    assert len(seq) == 6 and len(seq.groundtruth()) == 6
    np.testing.assert_allclose(seq.timestamps, truth["ns"] * 1e-9)
    s = (truth["ns"] - truth["t0"]) * 1e-9
    R_wb = Rz(0.8 * s)
    R_c2w, C = c2w_of(seq)
    np.testing.assert_allclose(R_c2w, R_wb @ truth["T_BS"][:3, :3], atol=1e-6)
    body = np.column_stack([0.5 * s, np.zeros_like(s), np.ones_like(s)])
    np.testing.assert_allclose(C, body + R_wb @ truth["T_BS"][:3, 3], atol=1e-6)
    assert seq.intrinsics.model == "OPENCV"
    np.testing.assert_allclose(seq.intrinsics.params, [45.8, 45.7, 36.7, 25.1, -0.28, 0.07, 0.0002, 0.00002])
    assert seq.info.extra["calibration"]["distortion_model"] == "radial-tangential"
    undistorted = READERS["euroc"](tmp_path / "MH_01" / "mav0", tmp_path / "und", ReaderConfig(undistort=True,
                                                                                            max_frames=2))
    assert undistorted.intrinsics.model == "PINHOLE" and len(undistorted) == 2
    assert undistorted.read_image(1).shape == (H, W, 3)


def test_euroc_unsupported_distortion_names_the_file(tmp_path):
    make_euroc(tmp_path / "V1", n=2, model="equidistant")
    with pytest.raises(InputError, match=r"sensor.yaml: unsupported distortion equidistant"):
        READERS["euroc"](tmp_path / "V1", tmp_path / "seq")


# -- KITTI ---------------------------------------------------------------------------
def make_kitti(root: Path, n: int = 5) -> dict:
    seq_dir = root / "sequences" / "05"
    for cam in ("image_0", "image_2"):
        (seq_dir / cam).mkdir(parents=True)
        for i in range(n):
            cv2.imwrite(str(seq_dir / cam / f"{i:06d}.png"), gray(40 * i))
    f, cx, cy = 70.7, 30.1, 22.3
    P = {0: 0.0, 1: -f * 0.54, 2: f * 0.06, 3: -f * 0.47}
    lines = [f"P{k}: {f} 0 {cx} {tx} 0 {f} {cy} 0.0 0 0 1 0" for k, tx in P.items()]
    (seq_dir / "calib.txt").write_text("\n".join(lines + ["Tr: 1 0 0 0 0 1 0 0 0 0 1 0"]) + "\n")
    (seq_dir / "times.txt").write_text("".join(f"{0.1036 * i:.6e}\n" for i in range(n)))
    R = Rotation.from_euler("y", np.linspace(0, 0.4, n)[:, None]).as_matrix()
    C = np.column_stack([np.zeros(n), np.zeros(n), np.linspace(0, 4, n)])
    M = np.concatenate([R, C[:, :, None]], axis=2).reshape(n, 12)
    (root / "poses").mkdir()
    (root / "poses" / "05.txt").write_text("".join(" ".join(f"{x:.9e}" for x in row) + "\n" for row in M))
    return {"dir": seq_dir, "R": R, "C": C, "f": f, "cx": cx, "cy": cy}


def test_kitti_cam0_and_cam2(tmp_path):
    truth = make_kitti(tmp_path)
    seq = READERS["kitti"](truth["dir"], tmp_path / "cam0")
    R_c2w, C = c2w_of(seq)
    np.testing.assert_allclose(R_c2w, truth["R"], atol=1e-8)
    np.testing.assert_allclose(C, truth["C"], atol=1e-8)
    np.testing.assert_allclose(seq.timestamps, 0.1036 * np.arange(5), atol=1e-9)
    assert seq.intrinsics.params == (truth["f"], truth["f"], truth["cx"], truth["cy"])
    colour = READERS["kitti"](truth["dir"], tmp_path / "cam2", ReaderConfig(camera=2, stride=2))
    R2, C2 = c2w_of(colour)
    assert len(colour) == 3
    np.testing.assert_allclose(R2, truth["R"][::2], atol=1e-8)
    # camera 2 sits 6 cm to the left (-x) of camera 0
    np.testing.assert_allclose(C2, truth["C"][::2] + truth["R"][::2] @ np.array([-0.06, 0, 0]), atol=1e-8)


def test_kitti_pose_count_mismatch_names_the_file(tmp_path):
    truth = make_kitti(tmp_path)
    poses = tmp_path / "poses" / "05.txt"
    poses.write_text("".join(poses.read_text().splitlines(keepends=True)[:3]))
    with pytest.raises(InputError, match=r"05.txt: 3 poses for 5 images"):
        READERS["kitti"](truth["dir"], tmp_path / "seq")


# -- TartanAir --------------------------------------------------------------------------
def make_tartanair(root: Path, quats: list[tuple[float, float, float, float]]) -> Path:
    (root / "image_left").mkdir(parents=True)
    (root / "depth_left").mkdir()
    lines = []
    for i, q in enumerate(quats):
        cv2.imwrite(str(root / "image_left" / f"{i:06d}_left.png"), np.dstack([gray(50 * i)] * 3))
        np.save(root / "depth_left" / f"{i:06d}_left_depth.npy", np.full((H, W), 2.0 + i, np.float32))
        lines.append(" ".join(str(x) for x in (1.0 + i, 2.0, 3.0, *q)))
    (root / "pose_left.txt").write_text("\n".join(lines) + "\n")
    return root


def test_tartanair_ned_camera_axes(tmp_path):
    s = np.sqrt(0.5)
    root = make_tartanair(tmp_path / "P000", [(0, 0, 0, 1), (0, 0, s, s)])  # identity, then yaw +90 deg
    seq = READERS["tartanair"](root, tmp_path / "seq")
    R_c2w, C = c2w_of(seq)
    np.testing.assert_allclose(C, [[1, 2, 3], [2, 2, 3]], atol=1e-9)
    # identity NED body: optical axis (camera z) = world +x (forward), image x = +y (right), image y = +z (down)
    np.testing.assert_allclose(R_c2w[0], np.eye(3)[:, [1, 2, 0]], atol=1e-9)
    # yawed 90 deg about the down axis: now looking along world +y
    np.testing.assert_allclose(R_c2w[1][:, 2], [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(seq.read_depth(1), 3.0)
    assert seq.intrinsics.params == (32.0, 32.0, 32.0, 24.0)  # 320/320/320/240 scaled to 64x48
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.1])


def test_tartanair_bad_quaternion_names_the_file(tmp_path):
    root = make_tartanair(tmp_path / "P001", [(0, 0, 0, 1), (0, 0, 0, 2)])
    with pytest.raises(InputError, match=r"pose_left.txt: line 2: quaternion norm"):
        READERS["tartanair"](root, tmp_path / "seq")


# -- 7-Scenes ------------------------------------------------------------------------------
def make_7scenes(root: Path, n: int = 4) -> np.ndarray:
    """The original layout: colour, depth and pose files side by side; poses rounded like the real ones."""
    root.mkdir(parents=True)
    poses = []
    for i in range(n):
        cv2.imwrite(str(root / f"frame-{i:06d}.color.png"), np.dstack([gray(60 * i)] * 3))
        depth = np.full((H, W), 1500 + i, np.uint16)
        depth[0, :5] = 0
        depth[1, :5] = 65535
        cv2.imwrite(str(root / f"frame-{i:06d}.depth.png"), depth)
        M = np.eye(4)
        M[:3, :3] = Rotation.from_euler("xyz", [0.1 * i, 0.3, -0.2 * i]).as_matrix()
        M[:3, 3] = [0.1 * i, -0.2, 0.3 + 0.05 * i]
        np.savetxt(root / f"frame-{i:06d}.pose.txt", M, fmt="%.6f")
        poses.append(np.round(M, 6))
    return np.stack(poses)


def test_7scenes_depth_camera_poses_and_sensor_depth(tmp_path):
    poses = make_7scenes(tmp_path / "seq-01")
    seq = READERS["7scenes"](tmp_path / "seq-01", tmp_path / "seq")
    R_c2w, C = c2w_of(seq)
    np.testing.assert_allclose(C, poses[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(R_c2w, poses[:, :3, :3], atol=1e-5)
    np.testing.assert_allclose(R_c2w @ np.transpose(R_c2w, (0, 2, 1)), np.broadcast_to(np.eye(3), (4, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(seq.timestamps, np.arange(4) / 30)
    depth = seq.read_depth(3)
    assert depth.dtype == np.float32 and np.isnan(depth[:2, :5]).all()
    np.testing.assert_allclose(depth[2:], 1.503)
    info = json.loads((seq.root / "sequence.json").read_text())
    assert "depth camera" in info["extra"]["poses_of"] and info["intrinsics"] is None
    assert info["ground_truth"]["poses"] and info["ground_truth"]["depth"]


def test_7scenes_bad_pose_names_the_file(tmp_path):
    make_7scenes(tmp_path / "seq-02", n=2)
    (tmp_path / "seq-02" / "frame-000001.pose.txt").write_text("1 0 0\n0 1 0\n")
    with pytest.raises(InputError, match=r"frame-000001.pose.txt: expected a 4x4 matrix"):
        READERS["7scenes"](tmp_path / "seq-02", tmp_path / "seq")
    assert not (tmp_path / "seq").exists()


def test_cli_import(tmp_path):
    make_7scenes(tmp_path / "seq-03", n=3)
    result = run_cli("datasets", "import", "7scenes", str(tmp_path / "seq-03"), "--out", str(tmp_path / "s"))
    assert result.returncode == 0, result.stderr
    assert "3 frames" in result.stdout and "3 ground-truth poses, depth" in result.stdout
    result = run_cli("datasets", "import", "kitti", str(tmp_path / "nowhere"), "--out", str(tmp_path / "k"))
    assert result.returncode == 2 and result.stderr.startswith("error: ") and "image_0" in result.stderr


# -- COLMAP model -----------------------------------------------------------------------------
def test_colmap_model_as_reference_poses(tmp_path):
    from wildbench.core.colmap_model import build_reconstruction
    from wildbench.core.sequence import Intrinsics

    names = [f"img{i}.png" for i in (1, 2, 9, 10, 11)]  # natural order, not lexical
    (tmp_path / "proj" / "images").mkdir(parents=True)
    for i, name in enumerate(names):
        cv2.imwrite(str(tmp_path / "proj" / "images" / name), np.dstack([gray(40 * i)] * 3))
    rng = np.random.default_rng(0)
    R = Rotation.random(5, random_state=1).as_matrix()
    t = rng.normal(size=(5, 3))
    camera = Intrinsics(model="SIMPLE_RADIAL", width=W, height=H, params=(50.0, 32.0, 24.0, 0.01))
    model = tmp_path / "proj" / "sparse" / "0"
    model.mkdir(parents=True)
    order = [3, 0, 4, 1, 2]  # images stored out of order in the model
    build_reconstruction(camera, [names[i] for i in order], R[order], t[order]).write(str(model))
    seq = READERS["colmap"](model, tmp_path / "seq")
    assert seq.info.extra["image_names"] == names
    gt = seq.groundtruth()
    np.testing.assert_allclose(gt.R, R, atol=1e-9)
    np.testing.assert_allclose(gt.t, t, atol=1e-9)
    assert seq.intrinsics == camera
    with pytest.raises(InputError, match="images folder"):
        READERS["colmap"](model, tmp_path / "seq2", ReaderConfig(images=tmp_path / "missing"))


# -- the real 7-Scenes slice ---------------------------------------------------------------------
def test_real_7scenes_slice(shared_real, tmp_path):
    src = shared_real / "7scenes_redkitchen_0000_0299"
    seq = READERS["7scenes"](src, tmp_path / "redkitchen")
    assert len(seq) == 300 and (seq.width, seq.height) == (640, 480)
    seq = Sequence.load(seq.root, check="header")
    gt = seq.groundtruth()
    assert len(gt) == 300
    reference = read_tum(src / "groundtruth_tum.txt")
    np.testing.assert_allclose(gt.timestamps, reference.timestamps, atol=1e-6)
    np.testing.assert_allclose(gt.centers, reference.centers, atol=1e-8)
    np.testing.assert_allclose(gt.R, reference.R, atol=2e-4)
    assert abs(gt.path_length() - 2.1) < 0.05  # "2.1 m of path" (README)
    raw = cv2.imread(str(src / "depth" / "frame-000150.depth.png"), cv2.IMREAD_UNCHANGED)
    depth = seq.read_depth(150)
    invalid = (raw == 0) | (raw == 65535)
    assert invalid.any() and np.isnan(depth[invalid]).all()
    np.testing.assert_allclose(depth[~invalid], raw[~invalid] / 1000.0, rtol=1e-6)
    assert 0.3 < np.nanmedian(depth) < 5.0
    assert "depth camera" in seq.info.extra["poses_of"]
    assert seq.info.extra["depth_camera_intrinsics"]["fx"] == 585.0
    assert np.allclose(camera_centers(gt.R, gt.t), gt.centers)


def test_intrinsics_override_is_recorded(tmp_path):
    make_7scenes(tmp_path / "seq-04", n=2)
    seq = READERS["7scenes"](tmp_path / "seq-04", tmp_path / "seq", ReaderConfig(intrinsics=(52.5, 52.5, 32, 24)))
    assert seq.intrinsics.model == "PINHOLE" and seq.intrinsics.params == (52.5, 52.5, 32.0, 24.0)
    assert seq.info.extra["intrinsics_source"] == "user (--intrinsics)" and seq.info.ground_truth["intrinsics"]
    with pytest.raises(InputError, match="FX,FY,CX,CY"):
        ReaderConfig(intrinsics=(0.0, 1.0, 2.0, 3.0))


def depth_reprojection_error(seq: Sequence, K: np.ndarray, a: int, b: int, invert_poses: bool = False) -> float:
    """Median |z| disagreement when frame a's depth is moved into frame b with the ground-truth poses."""
    gt = seq.groundtruth()
    da, db = seq.read_depth(a), seq.read_depth(b)
    v, u = np.nonzero(np.isfinite(da))
    X = np.linalg.inv(K) @ np.vstack([u, v, np.ones_like(u)]) * da[v, u]
    (Ra, ta), (Rb, tb) = (gt.R[a], gt.t[a]), (gt.R[b], gt.t[b])
    if invert_poses:  # the other reading of the pose files
        (Ra, ta), (Rb, tb) = (Ra.T, -Ra.T @ ta), (Rb.T, -Rb.T @ tb)
    Xb = Rb @ (Ra.T @ (X - ta[:, None])) + tb[:, None]
    p = K @ Xb
    ub, vb = np.round(p[0] / p[2]).astype(int), np.round(p[1] / p[2]).astype(int)
    ok = (ub >= 0) & (ub < seq.width) & (vb >= 0) & (vb < seq.height) & (Xb[2] > 0)
    dz = db[vb[ok], ub[ok]] - Xb[2][ok]
    return float(np.median(np.abs(dz[np.isfinite(dz)])))


def test_real_7scenes_depth_and_poses_agree(shared_real, tmp_path):
    """Sensor depth moved between frames by the ground truth lands on the other frame's depth (mm-level),
    which it does not with the poses read the other way round."""
    seq = READERS["7scenes"](shared_real / "7scenes_redkitchen_0000_0299", tmp_path / "k",
                             ReaderConfig(stride=30))
    cam = seq.info.extra["depth_camera_intrinsics"]
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
    assert depth_reprojection_error(seq, K, 0, 1) < 0.02
    assert depth_reprojection_error(seq, K, 0, 1, invert_poses=True) > 0.05
    assert depth_reprojection_error(seq, K, 3, 5) < 0.04
