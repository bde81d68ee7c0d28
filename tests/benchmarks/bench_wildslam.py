"""wildslam VO benchmarks: throughput at 512x288 and peak memory against sequence length.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_wildslam.py --benchmark-enable -s``
(``WILDSLAM_BENCH_LENGTHS=500,2000`` sets the memory lengths).  The cheap
sequence is the embedded tiny room rendered at 512x288 (100 distinct
frames); longer sequences walk it back and forth (frame k shows image
``pingpong(k)``, as symlinks), which is a valid camera path that keeps the
VO busy without rendering thousands of frames.  Each memory run is a fresh
process, so its peak RSS is its own.  ``test_bench_synthetic_300_frames_512x288``
is the acceptance check at full size (renders 3 x 300 frames).

Measured 2026-12-13 on the shared 2-core machine (load average 5-15 from
other sessions, so wall rates are pessimistic; CPU rates count OpenCV's
two LK threads): throughput 300 frames 7.7 fps wall, 11.2 fps per CPU
second; memory 500 frames 158 MiB, 2000 frames 163 MiB peak RSS (133 MiB
of it is the imports); synthetic 300 frames: forward 0.31 %, loop 0.43 %,
textureless 1.12 % Sim(3) ATE of the path, one model, no breaks.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wildbench.core.fsutil import atomic_write_json

BASE_FRAMES = 100
SIZE = (512, 288)


def _pingpong(k: int, n: int) -> int:
    period = 2 * (n - 1)
    r = k % period
    return r if r < n else period - r


@pytest.fixture(scope="module")
def base_room(tmp_path_factory) -> Path:
    from wildbench.data.tiny import make_tiny_sequence

    folder = tmp_path_factory.mktemp("bench") / "room"
    make_tiny_sequence(folder, frames=BASE_FRAMES, width=SIZE[0], height=SIZE[1])
    return folder


def _long_sequence(base: Path, frames: int, out: Path) -> Path:
    """A ``frames``-long sequence folder whose images are symlinks walking ``base`` back and forth."""
    info = json.loads((base / "sequence.json").read_text())
    (out / "images").mkdir(parents=True, exist_ok=True)
    src = info["frames"]
    new = []
    for k in range(frames):
        name = f"images/{k:06d}.png"
        link = out / name
        if not link.exists():
            link.symlink_to((base / src[_pingpong(k, len(src))]["image"]).resolve())
        new.append({"image": name, "timestamp": k / info["fps"]})
    info.update(frames=new, ground_truth={"intrinsics": True}, name=f"room-pingpong-{frames}")
    atomic_write_json(out / "sequence.json", info)
    return out


_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
seq = Sequence.load(sys.argv[1])
wall, cpu = time.perf_counter(), time.process_time()
out = WildSlamReconstructor().reconstruct(seq, Path(sys.argv[1]), 0, null_progress)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
print(json.dumps({"frames": len(seq), "wall_s": wall, "cpu_s": cpu, "fps_wall": len(seq) / wall,
                  "fps_cpu": len(seq) / cpu, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "models": out.details["models"], "registered": out.details["registered"],
                  "stages": {s.name: round(s.cpu_s, 2) for s in out.stages}}))
"""


def _run_child(folder: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(folder)], capture_output=True, text=True,
                          timeout=3600, cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_bench_vo_throughput_512x288(benchmark, base_room, tmp_path):
    folder = _long_sequence(base_room, 300, tmp_path / "room300")
    result = benchmark.pedantic(_run_child, args=(folder,), rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    print("\nwildslam throughput 512x288:", json.dumps(result))
    assert result["models"] == 1 and result["registered"] == result["frames"]


@pytest.mark.benchmark
@pytest.mark.timeout(3600)
def test_bench_reader_thread_speedup(benchmark, base_room, tmp_path):
    """Wall time of the VO passes (refine=off) with frames read in line (threads=1) against read ahead on a
    second thread (threads=2, default), same process, classical masks (their HOG runs on every frame):
    prints the ratio; the poses must be identical."""
    import numpy as np

    from reconstructors.wildslam.config import WildSlamConfig
    from reconstructors.wildslam.slam import WildSlamReconstructor
    from wildbench.core.progress import null_progress
    from wildbench.core.sequence import Sequence

    seq = Sequence.load(_long_sequence(base_room, 200, tmp_path / "room200"))

    def run(threads: int):
        t0 = time.perf_counter()
        out = WildSlamReconstructor(WildSlamConfig(threads=threads, refine="off")).reconstruct(
            seq, tmp_path / f"t{threads}", 0, null_progress)
        return time.perf_counter() - t0, out

    def both():
        (w1, o1), (w2, o2) = run(1), run(2)
        return w1, w2, o1, o2

    w1, w2, o1, o2 = benchmark.pedantic(both, rounds=1, iterations=1)
    stages = {s.name: round(s.wall_s, 1) for s in o2.stages}
    benchmark.extra_info.update({"wall_threads1_s": w1, "wall_threads2_s": w2, "speedup": w1 / w2})
    print(f"\nwildslam 200 frames 512x288: threads=1 {w1:.1f} s, threads=2 {w2:.1f} s wall, speedup {w1 / w2:.2f}x; "
          f"threads=2 stages {stages}")
    assert all(np.array_equal(a.cam_from_world().matrix(), b.cam_from_world().matrix())
               for a, b in zip(o1.reconstructions[0].images.values(), o2.reconstructions[0].images.values()))


@pytest.mark.benchmark
@pytest.mark.timeout(7200)
@pytest.mark.parametrize("frames", [int(x) for x in os.environ.get("WILDSLAM_BENCH_LENGTHS", "500,2000").split(",")])
def test_bench_vo_memory_vs_length(benchmark, base_room, tmp_path, frames):
    result = benchmark.pedantic(_run_child, args=(_long_sequence(base_room, frames, tmp_path / f"room{frames}"),),
                                rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    print(f"\nwildslam {result['frames']} frames: peak RSS {result['peak_rss_mb']:.0f} MiB, "
          f"{result['fps_wall']:.1f} fps wall, {result['fps_cpu']:.1f} fps per CPU second, models {result['models']}",
          json.dumps(result))
    assert result["registered"] == result["frames"]


@pytest.mark.benchmark
@pytest.mark.timeout(7200)
@pytest.mark.parametrize("preset", ["forward", "loop", "textureless"])
def test_bench_synthetic_300_frames_512x288(benchmark, request, preset, tmp_path):
    """The VO's acceptance at full size: one model, all frames, zero breaks, Sim(3) ATE < 2 % of the path."""
    import numpy as np

    from metrics.align import umeyama
    from reconstructors.wildslam.slam import WildSlamReconstructor
    from wildbench.core.colmap_model import model_poses
    from wildbench.core.geometry import camera_centers
    from wildbench.core.progress import null_progress
    from wildbench.core.sequence import Sequence

    seq = Sequence.load(request.getfixturevalue("synth_sequence")(preset, frames=300, size=SIZE))
    wall, cpu = time.perf_counter(), time.process_time()
    out = benchmark.pedantic(WildSlamReconstructor().reconstruct, args=(seq, tmp_path, 0, null_progress),
                             rounds=1, iterations=1)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    poses = model_poses(out.reconstructions[0], seq)
    gt = seq.groundtruth()
    C_gt = camera_centers(gt.R, gt.t)[poses.frame_indices]
    err = np.linalg.norm(umeyama(poses.centers, C_gt, with_scale=True).apply_points(poses.centers) - C_gt, axis=1)
    path = float(np.linalg.norm(np.diff(camera_centers(gt.R, gt.t), axis=0), axis=1).sum())
    ate_pct = 100 * float(np.sqrt(np.mean(err**2))) / path
    info = {"preset": preset, "ate_pct": round(ate_pct, 3), "path_m": round(path, 2), "models": out.details["models"],
            "registered": out.details["registered"], "breaks": len(out.details["breaks"]),
            "fps_wall": round(len(seq) / wall, 2), "fps_cpu": round(len(seq) / cpu, 2)}
    benchmark.extra_info.update(info)
    print("\nwildslam synthetic 300 frames 512x288:", json.dumps(info))
    assert info["models"] == 1 and info["breaks"] == 0 and info["registered"] == len(seq) and ate_pct < 2.0


@pytest.mark.benchmark(group="wildslam")
def test_bench_mask_detect_every_speedup(benchmark, base_room, tmp_path):
    """Wall time of the VO passes (refine=off, threads=2) with the classical people detector on every frame
    (``mask_detect_every=1``, default) against every 3rd frame, same process: prints the ratio and the
    reader's CPU in each."""
    from reconstructors.wildslam.config import WildSlamConfig
    from reconstructors.wildslam.slam import WildSlamReconstructor
    from wildbench.core.progress import null_progress
    from wildbench.core.sequence import Sequence

    seq = Sequence.load(_long_sequence(base_room, 200, tmp_path / "room200"))

    def run(every: int):
        t0 = time.perf_counter()
        out = WildSlamReconstructor(WildSlamConfig(refine="off", mask_detect_every=every)).reconstruct(
            seq, tmp_path / f"every{every}", 0, null_progress)
        read = sum(s.cpu_s for s in out.stages if s.name == "read")
        return time.perf_counter() - t0, read, len(out.reconstructions[0].images)

    def both():
        return run(1), run(3)

    (w1, r1, n1), (w3, r3, n3) = benchmark.pedantic(both, rounds=1, iterations=1)
    benchmark.extra_info.update({"wall_every1_s": w1, "wall_every3_s": w3, "speedup": w1 / w3})
    print(f"\nwildslam 200 frames 512x288, threads=2: mask_detect_every=1 {w1:.1f} s (read {r1:.1f} CPU s, {n1} "
          f"frames), 3: {w3:.1f} s (read {r3:.1f} CPU s, {n3} frames), speedup {w1 / w3:.2f}x")


@pytest.mark.benchmark(group="wildslam")
@pytest.mark.timeout(3600)
def test_bench_vo_cost_of_frames_culled_later(benchmark, request):
    """The VO's stage CPU per frame (forward 300 frames 512x288, the sequence's intrinsics, classical masks, no
    loop closure), summed over the frames that stay keyframes and over those dropped or culled later: the
    ceiling of what a VO that only tracked the frames it culls could save."""
    from reconstructors.priors.classical_masks import ClassicalMasks
    from reconstructors.wildslam.blas import single_threaded_blas
    from reconstructors.wildslam.config import WildSlamConfig
    from reconstructors.wildslam.frontend import make_estimator
    from reconstructors.wildslam.vo import PatchVO
    from wildbench.core.sequence import Sequence

    seq = Sequence.load(request.getfixturevalue("synth_sequence")("forward", frames=300, size=SIZE))
    cfg = WildSlamConfig()
    masks = ClassicalMasks(seq)

    def run() -> tuple[PatchVO, list[dict[str, float]]]:
        vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator(cfg.estimator, cfg))
        per_frame = []
        for f in range(len(seq)):
            image, keep = seq.read_image(f, gray=True), masks.keep_mask(f)
            before = {s.name: s.cpu_s for s in vo.timer.stages}
            vo.step(f, image, keep)
            per_frame.append({s.name: s.cpu_s - before.get(s.name, 0.0) for s in vo.timer.stages})
        vo.finish()
        return vo, per_frame

    with single_threaded_blas():  # as the reconstructor runs the VO
        vo, per_frame = benchmark.pedantic(run, rounds=1, iterations=1)
    info: dict[str, dict[str, float]] = {}
    for kept in (True, False):
        frames = [f for f in range(len(seq)) if bool(vo.graph.is_keyframe[f]) == kept]
        stages = {name for f in frames for name in per_frame[f]}
        sums = {name: round(sum(per_frame[f].get(name, 0.0) for f in frames), 1) for name in sorted(stages)}
        info["kept" if kept else "culled"] = {"frames": len(frames), **sums}
    benchmark.extra_info.update(info)
    print("\nVO stage CPU s by what became of the frame:", json.dumps(info))
    assert info["kept"]["frames"] + info["culled"]["frames"] == len(seq)
