"""Render benchmarks for the synthetic world (run explicitly, e.g.
``.venv/bin/python -m pytest tests/benchmarks/bench_render.py --benchmark-enable -s``).

* ``test_render_speed_512x288``: frames per second of the whole per-frame pipeline (mitsuba RGB at 4 spp,
  ray-cast depth + labels + instances, PNG/NPY writing) after the scene is built; the target is >= 3 frames/s
  on 2 CPU cores with the llvm variant.
* ``test_tour_memory``: the ``tour`` preset at 1000 frames (``WILDBENCH_BENCH_TOUR_FRAMES`` to change),
  printing peak RSS and the RSS growth from frame 50 to the end (memory must not grow per frame).
"""

from __future__ import annotations

import os
import resource
import time

import psutil
import pytest

from wildbench.data.synth.generate import RenderConfig, render_sequence


class _Clock:
    """Progress callback recording when each frame finished, and the RSS then."""

    def __init__(self):
        self.times: list[float] = []
        self.cpu: list[float] = []  # process CPU seconds, all threads
        self.rss: list[int] = []
        self.proc = psutil.Process()

    def __call__(self, stage: str, done: int, total: int | None = None, **info) -> None:
        if stage == "render":
            self.times.append(time.perf_counter())
            self.cpu.append(time.process_time())
            self.rss.append(self.proc.memory_info().rss)
            if done % 100 == 0:
                print(f"  frame {done}/{total}: RSS {self.rss[-1] / 2 ** 20:.0f} MiB, "
                      f"{time.perf_counter() - self.times[0]:.0f} s", flush=True)


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@pytest.mark.timeout(3600)
def test_render_speed_512x288(benchmark, tmp_path):
    from wildbench.data.synth.renderer import load_mitsuba

    frames = int(os.environ.get("WILDBENCH_BENCH_SPEED_FRAMES", "60"))
    config = RenderConfig(preset="forward", frames=frames, width=512, height=288, fps=10.0, seed=0, spp=4)
    clock = _Clock()
    start = time.perf_counter()

    def run():
        render_sequence(config, tmp_path / "seq", progress=clock, overwrite=True)

    benchmark.pedantic(run, rounds=1, iterations=1)
    steady = (len(clock.times) - 2) / (clock.times[-1] - clock.times[1])  # skip the first (JIT) frame
    overall = len(clock.times) / (clock.times[-1] - start)
    cpu = (clock.cpu[-1] - clock.cpu[1]) / (len(clock.cpu) - 2)
    benchmark.extra_info.update(frames_per_s=steady, overall_frames_per_s=overall, cpu_s_per_frame=cpu,
                                variant=load_mitsuba().variant())
    # on a shared machine wall time depends on the other jobs; CPU time per frame does not: 1 / cpu is the
    # rate one idle core would reach (a lower bound on 2 idle cores, as mitsuba renders on both)
    print(f"\nrender 512x288 forward, {frames} frames, 4 spp, {load_mitsuba().variant()}: "
          f"{steady:.2f} frames/s wall (RGB + depth + labels + writing), {overall:.2f} frames/s including "
          f"scene set-up; CPU {cpu:.3f} s/frame (all threads) = {1 / cpu:.1f} frames/s per idle core; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


@pytest.mark.timeout(7200)
def test_tour_memory(benchmark, tmp_path):
    frames = int(os.environ.get("WILDBENCH_BENCH_TOUR_FRAMES", "1000"))
    config = RenderConfig(preset="tour", frames=frames, width=512, height=288, fps=10.0, seed=0, spp=4)
    clock = _Clock()
    start = time.perf_counter()

    def run():
        render_sequence(config, tmp_path / "tour", progress=clock, overwrite=True)

    benchmark.pedantic(run, rounds=1, iterations=1)
    mib = [r / 2 ** 20 for r in clock.rss]
    k = min(50, len(mib) - 1)
    benchmark.extra_info.update(peak_rss_mib=_peak_rss_mib(), rss_growth_mib=mib[-1] - mib[k])
    print(f"\ntour {frames} frames 512x288: {time.perf_counter() - start:.0f} s, peak RSS {_peak_rss_mib():.0f} MiB, "
          f"RSS at frame {k + 1}: {mib[k]:.0f} MiB, at the end: {mib[-1]:.0f} MiB "
          f"(growth {mib[-1] - mib[k]:+.0f} MiB over {len(mib) - k - 1} frames)")
