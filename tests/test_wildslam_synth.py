"""wildslam on small sequences of the synthetic mitsuba world (issue 6 "done when", at test size).

Each preset is rendered once per session through the ``synth_sequence``
fixture (skipped when the synthetic world or mitsuba is unavailable) with
100 frames (10 fps: the presets then move ~0.24 m per frame, faster than the
300-frame versions): ``forward`` and ``loop`` at 256x144, ``textureless`` at
the issue's 512x288 (at 256x144 its scale drifts to ~3.3 % ATE with the
classical LK frontend; measured, not hidden).  Criteria: one model, every
frame registered, zero breaks, Sim(3) ATE below 2 % of the path length.
"""

from __future__ import annotations

import numpy as np
import pytest

from metrics.align import umeyama
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.colmap_model import model_poses
from wildbench.geometry import camera_centers
from wildbench.progress import null_progress
from wildbench.sequence import Sequence

FRAMES = 100
SIZES = {"forward": (256, 144), "loop": (256, 144), "textureless": (512, 288)}


@pytest.fixture(scope="module")
def render(request):
    try:
        factory = request.getfixturevalue("synth_sequence")
    except pytest.FixtureLookupError:
        pytest.skip("the synth_sequence fixture (synthetic world) is not available")

    def make(preset: str) -> Sequence:
        try:
            return Sequence.load(factory(preset, frames=FRAMES, size=SIZES[preset]))
        except (ImportError, RuntimeError) as exc:  # mitsuba or its LLVM back-end missing
            pytest.skip(f"cannot render the synthetic world: {exc}")

    return make


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["forward", "loop", "textureless"])
def test_synthetic_preset_one_model_low_ate(render, preset, tmp_path):
    seq = render(preset)
    out = WildSlamReconstructor(WildSlamConfig(refine="off")).reconstruct(seq, tmp_path, 0, null_progress)
    assert len(out.reconstructions) == 1 and out.details["breaks"] == [], out.details
    poses = model_poses(out.reconstructions[0], seq)
    assert poses.frame_indices.tolist() == list(range(len(seq)))
    gt = seq.groundtruth()
    C_gt = camera_centers(gt.R, gt.t)
    err = np.linalg.norm(umeyama(poses.centers, C_gt, with_scale=True).apply_points(poses.centers) - C_gt, axis=1)
    path = np.linalg.norm(np.diff(C_gt, axis=0), axis=1).sum()
    ate_pct = 100 * float(np.sqrt(np.mean(err**2))) / path
    print(f"{preset}: ATE {ate_pct:.2f}% of {path:.1f} m")
    assert ate_pct < 2.0, f"{preset}: Sim(3) ATE {ate_pct:.2f}% of the path length"
