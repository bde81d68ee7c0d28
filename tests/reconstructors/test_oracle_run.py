"""``wildbench run oracle`` writes a valid run folder that pycolmap reads back with the expected poses."""

import json

import numpy as np
import pycolmap
import pytest

from reconstructors.oracle import OracleConfig, OracleReconstructor
from tests.conftest import run_cli
from wildbench.app.execute import execute
from wildbench.core.colmap_model import model_poses
from wildbench.core.run import RunFolder
from wildbench.core.sequence import Sequence


def test_cli_run_oracle_roundtrip(tiny_sequence_dir, tmp_path):
    out = tmp_path / "run"
    proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out), "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["status"] == "ok" and result["method"] == "oracle" and result["reference"] is True
    assert result["seed"] == 3 and result["versions"]["pycolmap"] == pycolmap.__version__
    assert result["machine"]["cores"] >= 1 and result["stages"]
    rec = pycolmap.Reconstruction(str(out / "models" / "0"))
    seq = Sequence.load(tiny_sequence_dir)
    poses = model_poses(rec, seq)
    gt = seq.groundtruth()
    assert poses.frame_indices.tolist() == list(range(len(seq)))
    np.testing.assert_allclose(poses.R, gt.R, atol=1e-9)
    np.testing.assert_allclose(poses.t, gt.t, atol=1e-9)
    camera = rec.cameras[1]
    np.testing.assert_allclose(camera.params, seq.intrinsics.params)
    traj = RunFolder(out).trajectory()
    np.testing.assert_allclose(traj.t, gt.t, atol=1e-9)
    np.testing.assert_allclose(traj.timestamps, seq.timestamps)


def _run(seq_dir, tmp_path, seed=0, **cfg):
    seq = Sequence.load(seq_dir)
    result = execute(OracleReconstructor(OracleConfig(**cfg)), seq, tmp_path / "run", seed=seed)
    return seq, result, RunFolder(tmp_path / "run")


def test_oracle_split_and_drop(tiny_sequence_dir, tmp_path):
    seq, result, folder = _run(tiny_sequence_dir, tmp_path, split=3, drop=0.25)
    assert result.status == "ok" and len(result.models) == 3
    recs = folder.reconstructions()
    counts = [r.num_reg_images() for r in recs]
    assert counts == sorted(counts, reverse=True)
    assert sum(counts) == 24 - 6
    dropped = set(result.details["injected"]["dropped_frames"])
    seen = {int(i) for r in recs for i in model_poses(r, seq).frame_indices}
    assert seen.isdisjoint(dropped) and len(seen | dropped) == 24


def test_oracle_jumps_are_recorded_and_deterministic(tiny_sequence_dir, tmp_path):
    _, first, folder = _run(tiny_sequence_dir, tmp_path, seed=7, jumps=1, pose_noise=0.1)
    traj1 = folder.trajectory()
    _, second, folder2 = _run(tiny_sequence_dir, tmp_path / "again", seed=7, jumps=1, pose_noise=0.1)
    np.testing.assert_array_equal(traj1.t, folder2.trajectory().t)
    k = first.details["injected"]["jump_frames"][0]
    steps = np.linalg.norm(np.diff(traj1.centers, axis=0), axis=1)
    assert int(np.argmax(steps)) == k
    assert steps[k] > 10 * np.median(steps)


def test_oracle_without_groundtruth_fails_cleanly(tiny_copy, tmp_path):
    (tiny_copy / "groundtruth.txt").unlink()
    meta = json.loads((tiny_copy / "sequence.json").read_text())
    meta["ground_truth"]["poses"] = False
    (tiny_copy / "sequence.json").write_text(json.dumps(meta))
    proc = run_cli("run", "oracle", str(tiny_copy), "--out", str(tmp_path / "run"))
    assert proc.returncode == 1
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["status"] == "failed" and "ground-truth" in result["error"]


def test_run_folder_is_atomic(tiny_sequence_dir, tmp_path, monkeypatch):
    """A crash while writing models leaves no run folder (and keeps an older complete one)."""
    seq = Sequence.load(tiny_sequence_dir)
    out = tmp_path / "run"
    execute(OracleReconstructor(), seq, out)
    before = (out / "result.json").read_text()

    def boom(self, path):
        raise OSError("disk full")

    monkeypatch.setattr(pycolmap.Reconstruction, "write", boom)
    with pytest.raises(OSError):
        execute(OracleReconstructor(OracleConfig(split=2)), seq, out)
    assert (out / "result.json").read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
