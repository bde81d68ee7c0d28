"""wildslam loop closure on rendered synthetic sequences (the loop-closure acceptance, at test size).

* ``loop`` (160 frames, 256x144: two laps of a 20 m loop, 0.25 m a frame; at 100 frames a lap is as
  long as the 50-frame skip window and only one candidate came up): a loop must be found and accepted,
  and the end-to-start drift (:mod:`metrics.drift`) with ``loop=on`` must be at most half of
  ``loop=off``'s (measured: 3 loops, drift 0.97 -> 0.31 m, Sim(3) ATE 0.28 -> 0.11 m).  The full-size check (>= 600 frames) is ``tests/benchmarks/bench_loop.py``.
* ``lookalike`` (200 frames, 256x144, 30 m; at 100 frames no candidate came up: a straight street whose buildings all wear the same two facade
  designs, never revisiting a place): the place recognition does propose candidates (the test is not
  vacuous) but no loop may be accepted.

Rendered once per session by the ``synth_sequence`` fixture (skipped without mitsuba).  Both measure the
simulated-prior condition (:data:`SIMULATED`: ground-truth depth corrupted like a learned model and
semantic-label masks, the defaults on synthetic sequences when the figures above were measured); with
wildslam's defaults (classical masks, no depth prior) the loop's drift fell only 1.41 -> 1.02 m and the
lookalike street proposed no candidate.
"""

from __future__ import annotations

import numpy as np
import pytest

from metrics.accuracy import ate
from metrics.drift import end_to_start_drift
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.geometry import invert
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence

FRAMES = {"loop": 160, "lookalike": 200}
#: The simulated-prior condition: oracle depth corrupted like a learned model, oracle (semantic-label) masks.
SIMULATED = {"depth": "oracle", "mask": "oracle"}
SIZE = (256, 144)


@pytest.fixture(scope="module")
def render(synth_loaded):
    return lambda preset: synth_loaded(preset, FRAMES[preset], SIZE)


def _run(seq: Sequence, workdir, **overrides):
    config = WildSlamConfig(refine="off", **{**SIMULATED, **overrides})
    out = WildSlamReconstructor(config).reconstruct(seq, workdir, 0, null_progress)
    assert len(out.reconstructions) == 1, out.details
    poses = model_poses(out.reconstructions[0], seq)
    assert poses.frame_indices.tolist() == list(range(len(seq)))
    gt = seq.groundtruth()
    ref_R, ref_C = invert(gt.R, gt.t)
    est_R, est_C = invert(poses.R, poses.t)
    return out.details, end_to_start_drift(ref_R, ref_C, est_R, est_C), ate(ref_R, ref_C, est_R, est_C)


@pytest.mark.slow
def test_synthetic_loop_is_closed_and_drift_drops(render, tmp_path):
    seq = render("loop")
    off, drift_off, ate_off = _run(seq, tmp_path / "off", loop="off")
    on, drift_on, ate_on = _run(seq, tmp_path / "on")
    loops = on["loops"]
    print(f"loop off: drift {drift_off.error_m:.3f} m ({drift_off.error_pct:.2f}%), ATE {ate_off.stats.rmse:.3f} m; "
          f"loop on: drift {drift_on.error_m:.3f} m ({drift_on.error_pct:.2f}%), ATE {ate_on.stats.rmse:.3f} m, "
          f"{loops['accepted']} accepted, {loops['rejected']} rejected")
    assert off["loops"]["accepted"] == 0
    assert loops["accepted"] >= 1, loops
    for a in loops["models"][0]["accepted"]:
        assert a["query"] - a["match"] >= 40  # a true revisit: the second lap onto the first
    assert loops["models"][0]["pgo"] and all(p["converged"] for p in loops["models"][0]["pgo"])
    assert drift_on.error_m < 0.5 * drift_off.error_m
    assert ate_on.stats.rmse < ate_off.stats.rmse


@pytest.mark.slow
def test_lookalike_street_accepts_no_loop(render, tmp_path):
    seq = render("lookalike")
    details, _drift, _ate = _run(seq, tmp_path / "on")
    loops = details["loops"]
    print(f"lookalike: {loops['accepted']} accepted, {loops['rejected']} rejected: "
          + "; ".join(f"{r['query']}->{r['match']} {r['reason']}" for r in loops["models"][0]["rejected"]))
    assert loops["rejected"] >= 1, "no candidate was proposed: the test would pass vacuously"
    assert loops["accepted"] == 0, loops["models"][0]["accepted"]


def test_forced_candidate_between_neighbours_is_no_revisit(tiny_sequence_dir):
    """Two neighbouring keyframes verify geometrically (the same place seen twice, forward) but are no loop:
    the revisit rule (``loop_max_baseline``) rejects them and no PGO runs."""
    from reconstructors.loop.detect import LoopCandidate
    from reconstructors.wildslam.frontend import make_estimator
    from reconstructors.wildslam.loops import LoopCloser
    from reconstructors.wildslam.vo import PatchVO

    seq = Sequence.load(tiny_sequence_dir)
    cfg = WildSlamConfig(loop_vocab_frames=5)
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    vo.enable_depth_prior()
    closer = LoopCloser(vo.cfg, vo.graph, vo.map_moved)
    for f in range(len(seq)):
        image, depth = seq.read_image(f, gray=True), seq.read_depth(f)
        if vo.step(f, image, None, depth):
            closer.after_step(f, image, depth)
    kf = [k for k in vo.graph.keyframes if k <= closer._described]
    q, m = kf[-1], kf[-3]
    closer._close(LoopCandidate(query_frame=q, match_frame=m, score=1.0, support=((q, m),)))
    assert not closer.accepted and not closer.pgo and len(closer.rejected) == 1
    record = closer.rejected[0]
    assert "not a revisit" in record["reason"], record
    assert record["inliers"] >= 25 and record["revisit"] > 0.5  # it did verify: the gate decided


def test_a_rotation_dominant_frame_cannot_measure_a_loop_scale():
    """A frame whose centre the VO held (a turn in place) has patch depths no parallax ever observed."""
    from reconstructors.loop.detect import LoopCandidate
    from reconstructors.wildslam.graph import PatchGraph
    from reconstructors.wildslam.loops import LoopCloser

    g = PatchGraph(n_frames=12, n_patches=4, patch_size=3, appearance_size=7, K=np.eye(3), width=64, height=48)
    g.centre_held[7] = True
    g.is_keyframe[[3, 7]] = True
    g.poses_valid = True
    closer = LoopCloser(WildSlamConfig(depth_hold="on"), g, lambda frames, scale: None, seed=0)
    closer._stored = {3: None, 7: None}  # never read: the pair is refused before verification
    closer._close(LoopCandidate(query_frame=7, match_frame=3, score=0.5, support=((7, 3),)))
    assert closer.accepted == [] and "rotation-dominant" in closer.rejected[-1]["reason"]



def test_the_loop_closers_first_octave_is_checked():
    from reconstructors.wildslam.config import WildSlamConfig

    assert WildSlamConfig().loop_first_octave == -1 and WildSlamConfig(loop_first_octave=0).loop_first_octave == 0
    with pytest.raises(ValueError, match="loop_first_octave"):
        WildSlamConfig(loop_first_octave=1)
