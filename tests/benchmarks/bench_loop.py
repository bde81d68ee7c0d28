"""wildslam loop closure at the acceptance size: >= 600 frames.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_loop.py -s`` (renders into the user cache,
~1-2 min per sequence the first time; each wildslam run ~1.5 min on the shared 2-core machine).

* ``loop`` 600 frames at 256x144 (two laps of a 42 m loop; the last frame is back at the start): loop on
  must accept a loop and cut the end-to-start drift (:mod:`metrics.drift`) at least 5x against loop off.
* ``lookalike`` 600 frames at 256x144 (90 m straight street, two facade designs on every building, lot
  pitch 11 m): no loop may be accepted.

The same figures from the command line::

    wildbench run wildslam "synth:loop?frames=600&size=256x144" --out /tmp/loop_on --set refine=off \
        --set depth=oracle --set mask=oracle
    wildbench run wildslam "synth:loop?frames=600&size=256x144" --out /tmp/loop_off --set refine=off --set loop=off \
        --set depth=oracle --set mask=oracle
    python tests/benchmarks/bench_loop.py /tmp/loop_on /tmp/loop_off

Measured 2026-12-13 13:55-14:00 UTC with ``pytest tests/benchmarks/bench_loop.py -s`` (shared 2-core
machine, 5.0 min in all; 256x144, refine=off, the simulated priors (depth=oracle: corrupted like a learned
model; mask=oracle), loop_lift=best, VO with the depth start and frozen alpha):

* loop seed 0: loop=off drift 0.770 m (0.91 % of the 85.1 m path), Sim(3) ATE 0.479 m; loop=on 9 loops
  accepted (40 candidates rejected), drift 0.064 m (0.075 %, 12.0x lower), ATE 0.079 m;
* loop seed 1: loop=off drift 1.461 m (1.72 %), ATE 0.460 m; loop=on 10 accepted (27 rejected), drift
  0.046 m (0.054 %, 32x lower), ATE 0.073 m;
* lookalike seed 0: 13 candidates, 0 accepted.

(Earlier VOs: before the depth start, seed 0 off 0.902 m / on 0.074 m and seed 1 off 1.518 m / on 0.187 m;
before the patch grid, seed 0 off 0.630 m / on 0.063 m with loop_lift=prior.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest


FRAMES = 600
SIZE = (256, 144)


def evaluate(run_dir: str | Path) -> dict:
    """Drift, ATE and loop counts of a wildslam run folder (its largest model)."""
    from metrics.accuracy import ate
    from metrics.drift import end_to_start_drift
    from metrics.io import read_models
    from wildbench.core.geometry import invert
    from wildbench.core.sequence import Sequence

    run_dir = Path(run_dir)
    result = json.loads((run_dir / "result.json").read_text())
    seq = Sequence.load(result["sequence"]["path"])
    model = max(read_models(run_dir, seq), key=lambda m: len(m.frame_indices))
    gt = seq.groundtruth()
    ref_R, ref_C = invert(gt.R[model.frame_indices], gt.t[model.frame_indices])
    est_R, est_C = invert(model.R, model.t)
    drift = end_to_start_drift(ref_R, ref_C, est_R, est_C)
    a = ate(ref_R, ref_C, est_R, est_C)
    loops = result["details"].get("loops", {})
    return {"frames": int(len(model.frame_indices)), "of": len(seq), "drift_m": drift.error_m,
            "drift_pct": drift.error_pct, "drift_rot_deg": drift.rot_error_deg, "ate_m": a.stats.rmse,
            "ate_pct": 100 * a.stats.rmse / drift.path_length, "accepted": loops.get("accepted"),
            "rejected": loops.get("rejected")}


def _reconstruct(preset: str, workdir: Path, seed: int = 0, **overrides):
    from reconstructors.wildslam.config import WildSlamConfig
    from reconstructors.wildslam.slam import WildSlamReconstructor
    from wildbench.core.colmap_model import model_poses
    from wildbench.core.progress import null_progress
    from wildbench.core.sequence import Sequence
    from wildbench.data.synth.generate import RenderConfig, render_cached

    from metrics.accuracy import ate
    from metrics.drift import end_to_start_drift
    from wildbench.core.geometry import invert

    seq = Sequence.load(render_cached(RenderConfig(preset=preset, frames=FRAMES, width=SIZE[0], height=SIZE[1],
                                                            seed=seed)))
    # the simulated-prior condition these figures were measured in (wildslam's defaults have no depth prior)
    config = WildSlamConfig(refine="off", **{"depth": "oracle", "mask": "oracle", **overrides})
    out = WildSlamReconstructor(config).reconstruct(seq, workdir, 0, null_progress)
    model = max((model_poses(r, seq) for r in out.reconstructions), key=lambda m: len(m.frame_indices))
    gt = seq.groundtruth()
    ref_R, ref_C = invert(gt.R[model.frame_indices], gt.t[model.frame_indices])
    est_R, est_C = invert(model.R, model.t)
    drift = end_to_start_drift(ref_R, ref_C, est_R, est_C)
    a = ate(ref_R, ref_C, est_R, est_C)
    return {"frames": int(len(model.frame_indices)), "drift_m": drift.error_m, "drift_pct": drift.error_pct,
            "ate_m": a.stats.rmse, "ate_pct": 100 * a.stats.rmse / drift.path_length,
            "accepted": out.details["loops"]["accepted"], "rejected": out.details["loops"]["rejected"]}


@pytest.mark.parametrize("seed", [0, 1])
def test_bench_loop_600_frames_drift_drops_5x(tmp_path, seed):
    off = _reconstruct("loop", tmp_path / "off", seed, loop="off")
    on = _reconstruct("loop", tmp_path / "on", seed)
    print(f"\nloop {FRAMES} frames {SIZE[0]}x{SIZE[1]} seed {seed}: off {off}\n  on {on}\n  drift ratio "
          f"{off['drift_m'] / max(on['drift_m'], 1e-12):.1f}x")
    assert on["accepted"] >= 1
    assert on["drift_m"] * 5 <= off["drift_m"]


def test_bench_lookalike_600_frames_no_loop(tmp_path):
    on = _reconstruct("lookalike", tmp_path / "on")
    print(f"\nlookalike {FRAMES} frames {SIZE[0]}x{SIZE[1]}: {on}")
    assert on["rejected"] >= 1 and on["accepted"] == 0


if __name__ == "__main__":
    for run in sys.argv[1:]:
        print(run, {k: (round(v, 4) if isinstance(v, float) else v) for k, v in evaluate(run).items()})
