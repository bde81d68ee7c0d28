"""Post-refinement on the synthetic tour with self-calibration (its acceptance at full size).

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_refine_tour.py --benchmark-enable -s``
(``REFINE_BENCH_TOUR=300x256x144`` sets frames x width x height).  Each mode runs wildslam end to end with
``calib=images`` (GLOMAP on the first 50 selected frames) and ``refine=<mode>`` in a fresh process and
records: the calibration path and focal, SLAM's registered frames, registered before/after refinement, the
lost frames, the focal error of the init and of the refined camera against the rendered intrinsics, the
frames the refinement re-posed, and the stage timings.  The numbers go to ``benchmark.extra_info`` and are
printed.

Until commit 0b59675 (2026-12-13) ``slam.py`` handed the calibration a bound method instead of the mask
provider whenever masks were on (every synthetic sequence): the GLOMAP extraction failed and the 65 deg
field-of-view prior was used (``calib.path == "fov_prior"``, +9.9 % on the tour); the record shows the path.

Measured 2026-12-13 with the simulated priors (``depth=oracle mask=oracle``, then the defaults on synthetic
sequences), 300 frames 256x144, shared 2-core machine (load 3-5), SLAM of the working tree at
10:00 (300/300 registered, one model, no breaks, ATE 2.3-3.0 %):
- GLOMAP init (calib bug worked around), +7.5 %: triangulate 300 -> 300, focal +7.5 % -> +7.0 %, extract 18 s,
  match 36 s, triangulate 9 s; ba 300 -> 300, +7.5 % -> +1.6 %, ba 93 s.
- FOV-prior init (the bug), +9.9 %: triangulate 300 -> 300, +9.4 %; ba 300 -> 300, +1.8 %, ba 49 s.
An earlier SLAM (09:20, pose errors of 2-13 deg in a turn) lost 21 frames of one model to re-triangulation
without re-posing, none with it (20 re-posed); focal +7.3 % -> +7.8 % (triangulate), +3.5 % (ba).
1000 frames (a full round), GLOMAP init +28.6 to +30.2 % (its 50 frames are the far plaza): SLAM 1000/1000, one
model, ATE 11.3-11.8 %; triangulate 1000 -> 1000, +29.7 % -> +30.0 %; ba 1000 -> 1000, +28.6 % -> +25.6 % (4 rounds
+25.1 %; positions held by the priors, ATE unchanged), extract 57-81 s, match 91-133 s, triangulate 21-34 s,
ba 150-195 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FRAMES, WIDTH, HEIGHT = (int(v) for v in os.environ.get("REFINE_BENCH_TOUR", "300x256x144").split("x"))

_CHILD = r"""
import json, sys
from pathlib import Path
import cv2  # noqa: F401
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
from wildbench.data.synth.generate import RenderConfig, render_cached

frames, width, height, mode, work = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
seq = Sequence.load(render_cached(RenderConfig(preset="tour", frames=frames, width=width, height=height, seed=0,
                                               spp=4, fps=10.0)))
f_gt = float(seq.intrinsics.params[0])
# the simulated-prior condition the figures were measured in (wildslam's defaults have no depth prior)
config = WildSlamConfig(calib="images", refine=mode, depth="oracle", mask="oracle")
out = WildSlamReconstructor(config).reconstruct(seq, Path(work), 0, null_progress)
d = out.details
models = []
for m in d["refine"]["models"]:
    if not m.get("refined"):
        models.append(m)
        continue
    models.append({"registered_before": m["registered_before"], "registered_after": m["registered_after"],
                   "lost": [f["frame_index"] for f in m["lost"]],
                   "focal_error_after_pct": 100 * (m["focal_after"] - f_gt) / f_gt,
                   "reposed": [r["frame"] for p in m["details"].get("resection", []) for r in p["resected"]],
                   "stages": {s["name"]: round(s["wall_s"], 1) for s in m["stages"]}})
print(json.dumps({"calib_path": d["calib"]["path"], "calib_reason": d["calib"]["reason"][:200],
                  "focal_error_init_pct": 100 * (d["calib"]["focal"] - f_gt) / f_gt,
                  "slam_frames_per_model": d["frames_per_model"], "slam_breaks": len(d["breaks"]),
                  "registered": d["registered"], "lost_frames": d["refine"]["lost_frames"], "models": models,
                  "stages": {s.name: round(s.wall_s, 1) for s in out.stages}}))
"""


@pytest.mark.benchmark
@pytest.mark.timeout(7200)
@pytest.mark.parametrize("mode", ["triangulate", "ba"])
def test_bench_refine_tour(benchmark, mode, tmp_path):
    def run() -> dict:
        proc = subprocess.run([sys.executable, "-c", _CHILD, str(FRAMES), str(WIDTH), str(HEIGHT), mode,
                               str(tmp_path / "work")], capture_output=True, text=True, timeout=7200,
                              cwd=Path(__file__).resolve().parents[2])
        assert proc.returncode == 0, proc.stderr[-3000:]
        return json.loads(proc.stdout.strip().splitlines()[-1])

    result = benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    print(f"tour {FRAMES} frames {WIDTH}x{HEIGHT} refine={mode}: {json.dumps(result)}")
