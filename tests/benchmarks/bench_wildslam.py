"""wildslam VO benchmarks: throughput at 512x288 and peak memory against sequence length.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_wildslam.py --benchmark-enable -s``
(``WILDSLAM_BENCH_LENGTHS=500,2000`` sets the memory lengths).  The cheap
sequence is the embedded tiny room rendered at 512x288 (100 distinct
frames); longer sequences walk it back and forth (frame k shows image
``pingpong(k)``, as symlinks), which is a valid camera path that keeps the
VO busy without rendering thousands of frames.  Each memory run is a fresh
process, so its peak RSS is its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wildbench.fsutil import atomic_write_json

BASE_FRAMES = 100
SIZE = (512, 288)


def _pingpong(k: int, n: int) -> int:
    period = 2 * (n - 1)
    r = k % period
    return r if r < n else period - r


@pytest.fixture(scope="module")
def base_room(tmp_path_factory) -> Path:
    from wildbench.tiny import make_tiny_sequence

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
from wildbench.progress import null_progress
from wildbench.sequence import Sequence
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
