"""wildslam with the building blocks of issues 7 and 8 wired in: priors, calibration, refinement, depth BA, loops.

Small runs on the tiny room (32 frames, 160x120); the acceptance checks of the issues need longer sequences.
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from reconstructors.base import ReconstructionFailed
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
from wildbench.core.timing import StageTiming


def _run(seq: Sequence, tmp_path, **cfg):
    cfg.setdefault("refine", "off")  # the product default is triangulate; only the refine tests pay for it
    return WildSlamReconstructor(WildSlamConfig(**cfg)).reconstruct(seq, tmp_path, 0, null_progress)


def _ate_pct(rec, seq: Sequence) -> float:
    from tests.helpers.accuracy import ate_pct as ate

    return ate(rec, seq)[0]


def test_priors_and_calib_are_recorded(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    out = _run(seq, tmp_path)
    d = out.details
    assert d["priors"]["synthetic"] is True
    assert d["priors"]["requested"] == {"mask": "auto", "depth": "auto"}
    # defaults are what a real video would have: the tiny room's depth/ is not used, masks are the classical ones
    assert d["priors"]["depth"] == {"depth": "off"} and d["priors"]["input"] == "monocular"
    assert d["priors"]["mask"]["mask"] == "classical"
    assert d["calib"]["path"] == "sequence"  # known intrinsics skip the self-calibration
    assert d["skipped_frames"] == []


def test_all_masked_frame_is_skipped_with_a_warning(tiny_copy, tmp_path):
    seq = Sequence.load(tiny_copy)
    folder = tmp_path / "masks"
    folder.mkdir()
    for i, frame in enumerate(seq.frames):
        keep = np.full((seq.height, seq.width), 0 if i == 20 else 255, np.uint8)
        cv2.imwrite(str(folder / f"{frame.stem}.png"), keep)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = _run(seq, tmp_path, mask="file", mask_folder=str(folder), depth="off")
    assert [s["frame"] for s in out.details["skipped_frames"]] == [20]
    assert any("skipping" in str(w.message) for w in caught)
    assert out.details["registered"] == len(seq) - 1
    assert out.details["priors"]["mask"]["mask"] == "file"


def test_calib_sequence_without_intrinsics_fails_clearly(tiny_copy, tmp_path):
    import json

    meta = tiny_copy / "sequence.json"
    info = json.loads(meta.read_text())
    info["intrinsics"] = None
    meta.write_text(json.dumps(info))
    seq = Sequence.load(tiny_copy)
    assert seq.intrinsics is None
    with pytest.raises(ReconstructionFailed, match="intrinsics"):
        _run(seq, tmp_path, calib="sequence")


def test_refine_triangulate_is_recorded_and_keeps_frames(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    out = _run(seq, tmp_path, depth="off", refine="triangulate")
    r = out.details["refine"]
    assert r["mode"] == "triangulate" and len(r["models"]) == out.details["models"]
    model = r["models"][0]
    assert model["refined"] is True and model["registered_after"] == model["registered_before"] - model["n_lost"]
    assert r["lost_frames"] == [f["frame_index"] for f in model["lost"]]
    # known intrinsics (calib path sequence) are held by default (refine_focal=auto)
    assert r["refine_focal"] is False and model["focal_after"] == model["focal_before"] == seq.intrinsics.focal
    assert out.details["registered"] == sum(m["registered_after"] for m in r["models"])
    assert any(s.name.startswith("refine/") for s in out.stages)
    # the pairs run over the VO's keyframes; the other frames only meet their nearest keyframes
    roles = model["details"]["frames"]
    assert roles["mode"] == "keyframes" and roles["keyframes"] == out.details["keyframes"][0]
    assert roles["keyframes"] + roles["others"] == model["registered_before"]
    # the keyframes' SIFT is the loop closer's (every keyframe was described by the end of the model)
    features = model["details"]["features"]
    assert features["source"] == "reuse" and features["colmap_extracted"] == 0
    assert features["reused_keyframes"] == roles["keyframes"]
    # refine_focal=on refines them anyway
    freed = _run(seq, tmp_path / "on", depth="off", refine="triangulate", refine_focal="on").details["refine"]
    assert freed["refine_focal"] is True
    focal = freed["models"][0]["focal_after"]
    assert focal != seq.intrinsics.focal and abs(focal - seq.intrinsics.focal) / seq.intrinsics.focal < 0.03


def test_refine_without_loop_closure_extracts_its_own_features(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    out = _run(seq, tmp_path, depth="off", refine="triangulate", loop="off")
    model = out.details["refine"]["models"][0]
    assert model["details"]["features"] == {"source": "colmap", "colmap_extracted": model["registered_before"]}
    assert model["registered_after"] == len(seq)


def test_refine_failure_keeps_the_unrefined_model(tiny_sequence_dir, tmp_path, monkeypatch):
    import reconstructors.wildslam.slam as slam

    def fail(*args, **kwargs):
        raise ReconstructionFailed("nothing could be triangulated",
                                   stages=[StageTiming(name="extract", wall_s=1.5, cpu_s=1.25)])

    monkeypatch.setattr(slam, "refine_reconstruction", fail)
    seq = Sequence.load(tiny_sequence_dir)
    out = _run(seq, tmp_path, depth="off", refine="triangulate")
    model = out.details["refine"]["models"][0]
    assert model["refined"] is False and "nothing could be triangulated" in model["reason"]
    assert out.details["registered"] == len(seq)
    # what the failed refinement cost stays in the run's timings
    (extract,) = [s for s in out.stages if s.name == "refine/extract"]
    assert extract.cpu_s == 1.25 and extract.wall_s == 1.5


def test_depth_prior_on_the_tiny_room(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    off = _run(seq, tmp_path / "off", depth="off")
    assert off.details["depth_prior"]["used"] is False and off.details["depth_prior"]["patches_with_prior"] == [0]
    on = _run(seq, tmp_path / "on", depth="oracle")  # learned-like corruption: 10% noise, 25% scale error
    dp = on.details["depth_prior"]
    assert dp["used"] is True and dp["weight"] == 2.0
    assert dp["frames_aligned"][0] >= len(seq) // 2 and dp["patches_with_prior"][0] > 0
    assert on.details["models"] == 1 and on.details["registered"] == len(seq)
    assert _ate_pct(on.reconstructions[0], seq) < 2.0


def test_depth_prior_initialises_and_pulls_patch_depths(tiny_sequence_dir):
    """With exact depth, patches of a frame added after initialisation start at the aligned prior."""
    from reconstructors.priors.scale import sample_depth
    from reconstructors.wildslam.frontend import make_estimator
    from reconstructors.wildslam.vo import PatchVO

    seq = Sequence.load(tiny_sequence_dir)
    cfg = WildSlamConfig(depth_weight=0.0)
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    vo.enable_depth_prior()
    assert vo.window.depth_prior is None  # mu = 0: initialisation only
    f = 0
    while not vo.initialized:
        vo.step(f, seq.read_image(f, gray=True), None, seq.read_depth(f))
        f += 1
    assert vo.depth_state.alpha  # frames kept before initialisation were aligned after it
    D = seq.read_depth(f)
    vo.step(f, seq.read_image(f, gray=True), None, D)
    ids = vo.graph.patch_ids([f])
    has = vo.depth_state.has[ids]
    assert has.mean() > 0.9 and f in vo.depth_state.alpha
    z = 1.0 / vo.depth_state.inv[ids[has]]
    np.testing.assert_allclose(z, vo.depth_state.alpha[f] * sample_depth(D, vo.graph.centre[ids[has]], pixel_centre=0.0),
                               rtol=1e-9)


@pytest.fixture(scope="module")
def tiny_long(tmp_path_factory) -> Sequence:
    from wildbench.data.tiny import make_tiny_sequence

    return make_tiny_sequence(tmp_path_factory.mktemp("tiny_long_int") / "seq", frames=60, width=160, height=120)


def test_loop_off_and_on_run_and_are_recorded(tiny_long, tmp_path):
    off = _run(tiny_long, tmp_path / "off", loop="off", depth="off")
    assert off.details["loops"]["enabled"] is False and off.details["loops"]["models"] == []
    on = _run(tiny_long, tmp_path / "on", loop="on", depth="oracle", loop_skip=15, loop_vocab_frames=10)
    loops = on.details["loops"]
    assert loops["enabled"] is True and len(loops["models"]) == on.details["models"] == 1
    m = loops["models"][0]
    assert m["vocabulary"]["fitted"] and m["described"] >= 10
    assert loops["accepted"] == len(m["accepted"]) and loops["rejected"] == len(m["rejected"])
    assert on.details["registered"] == len(tiny_long)
    assert _ate_pct(on.reconstructions[0], tiny_long) < 2.0


def _vo_over(seq: Sequence):
    """A default :class:`PatchVO` that has seen every frame of ``seq`` (no masks, no depth)."""
    from reconstructors.wildslam.frontend import make_estimator
    from reconstructors.wildslam.vo import PatchVO

    cfg = WildSlamConfig()
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    for f in range(len(seq)):
        vo.step(f, seq.read_image(f, gray=True))
    return vo


def test_loop_pgo_with_a_consistent_edge_changes_nothing(tiny_sequence_dir):
    """A loop edge equal to the current relative pose: the PGO and the pose/depth update are a no-op."""
    from reconstructors.loop.pgo import relative
    from reconstructors.loop.sim3 import Sim3
    from reconstructors.wildslam.loops import LoopCloser

    vo = _vo_over(Sequence.load(tiny_sequence_dir))
    g = vo.graph
    closer = LoopCloser(vo.cfg, vo.graph, vo.map_moved)
    q, m = g.keyframes[-1], g.keyframes[0]
    poses = Sim3.from_se3(g.R[[q, m]], g.t[[q, m]])
    closer.edges.append((q, m, relative(poses, np.array([0]), np.array([1]))))
    frames0, R0, t0 = g.all_poses()
    inv0 = g.inv_depth.copy()
    closer._optimize()
    frames1, R1, t1 = g.all_poses()
    np.testing.assert_array_equal(frames0, frames1)
    np.testing.assert_allclose(R1, R0, atol=1e-6)
    np.testing.assert_allclose(t1, t0, atol=1e-6)
    np.testing.assert_allclose(g.inv_depth, inv0, rtol=1e-6)
    assert closer.pgo and closer.pgo[0]["loop_edges"] == 1


def test_loop_pgo_scale_update_is_consistent(tiny_sequence_dir):
    """A loop edge asking for a different scale: poses become (R, t/s), depths of frame i times 1/s_i, and the
    patches still reproject where they did before into their own frames' neighbours (local consistency)."""
    from reconstructors.loop.pgo import relative
    from reconstructors.loop.sim3 import Sim3
    from reconstructors.wildslam.loops import LoopCloser

    vo = _vo_over(Sequence.load(tiny_sequence_dir))
    g = vo.graph
    q, m = g.keyframes[-1], g.keyframes[0]
    poses = Sim3.from_se3(g.R[[q, m]], g.t[[q, m]])
    D = relative(poses, np.array([0]), np.array([1]))
    D = Sim3(s=D.s * 1.5, R=D.R, t=D.t * 1.5)  # the match side looks 1.5x bigger
    closer = LoopCloser(vo.cfg, vo.graph, vo.map_moved)
    closer.edges.append((q, m, D))
    ok = g.e_weight > 0
    uv0, _ = g.reproject(g.e_patch[ok], g.e_frame[ok])
    closer._optimize()
    uv1, _ = g.reproject(g.e_patch[ok], g.e_frame[ok])
    assert closer.pgo[0]["scale_range"][1] / closer.pgo[0]["scale_range"][0] > 1.2
    # edges between neighbouring keyframes reproject almost as before: the correction is spread smoothly
    assert np.median(np.linalg.norm(uv1 - uv0, axis=1)) < 1.0


@pytest.mark.parametrize("calib,has_intrinsics,mode", [("auto", True, "sequence"), ("auto", False, "auto"),
                                                        ("images", True, "auto"), ("sequence", True, "sequence")])
def test_calib_rule(tiny_sequence_dir, tmp_path, monkeypatch, calib, has_intrinsics, mode):
    """calib=auto: known intrinsics skip the self-calibration; images forces it (resolve_intrinsics' auto)."""
    import reconstructors.wildslam.slam as slam
    from reconstructors.calib import CalibResult

    seq = Sequence.load(tiny_sequence_dir)
    asked = {}

    def fake(sequence, workdir, mode="auto", **kw):
        asked["mode"] = mode
        return CalibResult(intrinsics=seq.intrinsics, path="sequence" if mode == "sequence" else "glomap",
                           reason="test")

    monkeypatch.setattr(slam, "resolve_intrinsics", fake)
    if not has_intrinsics:
        monkeypatch.setattr(type(seq), "intrinsics", property(lambda self: None))
    recon = WildSlamReconstructor(WildSlamConfig(calib=calib))
    recon._calibrate(seq, tmp_path, 0, null_progress, None)
    assert asked["mode"] == mode


@pytest.mark.parametrize("calib", ["auto", "sequence", "images"])
def test_intrinsics_key_wins_over_every_calib_mode(tiny_sequence_dir, tmp_path, calib):
    """``--set intrinsics=`` (known intrinsics from the sequence or --set skip the self-calibration)."""
    seq = Sequence.load(tiny_sequence_dir)
    recon = WildSlamReconstructor(WildSlamConfig.from_overrides({"calib": calib, "intrinsics": "100"}))
    res = recon._calibrate(seq, tmp_path, 0, null_progress, None)
    assert res.path == "given"
    assert res.intrinsics.params == (100.0, 100.0, seq.width / 2, seq.height / 2)
    full = WildSlamReconstructor(WildSlamConfig(intrinsics="90, 95, 80.5, 60"))._calibrate(
        seq, tmp_path, 0, null_progress, None)
    assert full.intrinsics.params == (90.0, 95.0, 80.5, 60.0)
    for bad in ("abc", "1,2,3", "-5"):
        with pytest.raises(ReconstructionFailed, match="intrinsics="):
            WildSlamReconstructor(WildSlamConfig(intrinsics=bad))._calibrate(seq, tmp_path, 0, null_progress, None)


@pytest.mark.parametrize("with_depth", [True, False])
def test_loop_candidate_is_verified_and_recorded(tiny_sequence_dir, with_depth):
    """The verification path of a (forced) candidate: depth from the prior or from interpolated patch depths."""
    from reconstructors.loop.detect import LoopCandidate
    from reconstructors.wildslam.frontend import make_estimator
    from reconstructors.wildslam.loops import LoopCloser
    from reconstructors.wildslam.vo import PatchVO

    seq = Sequence.load(tiny_sequence_dir)
    # neighbours are no revisit: switch off the revisit and VO-consistency gates to reach the verification path
    cfg = WildSlamConfig(loop_vocab_frames=5, loop_max_baseline=float("inf"), loop_max_correction=float("inf"))
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    if with_depth:
        vo.enable_depth_prior()
    closer = LoopCloser(vo.cfg, vo.graph, vo.map_moved)
    for f in range(len(seq)):
        image, depth = seq.read_image(f, gray=True), seq.read_depth(f) if with_depth else None
        if vo.step(f, image, None, depth):
            closer.after_step(f, image, depth)
    assert closer.fitted and len(closer.detector) > 5
    kf = [k for k in vo.graph.keyframes if k <= closer._described]
    q, m = kf[-1], kf[-3]  # neighbours: the same place seen twice, so the check should pass
    closer._close(LoopCandidate(query_frame=q, match_frame=m, score=1.0, support=((q, m),)))
    records = closer.accepted + closer.rejected
    assert len(records) == 1 and records[0]["depth"] == (["prior"] * 2 if with_depth else ["patches"] * 2)
    assert closer.accepted, closer.rejected  # 50/53 (prior) and 32/51 (patches) inliers when written
    assert closer.pgo and closer.pgo[0]["loop_edges"] == 1 and closer.pgo[0]["converged"]
    assert 0.9 < closer.accepted[0]["scale"] < 1.1  # neighbours: about the same scale (0.97, 0.98 measured)


def test_depth_start_without_a_prior_fails_clearly(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    with pytest.raises(ReconstructionFailed, match="init=depth needs a depth prior"):
        _run(seq, tmp_path, init="depth", depth="off")


def test_init_auto_starts_from_the_depth_prior_when_there_is_one(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    # a depth prior only when asked for (defaults have none): the simulated one from the tiny room's depth/
    start = _run(seq, tmp_path / "auto", depth="oracle").details["init"][0]
    assert (start["method"], start["note"], start["start_frame"]) == ("depth", "", 0)
    assert _run(seq, tmp_path / "default").details["init"][0]["method"] == "two_view"
    assert _run(seq, tmp_path / "off", depth="off").details["init"][0]["method"] == "two_view"
    assert _run(seq, tmp_path / "two", init="two_view").details["init"][0]["method"] == "two_view"


def test_a_frame_whose_tracks_fade_is_kept_before_initialisation(tiny_sequence_dir, tmp_path):
    """Before initialisation a frame with too little flow is normally dropped; one into which under
    ``init_keep_tracked`` of the last kept frame's patches still track is kept anyway (else the next frame
    may lose tracking): with a flow threshold no frame reaches, only that rule lets the model start."""
    seq = Sequence.load(tiny_sequence_dir)
    cfg = {"init_motion_px": 1000.0, "init_frames": 4}
    out = _run(seq, tmp_path / "keep", **cfg)
    assert out.details["models"] == 1 and out.details["registered"] == len(seq)
    assert 0 < out.details["frames_dropped_before_init"][0] < len(seq) - 4
    with pytest.raises(ReconstructionFailed, match="did not move enough"):
        _run(seq, tmp_path / "flow_only", init_keep_tracked=0.0, **cfg)
    with pytest.raises(ValueError, match="init_keep_tracked"):
        WildSlamConfig(init_keep_tracked=1.0)
