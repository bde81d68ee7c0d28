"""One 500-frame segment of the PSNR proxy at the default settings (target: <= 2 min on 2 cores, < 4 GB).

The sequence is the embedded tiny room (:mod:`wildbench.data.tiny`) with 500
frames at 320x240, reconstructed by the oracle (ground-truth poses).  Run with::

    .venv/bin/python -m pytest tests/benchmarks/bench_psnr.py --benchmark-enable -s

It runs once; wall and CPU seconds, peak RSS and the PSNR are in ``extra_info``
and printed.  Peak memory is asserted (< 4 GB), time is only reported.
"""

from __future__ import annotations

import resource
import time

import pytest

from metrics.psnr import PsnrConfig, psnr_for_run
from reconstructors.oracle import OracleReconstructor
from wildbench.app.execute import execute
from wildbench.data.tiny import make_tiny_sequence


@pytest.mark.benchmark(group="psnr")
def test_bench_psnr_one_segment(benchmark, tmp_path):
    seq = make_tiny_sequence(tmp_path / "tiny500", frames=500, width=320, height=240)
    execute(OracleReconstructor(), seq, tmp_path / "run")
    config = PsnrConfig()
    timings: dict[str, float] = {}

    def run():
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = psnr_for_run(tmp_path / "run", seq, config)
        timings.update(wall_s=time.perf_counter() - wall0, cpu_s=time.process_time() - cpu0)
        return result

    result = benchmark.pedantic(run, rounds=1, iterations=1)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    assert len(result.segments) == 1 and result.segments[0].n_test == 63
    benchmark.extra_info.update(timings, peak_rss_mb=peak_mb, psnr=result.psnr_avg, ssim=result.ssim_avg,
                                config=config.to_dict())
    print(f"\nPSNR proxy, one 500-frame segment, defaults: wall {timings['wall_s']:.1f} s, "
          f"CPU {timings['cpu_s']:.1f} s, peak RSS {peak_mb:.0f} MB, PSNR {result.psnr_avg:.2f} dB, "
          f"SSIM {result.ssim_avg:.3f}")
    assert peak_mb < 4096
