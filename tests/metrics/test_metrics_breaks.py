"""Break and rotation-jump detection on oracle runs with seeded injected jumps (property-based).

Paths are smooth, stop-and-go or still; the oracle (the real reconstructor,
on a sequence folder whose images are empty placeholder files) injects
translation jumps of several sizes and rotation flips; the detector must find
exactly the injected frames (precision = recall = 1).  Jumps are placed more
than ``k`` frames apart, the documented condition for isolated breaks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from metrics.robustness import neighbour_mean, path_outliers, pose_breaks, rotation_jumps, translation_breaks
from reconstructors.oracle import OracleConfig, OracleReconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.geometry import invert
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
from wildbench.core.trajectory import Trajectory, write_tum

N = 200
K = 10


def make_path(kind: str, seed: int, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """Camera-to-world (R, C) of a smooth, stop-and-go or still path (steps ~0.1 m, turns < 2 deg/frame)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.float64)
    heading = rng.uniform(0, 2 * np.pi) + 0.6 * np.sin(2 * np.pi * t / rng.uniform(80, 200)) + rng.uniform(-2e-3, 2e-3) * t
    pitch = 0.05 * np.sin(2 * np.pi * t / rng.uniform(50, 120))
    speed = 0.1 * (1.0 + 0.4 * np.sin(2 * np.pi * t / rng.uniform(40, 100) + rng.uniform(0, 6)))
    if kind == "stop_and_go":
        gate = np.ones(n)
        start = int(rng.integers(20, 40))
        while start < n - 20:  # stops of 10-20 frames with 5-frame cosine ramps, >= 25 moving frames between
            length = int(rng.integers(10, 21))
            ramp = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, 6))[1:-1]
            gate[start - 4:start] = ramp[::-1]
            gate[start:start + length] = 0.0
            end = min(start + length + 4, n)
            gate[start + length:end] = ramp[:max(end - start - length, 0)]
            start += length + int(rng.integers(25, 40))
        speed = speed * gate[:n]
    if kind == "still":
        speed = np.zeros(n)
        heading = heading[0] + np.deg2rad(0.2) * np.sin(2 * np.pi * t / 90.0)  # a slow pan on the spot
    direction = np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n)])
    C = np.cumsum(speed[:, None] * direction, axis=0) + rng.normal(0, 3, size=3)
    R = Rotation.from_euler("zyx", np.column_stack([heading, pitch, np.zeros(n)])).as_matrix()
    return R, C


def write_placeholder_sequence(root: Path, R_c2w: np.ndarray, C: np.ndarray) -> Sequence:
    """A sequence folder with ground truth and empty image files (enough for ``check="none"``)."""
    (root / "images").mkdir(parents=True)
    n = len(C)
    frames = []
    for i in range(n):
        (root / "images" / f"{i:06d}.png").touch()
        frames.append({"image": f"images/{i:06d}.png", "timestamp": i / 10.0})
    info = {"format": "wildbench-sequence/1", "name": root.name, "source": "test", "fps": 10.0, "width": 64,
            "height": 48, "intrinsics": {"model": "PINHOLE", "width": 64, "height": 48,
                                          "params": [50.0, 50.0, 32.0, 24.0]},
            "ground_truth": {"poses": True, "intrinsics": True}, "frames": frames}
    (root / "sequence.json").write_text(json.dumps(info))
    R, t = invert(R_c2w, C)
    write_tum(root / "groundtruth.txt", Trajectory(timestamps=np.arange(n) / 10.0, R=R, t=t))
    return Sequence.load(root, check="none")


def oracle_run(tmp: Path, kind: str, path_seed: int, seed: int, **config):
    seq = write_placeholder_sequence(tmp / "seq", *make_path(kind, path_seed))
    out = OracleReconstructor(OracleConfig(**config)).reconstruct(seq, tmp, seed, null_progress)
    poses = model_poses(out.reconstructions[0], seq)
    return poses, out.details["injected"]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["smooth", "stop_and_go", "still"]), path_seed=st.integers(0, 10_000),
       seed=st.integers(0, 10_000), jumps=st.integers(0, 3), jump_size=st.sampled_from([30.0, 60.0, 200.0, 2000.0]),
       flips=st.integers(0, 3), flip_deg=st.floats(45.0, 180.0), pose_noise=st.sampled_from([0.0, 0.05, 0.2]),
       transform=st.booleans())
def test_breaks_precision_recall_one(tmp_path_factory, kind, path_seed, seed, jumps, jump_size, flips, flip_deg,
                                     pose_noise, transform):
    tmp = tmp_path_factory.mktemp("oracle")
    poses, injected = oracle_run(tmp, kind, path_seed, seed, jumps=jumps, jump_size=jump_size, rotation_jumps=flips,
                                 rotation_jump_deg=flip_deg, pose_noise=pose_noise, transform=transform,
                                 margin=K + 2)
    assert len(poses) == N
    breaks, rot = pose_breaks(poses.R, poses.t, poses.frame_indices, k=K)
    assert sorted(breaks.frames.tolist()) == sorted(injected.get("jump_frames", []))
    assert sorted(rot.frames.tolist()) == sorted(injected.get("rotation_jump_frames", []))


def test_break_found_at_every_size_and_location(tmp_path):
    """Deterministic companion: one jump of each size on each path kind."""
    for kind in ("smooth", "stop_and_go", "still"):
        for size in (30.0, 100.0, 1000.0):
            sub = tmp_path / f"{kind}-{size:g}"
            poses, injected = oracle_run(sub, kind, 7, 3, jumps=2, jump_size=size, margin=K + 2)
            found = translation_breaks(poses.centers, poses.frame_indices, k=K).frames
            assert found.tolist() == injected["jump_frames"], (kind, size)


def test_small_jump_is_not_a_break():
    """A 3x step is far below tau = 10: not a break; a 20x one is."""
    C = np.column_stack([np.arange(100) * 0.1, np.zeros(100), np.zeros(100)])
    for factor, expected in ((3.0, []), (20.0, [50])):
        D = C.copy()
        D[51:, 0] += 0.1 * (factor - 1)
        assert translation_breaks(D).frames.tolist() == expected


def test_still_camera_jitter_is_not_a_break():
    rng = np.random.default_rng(0)
    C = np.zeros((300, 3)) + rng.normal(0, 1e-3, size=(300, 3))
    C[100:150] = C[100]  # a perfectly still stretch inside the jitter
    assert translation_breaks(C).count == 0
    C[200:] += 0.5  # one real jump
    assert translation_breaks(C).frames.tolist() == [199]


def test_floor_and_tau_are_configurable():
    C = np.column_stack([np.arange(60) * 1.0, np.zeros(60), np.zeros(60)])
    C[31:, 0] += 7.0  # an 8x step
    assert translation_breaks(C, tau=10.0).count == 0
    assert translation_breaks(C, tau=5.0).frames.tolist() == [30]
    assert translation_breaks(C, k=2, tau=5.0).frames.tolist() == [30]


def test_neighbour_mean_excludes_the_step():
    v = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    np.testing.assert_allclose(neighbour_mean(v, 1), [2.0, 2.0, 3.0, 51.5, 4.0])
    np.testing.assert_allclose(neighbour_mean(v, 2), [2.5, 8 / 3, 26.75, 35.0, 3.5])


def test_rotation_jump_frames():
    R = Rotation.from_rotvec(np.column_stack([np.zeros(80), np.zeros(80), np.deg2rad(0.5) * np.arange(80)])).as_matrix()
    R[41:] = Rotation.from_rotvec([0, np.pi / 2, 0]).as_matrix() @ R[41:]
    assert rotation_jumps(R).frames.tolist() == [40]
    assert rotation_jumps(R, floor_deg=10.0).count == 0  # needs > 100 deg now


@pytest.mark.parametrize("n", [0, 1, 2])
def test_tiny_models(n):
    C = np.arange(3 * n, dtype=float).reshape(n, 3)
    assert translation_breaks(C).count == 0
    assert rotation_jumps(np.tile(np.eye(3), (n, 1, 1))).count == 0


@pytest.mark.parametrize("gap", [1, 2, 4, 7, 9])
def test_breaks_closer_than_k_do_not_hide_each_other(gap):
    """Beyond the paper's rule: found breaks leave the local means, so two nearby jumps are both found."""
    from metrics.robustness import translation_breaks

    rng = np.random.default_rng(gap)
    centers = np.cumsum(np.column_stack([np.full(60, 0.1), rng.normal(0, 0.01, 60), np.zeros(60)]), axis=0)
    first = 25
    centers[first + 1:] += [0.0, 3.0, 0.0]
    centers[first + gap + 1:] += [3.0, 0.0, 0.0]
    assert translation_breaks(centers, k=10).frames.tolist() == [first, first + gap]


# -- outlier frames: thrown off the path and back ------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["smooth", "stop_and_go", "still"]), path_seed=st.integers(0, 10_000),
       seed=st.integers(0, 10_000), n_outliers=st.integers(0, 3), size=st.sampled_from([30.0, 100.0, 2000.0]),
       n_jumps=st.integers(0, 2), noise=st.sampled_from([0.0, 0.05, 0.2]))
def test_outlier_frames_precision_recall_one(kind, path_seed, seed, n_outliers, size, n_jumps, noise):
    # single frames moved `size` local steps off the path (and back), persistent jumps (breaks) elsewhere,
    # centre noise up to a fifth of a step: exactly the moved frames are outliers, never a break's frames
    rng = np.random.default_rng(seed)
    _, C = make_path(kind, path_seed)
    step = 0.1  # make_path's mean step (a still path: its floor makes any visible displacement an outlier)
    C = C + rng.normal(0.0, noise * step, C.shape)
    slots = rng.choice(np.arange(8, N - 8, 8), size=n_outliers + n_jumps, replace=False)
    outliers, jumps = np.sort(slots[:n_outliers]), np.sort(slots[n_outliers:])
    for f in outliers:
        direction = rng.normal(size=3)
        C[f] += size * step * direction / np.linalg.norm(direction)
    for f in jumps:
        C[f + 1:] += 40.0 * step * np.array([1.0, 0.0, 0.0])
    found = path_outliers(C)
    assert found.frames.tolist() == outliers.tolist()


def test_a_frame_thrown_off_and_back_is_an_outlier_that_the_break_ratio_can_miss():
    # one frame pushed 1.2 m (16 local steps) off the path: its two steps share each other's local mean, so
    # neither is 10x that mean (no break), but the frame is 16 local steps from its neighbours' path
    _, C = make_path("smooth", 3)
    C[100] += np.array([0.0, 0.0, 1.2])
    assert translation_breaks(C, k=K).count == 0
    assert path_outliers(C).frames.tolist() == [100]
    assert path_outliers(C[:2]).count == 0 and path_outliers(np.zeros((0, 3))).count == 0
