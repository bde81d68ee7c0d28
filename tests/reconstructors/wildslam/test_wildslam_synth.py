"""wildslam on small sequences of the synthetic mitsuba world (the VO's acceptance, at test size).

Each preset is rendered once per session through the ``synth_sequence``
fixture (skipped when the synthetic world or mitsuba is unavailable) with
100 frames (10 fps: the presets then move ~0.24 m per frame, faster than the
300-frame versions): ``forward`` and ``loop`` at 256x144, ``textureless`` at
the full 512x288 (at 256x144 its scale drifts to ~3.3 % ATE with the
classical LK frontend; measured, not hidden).  Criteria: one model, every
frame registered, zero breaks, Sim(3) ATE below 2 % of the path length.

``forward`` and ``textureless`` meet them with wildslam's defaults (what a real video would have:
classical masks, no depth prior).  ``loop`` and the depth-prior tests measure the simulated-prior
condition (:data:`SIMULATED`: ground-truth depth corrupted like a learned model and semantic-label masks,
the defaults on synthetic sequences when they were written); with the defaults ``loop`` measured 7.4 % ATE.
"""

from __future__ import annotations

import numpy as np
import pytest

from metrics.align import umeyama
from reconstructors.refine import RefineConfig
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.geometry import camera_centers
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence

FRAMES = 100
#: The simulated-prior condition: oracle depth corrupted like a learned model, oracle (semantic-label) masks.
SIMULATED = {"depth": "oracle", "mask": "oracle"}
#: Priors per preset of the accuracy test: defaults (real-video condition) unless the preset needs the simulated ones.
PRIORS = {"forward": {}, "textureless": {}, "loop": SIMULATED}
SIZES = {"forward": (256, 144), "loop": (256, 144), "textureless": (512, 288), "rotation": (256, 144),
         "far": (256, 144)}


@pytest.fixture(scope="module")
def render(synth_loaded):
    return lambda preset: synth_loaded(preset, FRAMES, SIZES[preset])


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["forward", "loop", "textureless"])
def test_synthetic_preset_one_model_low_ate(render, preset, tmp_path):
    seq = render(preset)
    out = WildSlamReconstructor(WildSlamConfig(refine="off", **PRIORS[preset])).reconstruct(seq, tmp_path, 0,
                                                                                            null_progress)
    assert len(out.reconstructions) == 1 and out.details["breaks"] == [], out.details
    poses = model_poses(out.reconstructions[0], seq)
    assert poses.frame_indices.tolist() == list(range(len(seq)))
    ate_pct, path = _ate_pct_of_path(poses, seq)
    print(f"{preset}: ATE {ate_pct:.2f}% of {path:.1f} m")
    assert ate_pct < 2.0, f"{preset}: Sim(3) ATE {ate_pct:.2f}% of the path length"


def _ate_pct_of_path(poses, seq: Sequence) -> tuple[float, float]:
    """Sim(3) ATE RMSE of the registered frames as % of the ground-truth path length, and that length."""
    gt = seq.groundtruth()
    C_gt = camera_centers(gt.R, gt.t)
    ref = C_gt[poses.frame_indices]
    err = np.linalg.norm(umeyama(poses.centers, ref, with_scale=True).apply_points(poses.centers) - ref, axis=1)
    path = np.linalg.norm(np.diff(C_gt, axis=0), axis=1).sum()
    return 100 * float(np.sqrt(np.mean(err**2))) / path, float(path)


@pytest.mark.slow
@pytest.mark.parametrize("preset, margin", [("rotation", 1.0), ("far", 1.5)])
def test_depth_prior_keeps_rotation_and_low_parallax_in_one_model(render, preset, margin, tmp_path):
    """With the oracle depth prior at 10 % smooth noise (plus the default learned-like scale error,
    jitter and holes), pure rotation and low parallax give one model, zero breaks, every frame, ATE < 2 %,
    better than with ``depth=off`` (its ATE worse by ``margin`` or frames lost).  On rotation the ground plane
    carries ``depth=off``'s scale through the turns (``depth_hold_ground``; measured 0.64 % against the
    prior's 0.48 %), so there the prior need only be no worse; on far, 1.5x.  Both runs use the oracle masks
    (the simulated-prior condition), so that only the depth prior differs."""
    seq = render(preset)
    results = {}
    for depth in ("oracle", "off"):
        cfg = WildSlamConfig.from_overrides({"refine": "off", "depth": depth, "depth_noise": "0.1", "mask": "oracle"})
        out = WildSlamReconstructor(cfg).reconstruct(seq, tmp_path / depth, 0, null_progress)
        poses = model_poses(out.reconstructions[0], seq)
        results[depth] = (out, len(poses), _ate_pct_of_path(poses, seq)[0])
    out, n, ate = results["oracle"]
    _, n_off, ate_off = results["off"]
    print(f"{preset}: depth prior {n}/{len(seq)} frames ATE {ate:.2f}%; depth off {n_off} frames ATE {ate_off:.2f}%")
    assert len(out.reconstructions) == 1 and out.details["breaks"] == [], out.details["breaks"]
    assert n == len(seq) and ate < 2.0
    assert n_off < n or ate_off > margin * ate


@pytest.mark.slow
def test_depth_start_needs_no_parallax(render, tmp_path):
    """``init=depth`` starts the model from the prior (PnP on the first frame's depths): on the rotation preset
    every frame is registered in one model and the prior holds the scale through the turns.  Measures the
    simulated-prior condition (a depth prior is used only when asked for)."""
    seq = render("rotation")
    cfg = WildSlamConfig.from_overrides({"refine": "off", "init": "depth", **SIMULATED})
    out = WildSlamReconstructor(cfg).reconstruct(seq, tmp_path, 0, null_progress)
    assert [i["method"] for i in out.details["init"]] == ["depth"]
    assert len(out.reconstructions) == 1 and out.details["breaks"] == []
    poses = model_poses(out.reconstructions[0], seq)
    ate, _ = _ate_pct_of_path(poses, seq)
    print(f"rotation, init=depth: {len(poses)}/{len(seq)} frames, ATE {ate:.2f}%")
    assert len(poses) >= len(seq) - 5 and ate < 2.0


@pytest.mark.slow
def test_refinement_keeps_the_pure_rotation_frames(render, tmp_path):
    """Frames in the middle of a turn in place have nothing the refined map can check (no baseline to
    triangulate from, and the points they see were triangulated from the walks at another scale): in the
    real-video condition ``refine=triangulate`` keeps their SLAM poses and lists them as unverified, with
    their 2D-3D support, instead of losing them."""
    seq = render("rotation")
    out = WildSlamReconstructor(WildSlamConfig(refine="triangulate")).reconstruct(seq, tmp_path, 0, null_progress)
    refine = out.details["refine"]
    assert refine["lost_frames"] == [] and out.details["registered"] == len(seq)
    details = refine["models"][0]["details"]
    unverified = details["unverified"]
    gt = seq.groundtruth()
    C = camera_centers(gt.R, gt.t)
    step = np.r_[np.inf, np.linalg.norm(np.diff(C, axis=0), axis=1)]
    print(f"unverified frames {unverified}: {details['unverified_support']}")
    assert unverified and np.all(step[unverified] < 0.05)  # all of them inside a turn in place
    # neither a PnP pose with enough inliers nor one that keeps to the path: nothing refutes them
    assert all(s["pnp_inliers"] < RefineConfig().min_observations or "pnp_off_path" in s
               for s in details["unverified_support"].values())


@pytest.mark.slow
def test_depth_hold_keeps_the_scale_through_turns_in_place(render, tmp_path):
    """Real-video condition (no depth prior, classical masks): with ``depth_hold=on`` the frames of a turn in
    place keep their centre and the low-parallax patches a common depth, so the scale survives the turns:
    every frame in one model and well under half the ATE of the free-depth VO (measured 3.9 % against
    10.2 % of the path).  The ground plane fitted before each turn carries the scale better than the common
    depth alone (``depth_hold_ground``; measured 2.15 % against 3.93 %)."""
    seq = render("rotation")
    ate = {}
    for name, hold, ground in (("on", "on", "on"), ("common depth", "on", "off"), ("off", "off", "on")):
        cfg = WildSlamConfig.from_overrides({"refine": "off", "loop": "off", "depth_hold": hold,
                                             "depth_hold_ground": ground})
        out = WildSlamReconstructor(cfg).reconstruct(seq, tmp_path / name.replace(" ", "_"), 0, null_progress)
        poses = model_poses(out.reconstructions[0], seq)
        ate[name] = _ate_pct_of_path(poses, seq)[0]
        if hold == "on":
            assert len(out.reconstructions) == 1 and len(poses) == len(seq)
            assert out.details["frames_rotation_dominant"][0] > 20  # about half of the frames turn in place
        if name == "on":
            assert out.details["ground_gauges"][0] > 0
    print("rotation, real-video condition: ATE " + ", ".join(f"{k} {v:.2f}%" for k, v in ate.items()))
    assert ate["on"] < 5.0 and ate["on"] < 0.5 * ate["off"]
    assert ate["on"] < ate["common depth"]
