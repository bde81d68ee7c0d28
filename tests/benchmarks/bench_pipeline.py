"""The whole pipeline against the baselines, back to back: wall, CPU, peak RSS, frames/s and the ratios.

Run with::

    .venv/bin/python -m pytest tests/benchmarks/bench_pipeline.py --benchmark-enable -s

Cases: the synthetic ``forward`` preset at 300 frames 512x288 (``forward300``; ``forwardN`` for N frames, e.g.
``forward250,forward1000`` for time and memory against length; rendered once, cached in the synthetic cache)
and the shared 7-Scenes clip (``../shared/data/real/7scenes_redkitchen_0000_0299``, imported without its
sensor depth; skipped when the shared folder is missing).  Methods, each as its own ``wildbench run`` process
(so the peak RSS and CPU seconds are its own, read with ``os.wait4``), in the real-video condition:
``wildslam-trajectory`` (``refine=off``, loops on), ``wildslam`` (default, with post-refinement), ``glomap``
and ``colmap`` (self-calibrated, no masks).  ``WILDBENCH_BENCH_METHODS=wildslam,glomap`` picks a subset and
``WILDBENCH_BENCH_CASES=forward300`` the cases; the machine should be otherwise idle for the wall figures.
Under each method the CPU seconds of its run's stages (``result.json``) are printed, grouped by the part
before the first ``/`` (e.g. every ``calib/...`` stage as ``calib``), largest first.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
REAL_VIDEO = ["--set", "depth=off", "--set", "mask=classical", "--set", "calib=images"]
BASELINE = ["--set", "known_intrinsics=false", "--set", "use_masks=false"]
METHODS: dict[str, list[str]] = {
    "wildslam-trajectory": ["wildslam", *REAL_VIDEO, "--set", "refine=off"],
    "wildslam": ["wildslam", *REAL_VIDEO],
    "glomap": ["glomap", *BASELINE],
    "colmap": ["colmap", *BASELINE],
}
CASES = ["forward300", "7scenes"]
#: ``forwardN``: the forward preset at N frames.
FORWARD = re.compile(r"forward(\d+)")


def _selected(variable: str, every: list[str]) -> list[str]:
    chosen = os.environ.get(variable)
    return every if not chosen else [c for c in every if c in chosen.split(",")]


def _cases() -> list[str]:
    chosen = os.environ.get("WILDBENCH_BENCH_CASES")
    if not chosen:
        return CASES
    cases = [c.strip() for c in chosen.split(",") if c.strip()]
    unknown = [c for c in cases if c != "7scenes" and not FORWARD.fullmatch(c)]
    if unknown:
        raise ValueError(f"WILDBENCH_BENCH_CASES: unknown case(s) {unknown}; known: forwardN (N frames), 7scenes")
    return cases


def _run_method(name: str, sequence: Path, out: Path) -> dict:
    """One ``wildbench run`` as a child process; its wall, CPU and peak RSS, and what it registered."""
    method, *options = METHODS[name]
    cmd = [str(Path(sys.executable).with_name("wildbench")), "run", method, str(sequence), "--out", str(out),
           *options]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stderr = proc.stderr.read() if proc.stderr else ""
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}: {stderr[-2000:]}"
    from metrics.evaluate import evaluate_run

    metrics = evaluate_run(out).to_flat()
    frames = int(metrics["n_frames"])
    cpu = usage.ru_utime + usage.ru_stime
    return {"method": name, "frames": frames, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
            "peak_rss_mb": round(usage.ru_maxrss / 1024), "fps_wall": round(frames / wall, 2) if frames else 0.0,
            "fps_cpu": round(frames / cpu, 2) if frames else 0.0,
            "registered": metrics["n_registered"], "models": metrics["n_models"], "breaks": metrics["n_breaks"],
            "ate_pct_path": (round(float(metrics["ate_rmse_pct_path"]), 3)
                             if metrics.get("ate_rmse_pct_path") is not None else None),
            "stage_cpu_s": _stage_cpu(out)}


def _stage_cpu(out: Path) -> dict[str, float]:
    """CPU seconds of the run's stages, grouped by the name's part before the first ``/``, largest first."""
    result = out / "result.json"
    stages = json.loads(result.read_text()).get("stages", []) if result.is_file() else []
    groups: dict[str, float] = {}
    for stage in stages:
        key = str(stage["name"]).split("/")[0]
        groups[key] = groups.get(key, 0.0) + float(stage.get("cpu_s") or 0.0)
    return {k: round(v, 1) for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}


def _sequence(case: str, tmp: Path) -> Path:
    forward = FORWARD.fullmatch(case)
    if forward:
        # rendered in a child process: a child's peak RSS (ru_maxrss) starts from its parent's at the fork, so
        # the methods' figures would include a renderer grown in this process
        render = ("from wildbench.data.synth.generate import RenderConfig, render_cached; "
                  f"print(render_cached(RenderConfig(preset='forward', frames={int(forward.group(1))}, width=512, "
                  "height=288, seed=0)))")
        proc = subprocess.run([sys.executable, "-c", render], cwd=REPO, capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot render the synthetic world: {proc.stderr.strip().splitlines()[-1:]}")
        return Path(proc.stdout.strip().splitlines()[-1])
    shared = Path(os.environ.get("WILDBENCH_SHARED", REPO.parent / "shared")) / "data" / "real"
    clip = shared / "7scenes_redkitchen_0000_0299"
    if not clip.is_dir():
        pytest.skip(f"real clip not found at {clip} (set WILDBENCH_SHARED)")
    ingested = REPO / "runs" / "real" / clip.name
    if (ingested / "sequence.json").exists():
        return ingested
    out = tmp / clip.name
    subprocess.run([str(Path(sys.executable).with_name("wildbench")), "datasets", "import", "7scenes", str(clip),
                    "--no-depth", "--out", str(out)], check=True, cwd=REPO, capture_output=True)
    return out


def _table(case: str, rows: list[dict]) -> str:
    by = {r["method"]: r for r in rows}
    lines = [f"\n{case}: " + "method | wall s | CPU s | peak RSS MiB | fps wall | fps/CPU-s | registered | models "
             "| breaks | ATE % path"]
    for r in rows:
        lines.append(f"  {r['method']} | {r['wall_s']} | {r['cpu_s']} | {r['peak_rss_mb']} | {r['fps_wall']} | "
                     f"{r['fps_cpu']} | {r['registered']}/{r['frames']} | {r['models']} | {r['breaks']} | "
                     f"{r['ate_pct_path']}")
        if r.get("stage_cpu_s"):
            parts = [f"{k} {v}" for k, v in r["stage_cpu_s"].items() if v >= 0.1]
            lines.append("      stages (CPU s): " + ", ".join(parts))
    for mine in ("wildslam-trajectory", "wildslam"):
        for base in ("glomap", "colmap"):
            if mine in by and base in by and by[mine]["cpu_s"] > 0:
                lines.append(f"  CPU ratio {base}/{mine}: {by[base]['cpu_s'] / by[mine]['cpu_s']:.2f}x, "
                             f"wall ratio {by[base]['wall_s'] / by[mine]['wall_s']:.2f}x")
    return "\n".join(lines)


@pytest.mark.benchmark(group="pipeline")
@pytest.mark.timeout(7200)
@pytest.mark.parametrize("case", _cases())
def test_bench_pipeline_against_baselines(benchmark, tmp_path, case):
    sequence = _sequence(case, tmp_path)
    methods = _selected("WILDBENCH_BENCH_METHODS", list(METHODS))

    def run_all() -> list[dict]:
        return [_run_method(name, sequence, tmp_path / name) for name in methods]

    rows = benchmark.pedantic(run_all, rounds=1, iterations=1)
    benchmark.extra_info.update({r["method"]: r for r in rows})
    print(_table(case, rows), flush=True)
    assert all(r["registered"] for r in rows)
