"""wildslam: frames before a model's start registered by tracking backwards; the working resolution."""

from __future__ import annotations

import json

import numpy as np
import pytest

from metrics.evaluate import evaluate_run
from reconstructors.loop.sim3 import Sim3
from reconstructors.wildslam.bridge import BridgeOptions, Track, shared_similarity, transform_poses
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.working import parse_working_size, working_frame
from tests.conftest import run_cli
from wildbench.core.errors import ConfigError
from wildbench.core.geometry import camera_centers, look_at_w2c
from wildbench.data.tiny import make_tiny_sequence

PAN, WALK = 30, 40


@pytest.fixture(scope="module")
def pan_then_walk(tmp_path_factory):
    """A camera that pans in place (no parallax) for 30 frames, then walks a curve for 40 (ray-cast room)."""
    yaw = np.concatenate([np.linspace(-0.5, 0.5, PAN), np.full(WALK, 0.5)])
    u = np.concatenate([np.zeros(PAN), np.linspace(0.0, 1.0, WALK)])
    eye = np.stack([0.6 * np.sin(2.0 * u), -2.0 + 2.5 * u, 1.5 + 0.15 * np.sin(5.0 * u)], axis=1)
    target = eye + np.stack([np.sin(yaw), np.cos(yaw), -0.1 * np.ones_like(yaw)], axis=1)
    R, t = look_at_w2c(eye, target, up=(0.0, 0.0, 1.0))
    out = tmp_path_factory.mktemp("pan") / "pan_then_walk"
    make_tiny_sequence(out, width=160, height=120, poses=(R, t))
    return out


def _run(seq, out, *settings: str) -> dict:
    proc = run_cli("run", "wildslam", str(seq), "--out", str(out), "--set", "refine=off",
                   "--set", "init_max_frames=12", *[a for s in settings for a in ("--set", s)])
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "result.json").read_text())["details"]


def test_a_late_start_registers_the_frames_before_it_by_tracking_backwards(pan_then_walk, tmp_path):
    # init_max_frames=12: the pan cannot start a model (no parallax), so the forward pass starts in the walk
    off = _run(pan_then_walk, tmp_path / "off", "backward=off")
    start = off["init"][0]["start_frame"]
    assert start > 0
    lost = off["unregistered_frames"]
    assert [u["frame"] for u in lost] == list(range(start))
    assert {u["kind"] for u in lost} <= {"init_failed", "tracking_lost"} and all(u["reason"] for u in lost)
    assert evaluate_run(tmp_path / "off").unregistered == {k: sum(u["kind"] == k for u in lost)
                                                          for k in {u["kind"] for u in lost}}

    on = _run(pan_then_walk, tmp_path / "on", "backward=on")
    assert on["frames_per_model"] == [PAN + WALK] and on["unregistered_frames"] == []
    assert on["init"][0]["start_frame"] == start and on["init"][0]["first_frame"] == 0
    assert on["init"][0]["earlier_frames"] == {"registered": start, "by": "backward tracking from the start"}
    (record,) = on["backward"]["passes"]
    assert record["gap"] == [0, start - 1] and record["registered"] == start
    metrics = evaluate_run(tmp_path / "on")
    flat = metrics.to_flat()
    assert flat["n_registered"] == PAN + WALK and flat["n_models"] == 1 and flat["n_breaks"] == 0
    assert flat["unregistered_reasons"] is None
    assert flat["ate_rmse_pct_path"] < 3.0  # 1.1 % measured


def test_a_backward_pass_that_cannot_start_by_itself_starts_from_the_later_models_poses(pan_then_walk, tmp_path):
    # backward_overlap=2: the pass begins 2 frames inside the later model and runs into the pan, where no
    # two-view start is possible; the later model's poses of those frames start it, in that model's world
    # (before: no start until the pan's end, 3 shared frames, not aligned, the 12 pan frames lost)
    on = _run(pan_then_walk, tmp_path / "short", "backward=on", "backward_overlap=2")
    (record,) = on["backward"]["passes"]
    assert record["start"] == "the later model's poses"
    assert record["registered"] == record["gap"][1] + 1 and on["unregistered_frames"] == []
    flat = evaluate_run(tmp_path / "short").to_flat()
    assert flat["n_registered"] == PAN + WALK and flat["n_models"] == 1 and flat["n_breaks"] == 0
    assert flat["ate_rmse_pct_path"] < 3.0  # 1.3 % measured


def _random_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(rng.normal(0, 0.3, (n, 3))).as_matrix()
    C = np.cumsum(rng.normal(0, 0.2, (n, 3)), axis=0)
    return R, -np.einsum("nij,nj->ni", R, C)


def test_shared_similarity_recovers_a_known_similarity_and_rejects_disagreeing_frames():
    rng = np.random.default_rng(0)
    R, t = _random_poses(rng, 30)
    a = Track(frames=np.arange(30), R=R, t=t, parts=[])
    S = Sim3(s=np.array([0.3]), R=Sim3.identity(1).R @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]),
             t=np.array([[1.0, -2.0, 0.5]]))
    # b is a's world seen through S^-1 (points b = S^-1 a), on frames 20..29 plus ten of its own
    Rb, tb = transform_poses(S.inverse(), R, t)
    b = Track(frames=np.arange(20, 40), R=np.concatenate([Rb[20:], Rb[:10]]),
              t=np.concatenate([tb[20:], tb[:10]]), parts=[])
    found, rec = shared_similarity(a, b, BridgeOptions())
    assert rec["shared_frames"] == 10 and rec["scale_from"] == "centres"
    assert found is not None and abs(found.s[0] - 0.3) < 1e-9
    Ra, ta = transform_poses(found, b.R[:10], b.t[:10])
    assert np.allclose(camera_centers(Ra, ta), camera_centers(R[20:], t[20:]), atol=1e-9)

    b.R[:5] = b.R[:5] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # half the shared frames 90 deg off
    assert shared_similarity(a, b, BridgeOptions())[0] is None
    few = Track(frames=np.arange(27, 40), R=b.R[7:], t=b.t[7:], parts=[])
    none, rec = shared_similarity(a, few, BridgeOptions())
    assert none is None and "shared frames" in rec["reason"]


def test_working_frame_scales_to_the_pixel_budget_without_enlarging():
    assert parse_working_size("native") is None and parse_working_size("512x288") == (512, 288)
    landscape = working_frame("512x288", 854, 480)
    assert (landscape.work_width, landscape.work_height) == (512, 288)
    portrait = working_frame("512x288", 368, 480)  # same pixel count, portrait aspect
    assert portrait.work_height > portrait.work_width
    assert abs(portrait.work_width * portrait.work_height - 512 * 288) < 0.02 * 512 * 288
    small = working_frame("512x288", 160, 120)
    assert not small.scaled and (small.work_width, small.work_height) == (160, 120)
    # the camera follows OpenCV pixel centres: the image centre stays the centre
    K = np.array([[800.0, 0, 426.5], [0, 800.0, 239.5], [0, 0, 1]])
    Kw = landscape.camera(K)
    assert np.isclose(Kw[0, 2], (512 - 1) / 2) and np.isclose(Kw[1, 2], (288 - 1) / 2)
    assert np.isclose(Kw[0, 0], 800 * 512 / 854)
    # a point seen at the working size maps back to where the input camera sees it
    X = np.array([[0.3, -0.2, 2.0], [-1.0, 0.5, 4.0]])
    seen, seen_work = (X @ K.T)[:, :2] / X[:, 2:], (X @ Kw.T)[:, :2] / X[:, 2:]
    assert np.allclose(landscape.input_points(seen_work), seen) and np.allclose(small.input_points(seen), seen)
    mask = np.ones((480, 854), bool)
    mask[:, :10] = False
    assert landscape.mask(mask).shape == (288, 512) and not landscape.mask(mask)[:, 0].any()
    for bad in ("big", "0x10", "10x"):
        with pytest.raises(ConfigError, match="working_size"):
            parse_working_size(bad)


def test_bad_values_of_the_new_keys_exit_2_before_any_work(tmp_path):
    for setting in ("working_size=huge", "backward=maybe", "backward_overlap=1", "merge=sometimes",
                    "merge_min_agreeing=0", "init=guess", "relocalize=perhaps", "relocalize_frames=0",
                    "relocalize_min_inliers=3", "relocalize_min_inlier_ratio=2", "pnp_max_jump=0"):
        out = tmp_path / setting.split("=")[0]
        proc = run_cli("run", "wildslam", "tiny", "--out", str(out), "--set", setting)
        assert proc.returncode == 2, (setting, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and setting.split("=")[0] in proc.stderr
        assert not out.exists()


def test_the_outcome_does_not_depend_on_the_input_size(tmp_path):
    # the same room at 160x120 and at 320x240 (working_size=160x120): the VO sees the same pixels
    small = make_tiny_sequence(tmp_path / "small", width=160, height=120).root
    large = make_tiny_sequence(tmp_path / "large", width=320, height=240).root
    a = _run(small, tmp_path / "a", "loop=off")
    b = _run(large, tmp_path / "b", "loop=off", "working_size=160x120")
    assert b["working_size"] == {"input": [320, 240], "working": [160, 120], "scale": [0.5, 0.5]}
    assert a["frames_per_model"] == b["frames_per_model"] == [24]
    ate_a = evaluate_run(tmp_path / "a").to_flat()["ate_rmse_pct_path"]
    ate_b = evaluate_run(tmp_path / "b").to_flat()["ate_rmse_pct_path"]
    assert ate_b < max(2.0 * ate_a, 1.0)


def test_the_self_calibration_model_starts_a_pan_that_two_view_cannot(pan_then_walk, tmp_path):
    # depth_hold=off: the SfM start alone (the hold on this pan: test_depth_hold_keeps_the_scale_of_a_pan_...)
    proc = run_cli("run", "wildslam", str(pan_then_walk), "--out", str(tmp_path / "sfm"), "--set", "refine=off",
                   "--set", "calib=images", "--set", "backward=off", "--set", "depth_hold=off")
    assert proc.returncode == 0, proc.stderr
    details = json.loads((tmp_path / "sfm" / "result.json").read_text())["details"]
    (start,) = details["init"]
    # init=auto: the two-view start fails in the pan (no parallax), the model of the self-calibration does not
    assert start["method"] == "sfm" and start["start_frame"] == 0 and "two-view: median parallax" in start["note"]
    assert start["two_view_parallax_deg"] < WildSlamConfig().init_min_parallax_deg  # the parallax it refused
    assert details["frames_per_model"] == [PAN + WALK]
    flat = evaluate_run(tmp_path / "sfm").to_flat()
    assert flat["n_breaks"] == 0 and flat["ate_rmse_pct_path"] < 3.0  # 2.3 % measured (single-threaded calibration)


def test_depth_hold_keeps_the_scale_of_a_pan_started_from_the_self_calibration(pan_then_walk, tmp_path):
    """``depth_hold=on`` with the SfM start: the common depth is the model's scene depth, not the depths the
    pan's patches fit to tracking noise (before: 9.7e3 model units against 32, every walk frame then looked
    like a rotation and was held, 31 % ATE), so only pan frames are held and the walk keeps its scale."""
    proc = run_cli("run", "wildslam", str(pan_then_walk), "--out", str(tmp_path / "hold"), "--set", "refine=off",
                   "--set", "calib=images", "--set", "backward=off", "--set", "depth_hold=on")
    assert proc.returncode == 0, proc.stderr
    details = json.loads((tmp_path / "hold" / "result.json").read_text())["details"]
    assert details["init"][0]["method"] == "sfm" and details["frames_per_model"] == [PAN + WALK]
    assert 0 < details["frames_rotation_dominant"][0] <= PAN
    flat = evaluate_run(tmp_path / "hold").to_flat()
    assert flat["n_breaks"] == 0 and flat["ate_rmse_pct_path"] < 8.0  # 4.2 % measured


def test_init_sfm_without_a_self_calibration_fails_with_the_reason(tmp_path):
    proc = run_cli("run", "wildslam", "tiny", "--out", str(tmp_path / "r"), "--set", "init=sfm")
    assert proc.returncode == 1
    result = json.loads((tmp_path / "r" / "result.json").read_text())
    assert "init=sfm needs the self-calibration's model" in result["error"] and "calib=images" in result["error"]
