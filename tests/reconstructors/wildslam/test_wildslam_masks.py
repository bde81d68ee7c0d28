"""The masks' acceptance, at test size: on the synthetic ``crowd`` preset with masks on, no patch wildslam
samples lies on a dynamic object (pedestrian, rider, vehicle, animal) or on sky.

Every patch that enters wildslam's patch graph is recorded through :meth:`PatchGraph.add_frame` (a wrapper
set by monkeypatch: ``slam.py`` is not touched) and checked against the sequence's ground-truth labels
(``semantics/``) and instance ids (``instances/``) of its host frame: the patch's ``p x p`` pixel grid and its
appearance snippet (the pixels the frontend reads), not only the centre.  The same run with ``mask=off`` must
put patches on dynamic objects, or the check above would prove nothing.

The ATE comparison of masks on/off is measured at a realistic size (2026-12-13, Sim(3) ATE in % of the path,
one model and no break in every run): 300 frames 256x144, seeds 0/1/2: masks on 0.23-0.32 / 0.68 / 0.42 %,
off 1.19 / 3.30 / 1.15 %; 100 frames 512x288: on 0.10 %, off 0.17 %.  With masks off 19 % of the patches at
300 frames touch a masked class (5.3-5.5k of 27-28k: 4.6-4.7k pedestrians, 0.5-0.7k vehicles, 0.2-0.4k sky;
52-54 distinct dynamic objects) and 14-18 % of the edges start on one; with masks on none.  At this test
size (100 frames 256x144) the ATE difference is not robust (seed 0: on 0.39 %, off 0.48 %; seed 1: on 0.24 %,
off 0.18 %), so it is not asserted; the masks-on run must register more than 80 % of the frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from reconstructors.wildslam import graph as graph_module
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.labels import DEFAULT_MASKED_CLASSES, LABEL_IDS
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence

FRAMES, SIZE = 100, (256, 144)
DYNAMIC = ("pedestrian", "rider", "vehicle", "animal")


@pytest.fixture(scope="module")
def crowd(request) -> Sequence:
    try:
        factory = request.getfixturevalue("synth_sequence")
        return Sequence.load(factory("crowd", frames=FRAMES, size=SIZE, seed=0, spp=4, fps=10.0))
    except (ImportError, RuntimeError) as exc:  # mitsuba or its LLVM back-end missing
        pytest.skip(f"cannot render the synthetic world: {exc}")


def run_recording(seq: Sequence, tmp_path, monkeypatch, **cfg):
    """Run wildslam on ``seq``; returns (output, [(frame, centres (K, 2))] of every patch set added to the
    graph, number of edges added whose source patch lies on a masked class)."""
    added: list[tuple[int, np.ndarray]] = []
    on_masked: dict[int, set[int]] = {}  # id(graph) -> global ids of patches on masked-class pixels
    edges = {"on_masked": 0, "total": 0}
    original_add_frame = graph_module.PatchGraph.add_frame
    original_add_edges = graph_module.PatchGraph.add_edges
    masked_ids = np.array([LABEL_IDS[c] for c in DEFAULT_MASKED_CLASSES])

    def add_frame(self, f, R, t, image, centres, inv_depth, appearance, mask=None):
        centres = np.asarray(centres, dtype=np.float64).copy()
        added.append((int(f), centres))
        labels = seq.read_semantics(int(f))
        bad = np.isin(labels, masked_ids)
        hit = [k for k, c in enumerate(centres) if bad[_footprint(c, self.patch_size, labels.shape)].any()]
        on_masked.setdefault(id(self), set()).update(int(f) * self.n_patches + k for k in hit)
        return original_add_frame(self, f, R, t, image, centres, inv_depth, appearance, mask)

    def add_edges(self, e, target, weight):
        bad = on_masked.get(id(self), set())
        edges["total"] += len(e)
        edges["on_masked"] += int(sum(int(p) in bad for p in np.asarray(e.patch)))
        return original_add_edges(self, e, target, weight)

    monkeypatch.setattr(graph_module.PatchGraph, "add_frame", add_frame)
    monkeypatch.setattr(graph_module.PatchGraph, "add_edges", add_edges)
    cfg.setdefault("refine", "off")
    out = WildSlamReconstructor(WildSlamConfig(**cfg)).reconstruct(seq, tmp_path, 0, null_progress)
    monkeypatch.undo()
    return out, added, edges


def _footprint(centre: np.ndarray, size: int, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of every pixel a ``size x size`` grid around ``centre`` reads (bilinear: floor and ceil)."""
    r = (size - 1) / 2.0
    xs = centre[0] + np.arange(size) - r
    ys = centre[1] + np.arange(size) - r
    xi = np.unique(np.clip(np.concatenate([np.floor(xs), np.ceil(xs)]).astype(int), 0, shape[1] - 1))
    yi = np.unique(np.clip(np.concatenate([np.floor(ys), np.ceil(ys)]).astype(int), 0, shape[0] - 1))
    return np.ix_(yi, xi)


def classify(seq: Sequence, added: list[tuple[int, np.ndarray]], size: int) -> dict[str, object]:
    """Counts of recorded patches whose ``size x size`` footprint touches each masked class, and the
    distinct dynamic instances (frame-independent instance ids) they touch."""
    counts = {c: 0 for c in DEFAULT_MASKED_CLASSES}
    dynamic_ids = np.array([LABEL_IDS[c] for c in DYNAMIC])
    any_masked, total, instances = 0, 0, set()
    for f, centres in added:
        labels, inst = seq.read_semantics(f), seq.read_instances(f)
        for c in centres:
            total += 1
            window = _footprint(c, size, labels.shape)
            lab = labels[window]
            hit = False
            for name in DEFAULT_MASKED_CLASSES:
                if np.any(lab == LABEL_IDS[name]):
                    counts[name] += 1
                    hit = True
            any_masked += hit
            dyn = np.isin(lab, dynamic_ids)
            instances.update(int(i) for i in np.unique(inst[window][dyn]) if i > 0)
    return {"total": total, "masked": any_masked, "per_class": counts, "dynamic_instances": len(instances)}


@pytest.mark.slow
def test_crowd_masks_keep_patches_off_dynamic_objects_and_sky(crowd, tmp_path, monkeypatch):
    seq = crowd
    assert seq.has("semantics") and seq.has("instances")
    cfg = WildSlamConfig()
    # the crowd has people and vehicles in view: a good share of frames shows them
    dyn = np.array([LABEL_IDS[c] for c in DYNAMIC])
    frac = np.array([np.isin(seq.read_semantics(f), dyn).mean() for f in range(0, len(seq), 5)])
    assert (frac > 0.01).mean() > 0.3, frac

    on, added_on, edges_on = run_recording(seq, tmp_path / "on", monkeypatch, mask="oracle")
    off, added_off, edges_off = run_recording(seq, tmp_path / "off", monkeypatch, mask="off")
    assert on.details["priors"]["mask"]["mask"] == "oracle" and off.details["priors"]["mask"]["mask"] == "off"
    assert on.details["models"] >= 1 and on.details["registered"] > 0.8 * len(seq), on.details
    stats = {}
    for name, added in (("on", added_on), ("off", added_off)):
        stats[name] = {"grid": classify(seq, added, cfg.patch_size),
                       "snippet": classify(seq, added, cfg.appearance_size)}
    stats["on"]["edges"], stats["off"]["edges"] = edges_on, edges_off
    print(stats)
    assert stats["on"]["grid"]["total"] > 1000
    # masks on: no pixel of any patch (nor of its appearance snippet) on a dynamic object or sky
    assert stats["on"]["grid"]["masked"] == 0, stats["on"]
    assert stats["on"]["snippet"]["masked"] == 0, stats["on"]
    assert edges_on["on_masked"] == 0
    # masks off on the same frames: patches do land on people/vehicles, and get tracked (the check is not vacuous)
    off_grid = stats["off"]["grid"]
    dynamic_off = sum(off_grid["per_class"][c] for c in DYNAMIC)
    assert dynamic_off > 50 and off_grid["dynamic_instances"] >= 3, stats["off"]
    assert edges_off["on_masked"] > 100, edges_off


def test_calib_from_images_gets_a_mask_provider(crowd, tmp_path, monkeypatch):
    """With masks on, ``calib=images`` must give the self-calibration a MaskProvider (it calls ``keep_mask``)."""
    import reconstructors.wildslam.slam as slam

    seen = {}

    class Stop(Exception):
        pass

    def capture(sequence, workdir, mode="auto", *, mask_provider=None, **kwargs):
        seen["provider"] = mask_provider
        raise Stop

    monkeypatch.setattr(slam, "resolve_intrinsics", capture)
    with pytest.raises(Stop):
        WildSlamReconstructor(WildSlamConfig(calib="images", mask="oracle", refine="off")).reconstruct(
            crowd, tmp_path, 0, null_progress)
    provider = seen["provider"]
    assert provider is not None and hasattr(provider, "keep_mask"), provider
    assert provider.keep_mask(0).shape == (crowd.height, crowd.width)
    # it is the run's mask cache: the VO reads the self-calibration's frames' masks instead of computing them
    assert (tmp_path / "mask_cache" / "000000.png").is_file()
