"""A broken sequence gives one clear error line naming the file, exit code 2, and writes nothing."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import run_cli
from wildbench.core.errors import InputError
from wildbench.core.sequence import Sequence


def _break_missing_image(seq: Path) -> Path:
    target = seq / "images" / "000003.png"
    target.unlink()
    return target


def _break_unreadable_image(seq: Path) -> Path:
    target = seq / "images" / "000005.png"
    target.write_bytes(b"this is not a png")
    return target


def _break_truncated_image(seq: Path) -> Path:
    target = seq / "images" / "000006.png"
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 3])
    return target


def _break_empty_frames(seq: Path) -> Path:
    meta = json.loads((seq / "sequence.json").read_text())
    meta["frames"] = []
    (seq / "sequence.json").write_text(json.dumps(meta))
    return seq / "sequence.json"


def _break_groundtruth(seq: Path) -> Path:
    target = seq / "groundtruth.txt"
    lines = target.read_text().splitlines()
    lines[4] = "0.4 1.0 2.0"
    target.write_text("\n".join(lines) + "\n")
    return target


def _break_size(seq: Path) -> Path:
    import cv2

    target = seq / "images" / "000002.png"
    cv2.imwrite(str(target), np.zeros((50, 70, 3), np.uint8))
    return target


def _break_json(seq: Path) -> Path:
    (seq / "sequence.json").write_text("{ not json")
    return seq / "sequence.json"


BREAKERS = [_break_missing_image, _break_unreadable_image, _break_truncated_image, _break_empty_frames,
            _break_groundtruth, _break_size, _break_json]


@pytest.mark.parametrize("breaker", BREAKERS, ids=lambda f: f.__name__[7:])
def test_loader_names_the_file(tiny_copy, breaker):
    bad = breaker(tiny_copy)
    with pytest.raises(InputError) as info:
        Sequence.load(tiny_copy, check="decode")
    assert str(bad) in str(info.value)


@pytest.mark.parametrize("breaker", BREAKERS, ids=lambda f: f.__name__[7:])
def test_run_cli_exit_2_and_writes_nothing(tiny_copy, tmp_path, breaker):
    bad = breaker(tiny_copy)
    out = tmp_path / "run"
    proc = run_cli("run", "oracle", str(tiny_copy), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert bad.name in lines[0]
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".run")]


def test_missing_sequence_folder(tmp_path):
    proc = run_cli("run", "oracle", str(tmp_path / "nope"), "--out", str(tmp_path / "run"))
    assert proc.returncode == 2
    assert "nope" in proc.stderr


def test_unknown_method_and_key(tiny_sequence_dir, tmp_path):
    proc = run_cli("run", "no-such-method", str(tiny_sequence_dir), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "unknown method" in proc.stderr and "oracle" in proc.stderr
    proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(tmp_path / "r"), "--set", "nosuch=1")
    assert proc.returncode == 2 and "nosuch" in proc.stderr
    proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(tmp_path / "r"), "--set", "jumps=abc")
    assert proc.returncode == 2 and "jumps" in proc.stderr
    assert not (tmp_path / "r").exists()


def test_sequence_accessors(tiny_sequence_dir):
    seq = Sequence.load(tiny_sequence_dir, check="decode")
    assert len(seq) == 24 and seq.width == 160 and seq.height == 120
    image = seq.read_image(0)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    depth = seq.read_depth(0)
    assert depth.dtype == np.float32 and np.isfinite(depth).all() and (depth > 0).all()
    gt = seq.groundtruth()
    assert len(gt) == 24 and gt.frame_indices.tolist() == list(range(24))
    assert seq.content_hash() == Sequence.load(tiny_sequence_dir).content_hash()


def test_depth_reprojects_between_frames(tiny_sequence_dir):
    """Ground truth of the tiny room is consistent: depth of frame 0 lands on frame 3's depth."""
    seq = Sequence.load(tiny_sequence_dir)
    gt = seq.groundtruth()
    K = seq.intrinsics.K()
    d0, d3 = seq.read_depth(0), seq.read_depth(3)
    v, u = np.mgrid[0:seq.height, 0:seq.width] + 0.5
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    X0 = rays * d0[..., None]
    Xw = (X0 - gt.t[0]) @ gt.R[0]  # R^T (x - t)
    X3 = Xw @ gt.R[3].T + gt.t[3]
    uv = X3[..., :2] / X3[..., 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    inside = (uv[..., 0] > 1) & (uv[..., 0] < seq.width - 2) & (uv[..., 1] > 1) & (uv[..., 1] < seq.height - 2)
    ui, vi = uv[..., 0][inside].astype(int), uv[..., 1][inside].astype(int)
    rel = np.abs(d3[vi, ui] - X3[..., 2][inside]) / X3[..., 2][inside]
    assert np.median(rel) < 0.01
