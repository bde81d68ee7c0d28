"""PSNR proxy: ranks pose quality like the paper's Nerfacto protocol (break, noise, random poses)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from metrics.psnr import (PROXY_LABEL, PsnrConfig, fill_unregistered, holdout_mask, psnr, psnr_for_run, read_psnr,
                          segment_bounds, ssim, write_psnr)
from reconstructors.oracle import OracleConfig, OracleReconstructor
from wildbench.app.execute import execute
from wildbench.core.colmap_model import build_reconstruction, image_name
from wildbench.core.geometry import look_at_w2c
from wildbench.core.run import RunResult, write_run
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter
from wildbench.data import tiny

#: Small enough for the test suite (a few seconds per fit on one core).
TEST_CONFIG = dict(width=64, grid_size=64, samples_per_ray=32, iterations=200, rays_per_batch=768, threads=1)


def make_revisit_sequence(out: Path, *, frames: int = 64, width: int = 64, height: int = 48,
                          seed: int = 0) -> Sequence:
    """The tiny room (:mod:`wildbench.data.tiny`) walked there and back, the return leg 0.3 m to the side.

    The second half revisits what the first half saw (as a loop does), so a
    break between the halves makes their observations disagree.  In the
    one-way tiny walk the halves see different parts of the room and a rigid
    break costs a radiance field little.
    """
    rng = np.random.default_rng(seed)
    textures = [tiny._texture(rng) for _ in tiny._PLANES]
    f = 0.9 * width
    intrinsics = Intrinsics.pinhole(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)
    u = np.linspace(0.0, 1.0, frames)
    s = 1.0 - np.abs(2.0 * u - 1.0)
    side = 0.3 * (u > 0.5)
    eye = np.stack([0.8 * np.sin(2.0 * s) + side, -2.0 + 4.0 * s, 1.5 + 0.1 * np.sin(6.0 * s)], axis=1)
    target = eye + np.stack([np.sin(0.6 * s - 0.3), np.ones_like(s), -0.1 * np.ones_like(s)], axis=1)
    R, t = look_at_w2c(eye, target, up=(0.0, 0.0, 1.0))
    K = intrinsics.K()
    with SequenceWriter(out, name="revisit", source=f"tests.test_psnr seed={seed}", fps=10.0, width=width,
                        height=height, intrinsics=intrinsics) as writer:
        for i in range(frames):
            rgb, _ = tiny._render(K, R[i:i + 1], t[i:i + 1], width, height, textures, texel_m=0.02)
            writer.add_frame(timestamp=i / 10.0, image=rgb, pose_w2c=(R[i], t[i]))
    return Sequence.load(out)


def random_pose_run(sequence: Sequence, run_dir: Path, seed: int = 0) -> Path:
    """A run folder with uniformly random orientations and positions inside the true trajectory's box."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    C = sequence.groundtruth().centers
    centers = rng.uniform(C.min(axis=0), C.max(axis=0), size=(len(sequence), 3))
    R_c2w = Rotation.random(len(sequence), random_state=seed).as_matrix()
    R = np.transpose(R_c2w, (0, 2, 1))
    t = -np.einsum("nij,nj->ni", R, centers)
    names = [image_name(sequence, i) for i in range(len(sequence))]
    rec = build_reconstruction(sequence.intrinsics, names, R, t)
    write_run(run_dir, RunResult(status="ok", method="random", config={}, seed=seed,
                                 sequence={"path": str(sequence.root)}), [rec])
    return run_dir


@pytest.fixture(scope="module")
def revisit(tmp_path_factory) -> Sequence:
    return make_revisit_sequence(tmp_path_factory.mktemp("psnr") / "revisit")


@pytest.fixture(scope="module")
def scores(revisit, tmp_path_factory) -> dict[str, float]:
    """PSNR proxy of ground truth, breaks, three noise levels and random poses (printed for the report)."""
    root = tmp_path_factory.mktemp("psnr_runs")
    runs = {"gt": {}, "gt_similarity": {"transform": True}, "break_translation": {"jumps": 1}, "break_rotation": {"rotation_jumps": 1,
                                                                           "rotation_jump_deg": 30.0},
            "noise_0.5": {"pose_noise": 0.5}, "noise_1": {"pose_noise": 1.0}, "noise_2": {"pose_noise": 2.0}}
    out = {}
    config = PsnrConfig(**TEST_CONFIG)
    for name, kw in runs.items():
        execute(OracleReconstructor(OracleConfig(**kw)), revisit, root / name, seed=1)
        result = psnr_for_run(root / name, revisit, config)
        out[name], out[f"{name}/ssim"] = result.psnr_avg, result.ssim_avg
    result = psnr_for_run(random_pose_run(revisit, root / "random"), revisit, config)
    out["random"], out["random/ssim"] = result.psnr_avg, result.ssim_avg
    print("PSNR proxy (dB):", {k: round(v, 2) for k, v in out.items()})
    return out


def test_break_and_random_rank_below_ground_truth(scores):
    assert scores["gt"] > scores["break_translation"] + 0.6
    assert scores["gt"] > scores["break_rotation"] + 1.2
    for name in ("break_translation", "break_rotation"):
        assert scores[name] > scores["random"] + 3.0
    assert scores["gt/ssim"] > scores["break_rotation/ssim"] > scores["random/ssim"]


def test_gauge_does_not_matter(scores):
    """A random similarity transform of the whole reconstruction leaves the proxy (nearly) unchanged."""
    assert abs(scores["gt"] - scores["gt_similarity"]) < 0.2


def test_psnr_falls_monotonically_with_pose_noise(scores):
    levels = [scores[k] for k in ("gt", "noise_0.5", "noise_1", "noise_2")]
    assert all(a > b + 0.5 for a, b in zip(levels, levels[1:])), levels
    ssims = [scores[f"{k}/ssim"] for k in ("gt", "noise_0.5", "noise_1", "noise_2")]
    assert all(a > b for a, b in zip(ssims, ssims[1:])), ssims


def test_result_is_labelled_deterministic_and_counts_unregistered(revisit, tmp_path):
    execute(OracleReconstructor(OracleConfig(drop=0.25)), revisit, tmp_path / "drop", seed=2)
    config = PsnrConfig(width=32, grid_size=16, samples_per_ray=8, iterations=20, rays_per_batch=128,
                        segment_frames=40, min_segment_frames=20)
    first = psnr_for_run(tmp_path / "drop", revisit, config)
    again = psnr_for_run(tmp_path / "drop", None, config)  # sequence path from result.json
    assert first.psnr_avg == again.psnr_avg and first.ssim_avg == again.ssim_avg
    assert first.label == PROXY_LABEL and first.proxy and "proxy" in next(iter(first.columns()))
    assert [(s.start, s.stop) for s in first.segments] == [(0, 40), (40, 64)]
    assert first.psnr_min <= first.psnr_avg <= first.psnr_max
    assert first.n_registered == 48 and sum(s.n_unregistered for s in first.segments) == 16
    assert [(s.n_train, s.n_test) for s in first.segments] == [(35, 5), (21, 3)]
    other = psnr_for_run(tmp_path / "drop", revisit, PsnrConfig(**{**config.__dict__, "unregistered": "first"}))
    assert other.psnr_avg != first.psnr_avg
    write_psnr(tmp_path / "drop", first)
    assert read_psnr(tmp_path / "drop") == first


def test_failed_run_gives_nan(revisit, tmp_path):
    write_run(tmp_path / "failed", RunResult(status="failed", method="x", config={}, seed=0, error="boom"))
    result = psnr_for_run(tmp_path / "failed", revisit, PsnrConfig(**TEST_CONFIG))
    assert math.isnan(result.psnr_avg) and result.segments == [] and "not evaluated" in result.note
    write_psnr(tmp_path / "failed", result)
    back = read_psnr(tmp_path / "failed")
    assert math.isnan(back.psnr_avg) and back.note == result.note and read_psnr(tmp_path) is None


def test_segments_and_holdout_follow_the_paper():
    assert segment_bounds(1200) == [(0, 500), (500, 1000), (1000, 1200)]
    assert segment_bounds(1030) == [(0, 500), (500, 1030)]
    assert segment_bounds(30) == [(0, 30)]
    assert np.flatnonzero(holdout_mask(20)).tolist() == [0, 8, 16]


def test_unregistered_frames_get_identity_or_first_pose():
    R = np.stack([np.diag([1.0, -1.0, -1.0])] * 2)
    t = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    cam = Intrinsics.pinhole(fx=10, fy=10, cx=5, cy=5, width=10, height=10)
    poses = fill_unregistered(4, np.array([1, 3]), R, t, [cam, cam], "identity")
    np.testing.assert_array_equal(poses.R[0], np.eye(3))
    np.testing.assert_array_equal(poses.t[[0, 2]], 0.0)
    np.testing.assert_array_equal(poses.t[3], t[1])
    assert poses.registered.tolist() == [False, True, False, True]
    first = fill_unregistered(4, np.array([1, 3]), R, t, [cam, cam], "first")
    np.testing.assert_array_equal(first.t[[0, 2]], [t[0], t[0]])


def test_image_metrics():
    torch.manual_seed(0)
    x = torch.rand(2, 20, 24, 3)
    assert torch.allclose(ssim(x, x), torch.ones(2))
    noisy = (x + 0.1).clamp(0, 1)
    mse = (noisy - x).pow(2).flatten(1).mean(1)
    assert torch.allclose(psnr(noisy, x), -10 * torch.log10(mse))
    assert (ssim(noisy, x) < 1).all() and (ssim(torch.rand(2, 20, 24, 3), x) < 0.2).all()


def test_metrics_cli_psnr_writes_psnr_json(tiny_sequence_dir, tmp_path):
    import json

    from tests.conftest import run_cli

    run = tmp_path / "run"
    execute(OracleReconstructor(), Sequence.load(tiny_sequence_dir), run)
    proc = run_cli("metrics", str(run), "--json", "--psnr", "--psnr-set", "iterations=20", "--psnr-set", "width=32",
                   "--psnr-set", "grid_size=16", "--psnr-set", "samples_per_ray=8")
    assert proc.returncode == 0, proc.stderr
    flat = json.loads(proc.stdout)
    stored = read_psnr(run)
    assert flat["psnr_proxy_avg"] == stored.psnr_avg and stored.config["iterations"] == 20
    assert set(stored.columns()) <= set(flat)
    bad = run_cli("metrics", str(run), "--psnr", "--psnr-set", "grid=3")
    assert bad.returncode == 2 and "unknown config key(s)" in bad.stderr and "PsnrConfig" in bad.stderr
