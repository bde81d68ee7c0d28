"""Seconds per stage (extract, match, map) of the pycolmap baselines at 100 and 300 frames.

Both mappers (``colmap`` default and ``fast`` profiles, ``glomap``) run on the
same extracted and matched database, so the extract and match stages are
measured once per frame count and the map stage once per mapper.  The
sequence is the synthetic ``forward`` preset at 512x288.  Run with::

    .venv/bin/python -m pytest tests/benchmarks/bench_colmap.py --benchmark-enable -s

Each case runs once (mapping takes minutes); the per-stage seconds are in the
benchmark's ``extra_info`` and printed.  ``WILDBENCH_BENCH_FRAMES=100`` limits
the frame counts.
"""

from __future__ import annotations

import os
import time

import cv2  # noqa: F401  - before pycolmap
import pytest

from reconstructors.colmap.common import common_details, prepare
from reconstructors.colmap.log import ColmapLog
from reconstructors.colmap.glomap import GlomapConfig, GlomapReconstructor
from reconstructors.colmap.incremental import ColmapConfig, ColmapReconstructor
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
from wildbench.core.timing import Stopwatch

FRAMES = [int(f) for f in os.environ.get("WILDBENCH_BENCH_FRAMES", "100,300").split(",")]
MAPPERS = {
    "colmap": lambda: ColmapReconstructor(ColmapConfig()),
    "colmap-fast": lambda: ColmapReconstructor(ColmapConfig(profile="fast")),
    "glomap": lambda: GlomapReconstructor(GlomapConfig()),
}


@pytest.mark.benchmark(group="colmap")
@pytest.mark.timeout(3600)  # 300 frames take longer than the suite's 900 s per-test limit on 2 cores
@pytest.mark.parametrize("frames", FRAMES)
def test_bench_stages(benchmark, synth_sequence, tmp_path, frames):
    seq = Sequence.load(synth_sequence("forward", frames=frames, size=(512, 288)))
    report: dict[str, float] = {}

    def run() -> None:
        timer = Stopwatch()
        work = tmp_path / "prepare"
        work.mkdir(exist_ok=True)
        log = ColmapLog(work / "colmap.log")
        cfg = ColmapConfig()
        prepared = prepare(seq, work, cfg, 0, null_progress, timer, log)
        for stage in timer.stages:
            report[f"{stage.name}_s"] = stage.wall_s
        report["pairs"] = prepared.details["pairs"]["total"]
        print(f"\n[{frames} frames] extract {report['extract_s']:.1f} s, match {report['match_s']:.1f} s "
              f"({report['pairs']} pairs)", flush=True)
        for name, make in MAPPERS.items():
            mapper = make()
            mapper_timer = Stopwatch()
            out = tmp_path / name
            out.mkdir(exist_ok=True)
            t0 = time.perf_counter()
            result = mapper.map_prepared(prepared, out, 0, null_progress, mapper_timer, ColmapLog(out / "log"),
                                         {**common_details(cfg, 0), **prepared.details})
            report[f"map_{name}_s"] = time.perf_counter() - t0
            report[f"registered_{name}"] = max(r.num_reg_images() for r in result.reconstructions)
            print(f"[{frames} frames] map {name} {report[f'map_{name}_s']:.1f} s, "
                  f"{report[f'registered_{name}']} registered in the largest of "
                  f"{len(result.reconstructions)} model(s)", flush=True)

    benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(report)
    print(f"\n{frames} frames: " + ", ".join(f"{k}={v:.1f}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in report.items()))
    assert report["registered_glomap"] > 0
