"""End-to-end and degenerate-input tests of the ``wildslam`` reconstructor (part 1: patch VO)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from reconstructors.base import ReconstructionFailed
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend import ESTIMATORS
from reconstructors.wildslam.frontend.patches import sample_patches, select_patches
from reconstructors.wildslam.graph import Edges, PatchGraph
from reconstructors.wildslam.slam import WildSlamReconstructor
from reconstructors.wildslam.vo import PatchVO
from wildbench.app.execute import execute
from wildbench.core.colmap_model import model_poses
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter
from wildbench.data.tiny import make_tiny_sequence
from tests.helpers.accuracy import ate_pct


def _run(seq: Sequence, tmp_path, **cfg):
    cfg.setdefault("refine", "off")  # the post-refinement has its own tests (test_wildslam_integration)
    return WildSlamReconstructor(WildSlamConfig(**cfg)).reconstruct(seq, tmp_path, 0, null_progress)


@pytest.fixture(scope="module")
def tiny_long(tmp_path_factory) -> Sequence:
    """A longer tiny room walk (60 frames, 160x120): slower motion, more keyframe culling."""
    return make_tiny_sequence(tmp_path_factory.mktemp("tiny_long") / "seq", frames=60, width=160, height=120)


def test_tiny_one_model_all_frames_low_ate(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    out = _run(seq, tmp_path)
    assert len(out.reconstructions) == 1 and out.details["breaks"] == []
    ate, n = ate_pct(out.reconstructions[0], seq)
    assert n == len(seq)
    assert ate < 2.0, f"ATE {ate:.2f}% of path length"
    names = {s.name for s in out.stages}
    assert {"frontend", "ba", "output"} <= names


def test_tiny_long_via_execute(tiny_long, tmp_path):
    result = execute(WildSlamReconstructor(), tiny_long, tmp_path / "run")
    assert result.status == "ok", result.error
    saved = json.loads((tmp_path / "run" / "result.json").read_text())
    assert saved["details"]["models"] == 1 and saved["details"]["breaks"] == []
    assert saved["details"]["keyframes_culled"][0] > 0  # keyframe culling ran
    import pycolmap

    rec = pycolmap.Reconstruction(str(tmp_path / "run" / "models" / "0"))
    ate, n = ate_pct(rec, tiny_long)
    assert n == len(tiny_long) and ate < 2.0, f"ATE {ate:.2f}%"


class _GroundTruthEstimator:
    """A test estimator: the exact reprojection of each patch from ground-truth depth and poses."""

    def __init__(self, seq: Sequence):
        gt = seq.groundtruth()
        self.R, self.t, self.K = gt.R, gt.t, seq.intrinsics.K()
        self.depth = {i: seq.read_depth(i) for i in range(len(seq))}

    def estimate(self, graph: PatchGraph, edges: Edges):
        h = graph.host(edges.patch)
        c = graph.centre[edges.patch]
        z = np.zeros(len(h))
        ij = np.round(c).astype(int)
        for f in np.unique(h):  # a loop over frames
            sel = h == f
            z[sel] = self.depth[int(f)][ij[sel, 1], ij[sel, 0]]
        ray = np.c_[c, np.ones(len(c))] @ np.linalg.inv(self.K).T * z[:, None]
        Xw = np.einsum("nji,nj->ni", self.R[h], ray - self.t[h])
        Xc = np.einsum("nij,nj->ni", self.R[edges.frame], Xw) + self.t[edges.frame]
        uv = Xc[:, :2] / Xc[:, 2:] * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]
        ok = (Xc[:, 2] > 0) & (uv[:, 0] > 0) & (uv[:, 0] < graph.width - 1) & (uv[:, 1] > 0) & (uv[:, 1] < graph.height - 1)
        return uv, ok.astype(float)


def test_estimator_is_pluggable_without_touching_the_backend(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    ESTIMATORS["test-groundtruth"] = lambda cfg: _GroundTruthEstimator(seq)
    try:
        out = _run(seq, tmp_path, estimator="test-groundtruth")
    finally:
        del ESTIMATORS["test-groundtruth"]
    ate, n = ate_pct(out.reconstructions[0], seq)
    assert n == len(seq) and ate < 0.3, f"exact correspondences give ATE {ate:.3f}%"
    assert out.details["estimator"] == "test-groundtruth"


def test_windows_and_graph_invariants(tiny_long):
    cfg = WildSlamConfig()
    from reconstructors.wildslam.frontend import make_estimator

    vo = PatchVO(cfg, tiny_long.intrinsics.K(), tiny_long.width, tiny_long.height, len(tiny_long),
                 make_estimator("klt", cfg))
    for f in range(32):
        vo.step(f, tiny_long.read_image(f, gray=True))
        g = vo.graph
        if not vo.initialized:
            continue
        live = set(g.window(cfg.removal_window))
        assert set(g.host(g.e_patch).tolist()) <= live and set(g.e_frame.tolist()) <= live
        assert (g.host(g.e_patch) != g.e_frame).all() and (g.e_weight > 0).all()
        assert set(g.images) <= live  # images of retired frames are freed
        pb, *_ = vo.window.problem()
        assert pb.free.sum() <= cfg.optimization_window and not pb.free.all()
        assert g.keyframes[0] == 0 and np.allclose(g.R[0], np.eye(3)) and np.allclose(g.t[0], 0)
    frames, R, t = vo.poses()
    assert frames.tolist() == list(range(32))
    assert np.isfinite(R).all() and np.isfinite(t).all()


def test_masked_pixels_never_get_patches(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    image = seq.read_image(0, gray=True)
    keep = np.ones(image.shape, bool)
    keep[:, 40:100] = False
    pts = select_patches(image, 96, border=4, min_distance=5, min_texture=0.05, keep=keep)
    assert len(pts) > 20
    assert not np.any((pts[:, 0] >= 40 - 4) & (pts[:, 0] < 100 + 4))
    cfg = WildSlamConfig()
    recon = WildSlamReconstructor(cfg, mask_provider=lambda i: keep)
    from reconstructors.wildslam.frontend import make_estimator

    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    for f in range(12):
        vo.step(f, seq.read_image(f, gray=True), keep)
    c = vo.graph.centre[vo.graph.patch_valid]
    assert len(c) and not np.any((c[:, 0] >= 40) & (c[:, 0] < 100))
    assert recon.mask_provider is not None


def _write(tmp_path, images, intrinsics=True, name="deg") -> Sequence:
    h, w = images[0].shape[:2]
    intr = Intrinsics.pinhole(fx=0.9 * w, fy=0.9 * w, cx=w / 2, cy=h / 2, width=w, height=h) if intrinsics else None
    with SequenceWriter(tmp_path / name, name=name, source="test", fps=10, width=w, height=h, intrinsics=intr) as wr:
        for i, im in enumerate(images):
            wr.add_frame(timestamp=i / 10, image=im)
    return Sequence.load(tmp_path / name)


def test_static_camera_fails_clearly(tiny_sequence_dir, tmp_path):
    still = Sequence.load(tiny_sequence_dir).read_image(0)
    rng = np.random.default_rng(0)
    frames = [np.clip(still + rng.normal(0, 1.0, still.shape), 0, 255).astype(np.uint8) for _ in range(20)]
    with pytest.raises(ReconstructionFailed, match="did not move enough"):
        _run(_write(tmp_path, frames), tmp_path)


def test_black_frames_fail_clearly(tmp_path):
    with pytest.raises(ReconstructionFailed, match="texture"):
        _run(_write(tmp_path, [np.zeros((120, 160, 3), np.uint8)] * 12), tmp_path)


def test_too_few_frames_and_missing_intrinsics(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    few = [seq.read_image(i) for i in range(5)]
    with pytest.raises(ReconstructionFailed, match="fewer than init_frames"):
        _run(_write(tmp_path, few, name="few"), tmp_path)
    enough = [seq.read_image(i) for i in range(12)]
    with pytest.raises(ReconstructionFailed, match="intrinsics"):  # calib=auto would self-calibrate instead
        _run(_write(tmp_path, enough, intrinsics=False, name="nointr"), tmp_path, calib="sequence")


def test_failure_becomes_a_failed_run_folder(tmp_path):
    seq = _write(tmp_path, [np.zeros((120, 160, 3), np.uint8)] * 12)
    result = execute(WildSlamReconstructor(), seq, tmp_path / "run")
    assert result.status == "failed" and "texture" in result.error


def test_config_rejects_bad_values():
    from wildbench.core.errors import ConfigError

    with pytest.raises(ConfigError):
        WildSlamConfig.from_overrides({"optimization_window": "30", "removal_window": "22"})
    with pytest.raises(ConfigError):
        WildSlamConfig.from_overrides({"patch_size": "4"})
    cfg = WildSlamConfig.from_overrides({"n_patches": "64", "robust_loss": "cauchy"})
    assert cfg.n_patches == 64 and cfg.robust_loss == "cauchy"
    assert all(help_ for _, help_ in WildSlamConfig.field_help().values())


def test_the_lk_iteration_cap_reaches_the_estimator():
    from reconstructors.wildslam.frontend import make_estimator
    from wildbench.core.errors import ConfigError

    cfg = WildSlamConfig.from_overrides({"klt_iterations": "12"})
    assert make_estimator("klt", cfg).o.iterations == 12
    assert make_estimator("klt", WildSlamConfig()).o.iterations == 30
    with pytest.raises(ConfigError, match="klt_iterations"):
        WildSlamConfig.from_overrides({"klt_iterations": "0"})


def test_depth_prior_hook_and_similarity_update(tiny_sequence_dir):
    """Hooks for parts 2 and 3: a per-patch inverse-depth prior enters the BA; a Sim(3) update rescales depths."""
    from reconstructors.wildslam.frontend import make_estimator

    seq = Sequence.load(tiny_sequence_dir)
    cfg = WildSlamConfig()
    vo = PatchVO(cfg, seq.intrinsics.K(), seq.width, seq.height, len(seq), make_estimator("klt", cfg))
    for f in range(12):
        vo.step(f, seq.read_image(f, gray=True))
    assert vo.initialized
    g = vo.graph
    target = g.patch_ids([g.keyframes[-1]])[:5]
    vo.window.depth_prior = lambda graph, ids: (np.full(len(ids), 0.123), np.where(np.isin(ids, target), 1e6, 0.0))
    vo.window.optimize(3, reject=False)
    np.testing.assert_allclose(g.inv_depth[target], 0.123, rtol=1e-3)
    f = g.keyframes[-1]
    before = g.inv_depth[g.patch_ids([f])].copy()
    g.apply_similarity(np.array([f]), g.R[f][None], 2.0 * g.t[f][None], np.array([2.0]))
    np.testing.assert_allclose(g.inv_depth[g.patch_ids([f])], before / 2.0)


def test_single_threaded_blas_restores_setting():
    from reconstructors.wildslam.blas import _controls, single_threaded_blas

    controls = _controls()
    before = [get() for get, _ in controls]
    with single_threaded_blas():
        assert all(get() == 1 for get, _ in controls)
    assert [get() for get, _ in controls] == before


def _one_black_frame(tiny_long, tmp_path, at: int = 16) -> Sequence:
    frames = [tiny_long.read_image(i) for i in range(40)]
    frames[at] = np.zeros_like(frames[at])  # a black frame: nothing can be tracked into it
    return _write(tmp_path, frames, name="gap")


def test_a_lost_frame_is_relocalised_and_the_model_goes_on(tiny_long, tmp_path):
    """relocalize=on (the default): tracking is lost at the black frame, the next frame is posed by PnP
    against the recent keyframes and tracked from there, so one model holds every other frame."""
    seq = _one_black_frame(tiny_long, tmp_path)
    out = _run(seq, tmp_path, merge="off", backward="off")
    assert out.details["models"] == 1 and out.details["breaks"] == [], out.details
    (found,) = out.details["relocalize"]["relocalized"]
    assert found["frame"] == 17 and found["lost_at"] == 16 and found["frames_not_relocalised"] == [16]
    assert found["inliers"] >= 30 and found["inliers"] <= found["correspondences"]
    (only,) = [model_poses(r, seq).frame_indices.tolist() for r in out.reconstructions]
    assert only == [f for f in range(40) if f != 16]
    (lost,) = out.details["unregistered_frames"]
    assert lost["frame"] == 16 and lost["kind"] == "tracking_lost" and "not relocalised" in lost["reason"]
    # the relocalised model keeps its scale: the step across the gap is like its neighbours'
    c = model_poses(out.reconstructions[0], seq).centers
    steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
    assert steps[15] < 4 * np.median(steps), steps[12:20]


def test_tracking_loss_starts_a_new_model_and_says_why(tiny_long, tmp_path):
    seq = _one_black_frame(tiny_long, tmp_path)
    out = _run(seq, tmp_path, merge="off", relocalize="off")
    assert out.details["models"] == 2 and len(out.details["breaks"]) == 1, out.details
    brk = out.details["breaks"][0]
    assert brk["frame"] == 16 and "tracked" in brk["reason"]
    first, second = (model_poses(r, seq).frame_indices.tolist() for r in out.reconstructions)
    assert first == list(range(16))  # the lost frame is in neither model
    assert 16 not in second and second[-1] == 39 and out.details["registered"] == 16 + len(second)
    assert [(u["frame"], u["kind"]) for u in out.details["unregistered_frames"]] == [(16, "tracking_lost")]
    # merge=on (the default): the model after the break sees the places of the one before and joins it
    merged = _run(seq, tmp_path / "merged", relocalize="off")
    assert merged.details["models"] == 1 and merged.details["merges"][0]["via"] == "place recognition"
    (only,) = [model_poses(r, seq).frame_indices.tolist() for r in merged.reconstructions]
    assert only == first + second


def test_patch_grid_spreads_patches_to_weakly_textured_regions():
    """Strong texture on top, weak below: the strongest corners all land on top; the grid gives every cell
    its share, so the bottom half gets patches too, and the budget and the masks still hold."""
    rng = np.random.default_rng(0)
    image = np.empty((144, 256), np.uint8)
    image[:72] = rng.integers(0, 256, (72, 256))  # strong texture
    weak = cv2.GaussianBlur(rng.normal(128, 40, (72, 256)), (0, 0), 1.5)
    image[72:] = np.clip(weak, 0, 255)
    plain = select_patches(image, 96, border=4, min_distance=8, min_texture=0.05)
    spread = select_patches(image, 96, border=4, min_distance=8, min_texture=0.05, grid=(8, 3))
    assert len(plain) == len(spread) == 96
    assert np.mean(plain[:, 1] >= 72) < 0.05
    assert np.mean(spread[:, 1] >= 72) > 0.25
    assert len(np.unique(spread, axis=0)) == 96
    keep = np.ones(image.shape, bool)
    keep[96:] = False
    masked = select_patches(image, 96, border=4, min_distance=8, min_texture=0.05, keep=keep, grid=(8, 3))
    assert len(masked) <= 96 and not np.any(masked[:, 1] >= 96 - 4)


def test_a_track_lost_for_more_than_klt_max_gap_frames_is_not_tracked_again():
    """``klt_max_gap``: a patch missed in more of the graph's frames than the gap since its last measured
    position gets no new forward edge and costs no LK call; frames culled from the graph do not count."""
    from reconstructors.wildslam.frontend import make_estimator

    rng = np.random.default_rng(0)
    W, H, N = 96, 72, 4
    image = cv2.GaussianBlur((rng.random((H, W)) * 255).astype(np.uint8), (0, 0), 1.5)
    graph = PatchGraph(n_frames=8, n_patches=N, patch_size=3, appearance_size=7, K=np.diag([80.0, 80.0, 1.0]),
                       width=W, height=H)
    centres = np.array([[30.0, 30.0], [60.0, 30.0], [30.0, 50.0], [60.0, 50.0]])
    snippet = sample_patches(image, centres, 7)
    for f in range(6):
        graph.add_frame(f, np.eye(3), np.zeros(3), image, centres, 1.0, snippet)
    graph.poses_valid = True
    # patch 0 (host 0) was last measured in frame 1, patch 1 (host 0) in frame 4; both are asked into frame 5
    graph.add_edges(Edges(patch=np.array([0, 1]), frame=np.array([1, 4])), centres[:2], np.ones(2))
    asked = Edges(patch=np.array([0, 1]), frame=np.array([5, 5]))

    def tracked(gap: int) -> tuple[np.ndarray, int]:
        estimator = make_estimator("klt", WildSlamConfig(klt_max_gap=gap))
        _, weights = estimator.estimate(graph, asked)
        return weights > 0, estimator.calls

    ok, calls = tracked(0)  # no limit: both tracked, one LK pair each (forward and back)
    assert ok.all() and calls == 4
    ok, calls = tracked(2)  # patch 0 missed frames 2, 3 and 4
    assert ok.tolist() == [False, True] and calls == 2
    assert tracked(3)[0].all()
    graph.remove_keyframe(3)  # culled: patch 0 has missed frames 2 and 4 only
    assert tracked(2)[0].all()
    with pytest.raises(ValueError, match="klt_max_gap"):
        WildSlamConfig(klt_max_gap=-1)


def test_a_lost_track_is_tried_again_after_doubling_gaps_with_klt_lost_retry_doubling():
    """``klt_lost_retry=doubling``: a forward edge is tracked when its patch missed 0, 1, 3, 7, ... of the
    graph's frames since its last measured position (1, 2, 4, 8, ... frames before the target), and never
    costs an LK call otherwise; edges backward in time are always tracked."""
    from reconstructors.wildslam.frontend import make_estimator

    rng = np.random.default_rng(0)
    W, H, N = 96, 72, 6
    image = cv2.GaussianBlur((rng.random((H, W)) * 255).astype(np.uint8), (0, 0), 1.5)
    graph = PatchGraph(n_frames=10, n_patches=N, patch_size=3, appearance_size=7, K=np.diag([80.0, 80.0, 1.0]),
                       width=W, height=H)
    centres = np.array([[20.0, 25.0], [45.0, 25.0], [70.0, 25.0], [20.0, 50.0], [45.0, 50.0], [70.0, 50.0]])
    snippet = sample_patches(image, centres, 7)
    for f in range(10):
        graph.add_frame(f, np.eye(3), np.zeros(3), image, centres, 1.0, snippet)
    graph.poses_valid = True
    # patches 0-4 (host 0) were last measured in frames 8, 7, 6, 5 and 1, so into frame 9 they missed 0, 1,
    # 2, 3 and 7 frames; patch 9 * N (host 9) is asked backward into frame 2
    graph.add_edges(Edges(patch=np.arange(5), frame=np.array([8, 7, 6, 5, 1])), centres[:5], np.ones(5))
    asked = Edges(patch=np.array([0, 1, 2, 3, 4, 9 * N]), frame=np.array([9, 9, 9, 9, 9, 2]))

    def tracked(retry: str) -> tuple[list[bool], int]:
        estimator = make_estimator("klt", WildSlamConfig(klt_lost_retry=retry))
        _, weights = estimator.estimate(graph, asked)
        return (weights > 0).tolist(), estimator.calls

    assert tracked("every") == ([True] * 6, 2 * 6)  # one LK pair (forward and back) per frame pair
    assert tracked("doubling") == ([True, True, False, True, True, True], 2 * 5)
    graph.remove_keyframe(3)  # culled frames do not count: patch 4 has now missed 6 frames
    assert tracked("doubling") == ([True, True, False, True, False, True], 2 * 4)


def test_the_backward_check_runs_only_on_the_tracks_the_forward_call_kept():
    """The forward-backward check tracks back only the points the forward LK kept inside the image; the accepted
    tracks and their errors are what a backward call over every point gives, and a pair whose forward call keeps
    nothing costs one call."""
    from reconstructors.wildslam.frontend.klt import KLTEstimator

    rng = np.random.default_rng(1)
    a = cv2.GaussianBlur((rng.random((72, 96)) * 255).astype(np.uint8), (0, 0), 1.5)
    b = np.ascontiguousarray(np.roll(a, 3, axis=1))  # the content moves 3 px right
    pts = np.array([[20.0, 20.0], [40.0, 30.0], [60.0, 50.0], [92.5, 30.0], [94.0, 60.0]])  # the last two leave
    inside = lambda p, m: (p[:, 0] >= m) & (p[:, 0] <= 95 - m) & (p[:, 1] >= m) & (p[:, 1] <= 71 - m)
    est = KLTEstimator()
    fwd, fb, ok = est._track(a, b, pts, pts + [3.0, 0.0], inside)
    assert est.calls == 2 and ok[:3].all() and not ok[3:].any() and np.isinf(fb[3:]).all()
    full_back, ok_b = est._lk(b, a, fwd, pts, est.o.levels)  # the backward call over every point
    np.testing.assert_array_equal(fb[:3], np.linalg.norm(full_back - pts, axis=1)[:3])
    est.calls = 0
    est._track(a, b, pts[3:], pts[3:] + [3.0, 0.0], inside)
    assert est.calls == 1
