"""``wildbench export nerfstudio``: transforms.json round-trips to the run's world-to-camera poses."""

from __future__ import annotations

import json

import numpy as np

from reconstructors.oracle import OracleConfig, OracleReconstructor
from tests.conftest import run_cli
from wildbench.app.execute import execute
from wildbench.core.colmap_model import model_poses
from wildbench.core.geometry import w2c_to_opengl_c2w
from wildbench.core.run import RunFolder
from wildbench.core.sequence import Sequence
from wildbench.data.export.nerfstudio import export_nerfstudio, read_transforms


def test_transforms_round_trip_to_world_to_camera(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    execute(OracleReconstructor(OracleConfig(transform=True, drop=0.25, focal_error=0.1)), seq, tmp_path / "run",
            seed=4)
    truth = model_poses(RunFolder(tmp_path / "run").reconstructions()[0], seq)
    [folder] = export_nerfstudio(tmp_path / "run", tmp_path / "ns")
    data = json.loads((folder / "transforms.json").read_text())
    assert data["camera_model"] == "OPENCV" and (data["w"], data["h"]) == (seq.width, seq.height)
    assert data["fl_x"] == truth.intrinsics[0].params[0] and data["cx"] == truth.intrinsics[0].params[2]
    paths = [f["file_path"] for f in data["frames"]]
    assert paths == sorted(paths) and all((folder / p).is_file() for p in paths)  # nerfstudio sorts by name
    index, R, t, cams = read_transforms(folder)
    assert index.tolist() == list(range(len(seq)))
    registered = np.array([f["registered"] for f in data["frames"]])
    assert np.flatnonzero(registered).tolist() == truth.frame_indices.tolist()
    np.testing.assert_allclose(R[truth.frame_indices], truth.R, atol=1e-9)
    np.testing.assert_allclose(t[truth.frame_indices], truth.t, atol=1e-9)
    np.testing.assert_allclose(R[~registered], np.tile(np.eye(3), ((~registered).sum(), 1, 1)), atol=1e-12)
    np.testing.assert_allclose(t[~registered], 0.0, atol=1e-12)
    # OpenGL axes: the camera looks down its -z, so -z of transform_matrix is OpenCV's viewing direction.
    T = np.array(data["frames"][int(truth.frame_indices[0])]["transform_matrix"])
    np.testing.assert_allclose(-T[:3, 2], truth.R[0][2], atol=1e-9)
    np.testing.assert_allclose(T, w2c_to_opengl_c2w(truth.R[:1], truth.t[:1])[0], atol=1e-12)
    assert cams[0].params == truth.intrinsics[0].params


def test_cli_segments_and_skip(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    execute(OracleReconstructor(OracleConfig(drop=0.25)), seq, tmp_path / "run", seed=1)
    proc = run_cli("export", "nerfstudio", str(tmp_path / "run"), "--out", str(tmp_path / "ns"),
                   "--segment-frames", "10", "--unregistered", "skip", "--symlink")
    assert proc.returncode == 0, proc.stderr
    assert "ns-train nerfacto" in proc.stdout and "--eval-interval 8" in proc.stdout
    folders = sorted(p.name for p in (tmp_path / "ns").iterdir())
    assert folders == ["segment_000", "segment_001"]  # 24 frames: 0-10 and 10-24 (a short tail joins)
    seen = []
    for name in folders:
        index, R, t, _ = read_transforms(tmp_path / "ns" / name)
        seen += index.tolist()
        assert (tmp_path / "ns" / name / "images").is_dir()
    dropped = RunFolder(tmp_path / "run").result.details["injected"]["dropped_frames"]
    assert sorted(seen + dropped) == list(range(24))
    bad = run_cli("export", "nerfstudio", str(tmp_path / "nothing"), "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "error:" in bad.stderr
