"""Speed of the metrics on a 10,000-pose trajectory (target: < 0.1 s for everything evaluate_run computes).

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_metrics.py --benchmark-enable``.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from metrics.accuracy import ate, rpe
from metrics.evaluate import MetricsConfig, evaluate_models
from metrics.robustness import pose_breaks
from wildbench.core.geometry import invert
from wildbench.core.sequence import Intrinsics
from wildbench.core.trajectory import Trajectory

N = 10_000


def _trajectory(seed: int = 0):
    rng = np.random.default_rng(seed)
    C = np.cumsum(rng.normal(0, 0.05, size=(N, 3)) + [0.1, 0.0, 0.0], axis=0)
    R_c2w = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.01, size=(N, 3)), axis=0)).as_matrix()
    gt_R, gt_t = invert(R_c2w, C)
    gt = Trajectory(timestamps=np.arange(N) / 30.0, R=gt_R, t=gt_t, frame_indices=np.arange(N))
    Ce = 0.3 * (C + rng.normal(0, 0.02, size=C.shape))
    Ce[5000:] += 50.0  # one break
    R, t = invert(R_c2w, Ce)
    camera = Intrinsics.pinhole(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    model = SimpleNamespace(frame_indices=np.arange(N), R=R, t=t, intrinsics=[camera], centers=Ce)
    return gt, model, camera


@pytest.mark.benchmark(group="metrics")
def test_bench_evaluate_10k_poses(benchmark):
    gt, model, camera = _trajectory()
    m = benchmark(evaluate_models, [model], n_frames=N, gt=gt, intrinsics=camera, config=MetricsConfig())
    assert m.n_registered == N and m.break_frames == [4999] and m.ate_rmse is not None and m.auc


@pytest.mark.benchmark(group="metrics")
def test_bench_breaks_10k_poses(benchmark):
    _, model, _ = _trajectory()
    breaks, _ = benchmark(pose_breaks, model.R, model.t)
    assert breaks.frames.tolist() == [4999]


@pytest.mark.benchmark(group="metrics")
def test_bench_ate_rpe_10k_poses(benchmark):
    gt, model, _ = _trajectory()
    rR, rC = invert(gt.R, gt.t)
    eR, eC = invert(model.R, model.t)

    def both():
        return ate(rR, rC, eR, eC, "sim3"), rpe(rR, rC, eR, eC, delta=1.0, delta_unit="m", alignment="sim3")

    a, r = benchmark(both)
    assert a.stats.n == N and r.trans_stats.n > 100


@pytest.mark.benchmark(group="startup")
def test_bench_ate_command_10k_poses_whole_process(benchmark, tmp_path):
    """``wildbench ate`` on two 10,000-pose TUM files as a whole process (imports included; target < 0.5 s
    wall), printed beside a bare ``python -c 'import numpy'`` measured in the same process."""
    import subprocess
    import sys
    import time

    from wildbench.core.trajectory import write_tum

    gt, model, _camera = _trajectory()
    ref, est = tmp_path / "ref.txt", tmp_path / "est.txt"
    write_tum(ref, gt)
    write_tum(est, Trajectory(timestamps=gt.timestamps, R=model.R, t=model.t))
    command = [sys.executable, "-m", "wildbench", "ate", str(ref), str(est), "--align", "sim3"]

    def wall(cmd: list[str]) -> float:
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - start

    numpy_only = min(wall([sys.executable, "-c", "import numpy"]) for _ in range(3))
    benchmark.pedantic(lambda: subprocess.run(command, check=True, capture_output=True), rounds=5, iterations=1)
    best = benchmark.stats.stats.min
    print(f"\nwildbench ate, 10,000 poses: {best:.3f} s wall (target < 0.5 s); python -c 'import numpy': "
          f"{numpy_only:.3f} s; ratio {best / numpy_only:.2f}")
