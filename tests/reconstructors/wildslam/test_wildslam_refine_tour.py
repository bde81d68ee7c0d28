"""The post-refinement's acceptance, at test size: on the synthetic ``tour`` preset the post-refinement keeps
every frame wildslam registered, and the full bundle adjustment (``refine=ba``) reduces the focal error of the
initial intrinsics.

The init is made measurably off on purpose: the sequence's ``sequence.json`` focal is raised by 8 % (the size
of GLOMAP's error on the first 50 tour frames at 256x144: +6.8 to +7.3 %, measured) and wildslam runs with
``calib=sequence``, so the SLAM poses are estimated with the wrong focal exactly as after a poor
self-calibration, without paying for GLOMAP here.  The true focal is the rendered one.

``refine=triangulate`` holds the SLAM poses fixed: those poses absorbed the focal error (a turn seen with a
too-long focal is estimated as a smaller rotation, which the fixed-pose re-triangulation then confirms), so
that mode cannot correct the focal and is only checked to keep every frame and not to move the focal by more
than 1 % of it; ``refine=ba`` frees the poses and must reduce the error.
"""

from __future__ import annotations

import json
import shutil

import cv2  # noqa: F401  - before pycolmap (see reconstructors.colmap.common)
import pytest

from reconstructors.refine import RefineConfig, refine_reconstruction
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence

FRAMES, SIZE = 100, (256, 144)
FOCAL_FACTOR = 1.08
#: Small but real refinement settings for the 2-core CI (as tests/reconstructors/refine/test_refine.py).
FAST = dict(overlap=10, max_num_features=1024, threads=2)


@pytest.fixture(scope="module")
def tour_off_focal(request, tmp_path_factory):
    """(sequence with an 8 % too long focal in sequence.json, the true focal, wildslam's output on it)."""
    try:
        factory = request.getfixturevalue("synth_sequence")
        rendered = factory("tour", frames=FRAMES, size=SIZE, seed=0, spp=4, fps=10.0)
    except (ImportError, RuntimeError) as exc:  # mitsuba or its LLVM back-end missing
        pytest.skip(f"cannot render the synthetic world: {exc}")
    root = tmp_path_factory.mktemp("tour") / "seq"
    shutil.copytree(rendered, root)
    meta = root / "sequence.json"
    info = json.loads(meta.read_text())
    true_focal = float(info["intrinsics"]["params"][0])
    params = list(info["intrinsics"]["params"])
    params[0], params[1] = params[0] * FOCAL_FACTOR, params[1] * FOCAL_FACTOR  # PINHOLE fx, fy
    info["intrinsics"]["params"] = params
    meta.write_text(json.dumps(info))
    seq = Sequence.load(root)
    # the free-depth VO: with depth_hold=on the held turn frames keep the too-small rotations the long focal
    # gives, and refine=ba then brings the focal error only from 8.0 to 7.2 % (docs/results.md)
    out = WildSlamReconstructor(WildSlamConfig(calib="sequence", refine="off", depth_hold="off")).reconstruct(
        seq, tmp_path_factory.mktemp("slam"), 0, null_progress)
    return seq, true_focal, out


def _check_kept(seq, rec, result):
    before = model_poses(rec, seq).frame_indices.tolist()
    after = model_poses(result.reconstruction, seq).frame_indices.tolist()
    assert result.lost == [] and result.registered_after == result.registered_before == len(before)
    assert after == before


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["triangulate", "ba"])
def test_tour_refinement_keeps_every_frame_and_ba_reduces_the_focal_error(tour_off_focal, mode, tmp_path):
    seq, true_focal, out = tour_off_focal
    assert out.details["calib"]["path"] == "sequence"
    print(f"wildslam: {out.details['registered']}/{len(seq)} registered, models {out.details['frames_per_model']}")
    for k, rec in enumerate(out.reconstructions):
        if rec.num_reg_images() < 10:
            continue
        result = refine_reconstruction(seq, rec, tmp_path / str(k), config=RefineConfig(mode=mode, **FAST), seed=0)
        err_before = abs(result.focal_before - true_focal) / true_focal
        err_after = abs(result.focal_after - true_focal) / true_focal
        print(f"{mode} model {k}: registered {result.registered_before} -> {result.registered_after}, focal error "
              f"{100 * err_before:.2f} % -> {100 * err_after:.2f} %, resection {result.details.get('resection')}, "
              f"stages {[(s.name, round(s.wall_s, 1)) for s in result.stages]}")
        assert err_before == pytest.approx(FOCAL_FACTOR - 1, abs=1e-6)
        _check_kept(seq, rec, result)
        if mode == "ba":
            assert err_after < err_before - 0.01, (err_before, err_after)
        else:
            assert abs(result.focal_after - result.focal_before) / result.focal_before < 0.01
