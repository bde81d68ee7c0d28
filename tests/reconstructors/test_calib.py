"""Intrinsics initialisation: frame selection, GLOMAP focal accuracy, fallbacks, known intrinsics."""

from __future__ import annotations

import json
import shutil
import types

import numpy as np
import pytest

from reconstructors.calib import (
    CalibConfig,
    fov_prior_intrinsics,
    initialise_intrinsics,
    resolve_intrinsics,
    select_init_frames,
    sharpness,
)
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Intrinsics, Sequence

#: Focal accuracy the self-calibration must reach.
MAX_FOCAL_ERROR = 0.03


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Sequence:
    """The tiny textured room at 320x240 with 40 frames (f = 288 px): enough parallax for SfM."""
    from wildbench.data.tiny import make_tiny_sequence

    return make_tiny_sequence(tmp_path_factory.mktemp("room") / "room", frames=40, width=320, height=240)


def _focal_error(result, truth: float) -> float:
    return abs(result.intrinsics.focal - truth) / truth


@pytest.mark.slow
def test_glomap_focal_within_3_percent_on_the_room(room, tmp_path):
    result = initialise_intrinsics(room, tmp_path, CalibConfig(n_init=30, mappers=("glomap",)), seed=0)
    truth = room.intrinsics.focal
    err = _focal_error(result, truth)
    print(f"calib room 320x240: path {result.path}, focal {result.intrinsics.focal:.2f} vs {truth:.2f} "
          f"({100 * err:.2f}%), {len(result.frames)} frames, {result.wall_s:.1f} s")
    assert result.path == "glomap", result.reason
    assert err < MAX_FOCAL_ERROR
    assert result.intrinsics.model == "SIMPLE_PINHOLE"
    assert result.intrinsics.params[1:3] == (160.0, 120.0)  # principal point fixed at the centre
    assert result.n_registered >= 0.5 * len(result.frames)
    record = json.loads(json.dumps(result.to_dict()))
    assert record["path"] == "glomap" and record["attempts"][0]["ok"]
    assert set(record["attempts"][0]["registered"]) <= set(result.frames)
    assert len(record["attempts"][0]["registered"]) == result.n_registered
    assert {s["name"] for s in record["stages"]} >= {"calib.select", "calib.features", "calib.glomap"}


def test_a_frame_whose_mask_keeps_nothing_costs_only_its_own_features(room, tmp_path):
    """A selected frame that its mask leaves unusable is mapped without features; the others calibrate."""
    import cv2

    from reconstructors.priors.errors import FrameUnusable
    from wildbench.core.colmap_model import image_name

    config = CalibConfig(n_init=30, mappers=("glomap",))
    frames, _ = select_init_frames(room, config)
    bad = frames[len(frames) // 2]

    class OneUnusableFrame:
        def keep_mask(self, index, image=None):
            if index == bad:
                raise FrameUnusable(index, "keeps no pixel")
            return np.ones((room.height, room.width), bool)

    result = initialise_intrinsics(room, tmp_path, config, seed=0, mask_provider=OneUnusableFrame())
    assert result.path == "glomap", result.reason
    assert _focal_error(result, room.intrinsics.focal) < MAX_FOCAL_ERROR
    assert bad not in result.attempts[0]["registered"]
    mask = cv2.imread(str(tmp_path / "calib" / "masks" / f"{image_name(room, bad)}.png"), cv2.IMREAD_GRAYSCALE)
    assert mask is not None and not mask.any()


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["forward", "tour", "crowd"])
def test_focal_within_3_percent_on_synthetic_presets(request, preset, tmp_path):
    """The product default (GLOMAP, incremental, cross-check) on the synthetic presets.

    The tour opens on a plaza walked looking sideways (buildings 45 m away, pans of +-30 deg): GLOMAP's focal
    there is 4-16 % too long depending on the seed, incremental mapping's within 1.3 %; the cross-check keeps
    the camera that explains the frames both registered best."""
    from reconstructors.priors import make_mask_provider
    from tests.helpers.synth import SYNTH_CONFIG, synth_or_skip

    # the tour: 24 s at 2 fps, as its 600-frame scan would see on the full video (plaza, then the street)
    config = {"frames": 48, "fps": 2.0} if preset == "tour" else {}
    seq = synth_or_skip(request, preset, **config)
    masks = make_mask_provider("oracle", seq)
    result = initialise_intrinsics(seq, tmp_path, CalibConfig(), seed=0, mask_provider=masks)
    truth = seq.intrinsics.focal
    err = _focal_error(result, truth)
    size = "x".join(map(str, SYNTH_CONFIG["size"]))
    tried = ", ".join(f"{a['mapper']} {100 * (a['focal'] / truth - 1):+.2f}%" for a in result.attempts if a["ok"])
    print(f"calib synth {preset} {size} ({len(seq)} frames): path {result.path}, focal {result.intrinsics.focal:.2f} "
          f"vs {truth:.2f} ({100 * err:.2f}%; {tried}), {len(result.frames)} frames, {result.wall_s:.1f} s")
    assert [a["mapper"] for a in result.attempts] == ["glomap", "incremental"]
    assert result.path in ("glomap", "incremental"), result.reason
    assert err < MAX_FOCAL_ERROR
    checked = [a for a in result.attempts if "reprojection_error_px" in a.get("cross_check", {})]
    if len(checked) == 2:  # both scored on the same frames: the winner has the lower common-ground error
        winner = next(a for a in checked if a["mapper"] == result.path)
        assert winner["cross_check"]["reprojection_error_px"] == min(a["cross_check"]["reprojection_error_px"]
                                                                     for a in checked)
        assert "cross-check on the" in result.reason


def test_frame_selection_needs_parallax_and_sharpness(room, tmp_path):
    import cv2

    frames, stats = select_init_frames(room, CalibConfig(n_init=50))
    assert frames[0] == 0 and frames == sorted(frames) and stats["n_blurry"] == 0
    assert 5 <= len(frames) < len(room)  # skips frames too close to the previous pick
    assert stats["median_selected_flow"] >= CalibConfig().min_flow
    # a higher flow threshold picks fewer frames; n_init caps the selection
    fewer, _ = select_init_frames(room, CalibConfig(n_init=50, min_flow=0.08))
    assert len(fewer) < len(frames)
    assert len(select_init_frames(room, CalibConfig(n_init=4))[0]) == 4
    farneback, _ = select_init_frames(room, CalibConfig(n_init=50, flow="farneback"))
    assert abs(len(farneback) - len(frames)) <= 0.3 * len(frames)
    # blur two frames: they are never selected
    copy = tmp_path / "blurred"
    shutil.copytree(room.root, copy)
    seq = Sequence.load(copy)
    for i in (5, 6):
        path = seq.image_path(i)
        cv2.imwrite(str(path), cv2.GaussianBlur(cv2.imread(str(path)), (0, 0), 4.0))
    picked, stats = select_init_frames(seq, CalibConfig(n_init=50))
    assert stats["n_blurry"] == 2 and 5 not in picked and 6 not in picked
    gray = seq.read_image(4, gray=True)
    assert sharpness(gray) > 2 * sharpness(seq.read_image(5, gray=True))


def test_a_camera_that_barely_moves_is_scanned_again_with_half_the_flow(room):
    """Too few frames for the mappers at ``min_flow``: the scan is repeated with the threshold halved until
    one finds ``min_registered`` frames (or ``min_flow_halvings`` runs out), and that scan's frames are used."""
    frames, stats = select_init_frames(room, CalibConfig(n_init=50, min_flow=0.24))
    scans = stats["min_flow_scans"]
    assert [s["min_flow"] for s in scans] == [0.24, 0.12, 0.06]
    assert [s["n_found"] >= 8 for s in scans] == [False, False, True]
    assert stats["min_flow"] == 0.06 and len(frames) == scans[-1]["n_found"]
    alone, _ = select_init_frames(room, CalibConfig(n_init=50, min_flow=0.06, min_flow_halvings=0))
    assert frames == alone
    once, once_stats = select_init_frames(room, CalibConfig(n_init=50, min_flow=0.24, min_flow_halvings=1))
    assert once_stats["min_flow"] == 0.12 and len(once) < 8  # out of halvings: the last scan's frames
    default, default_stats = select_init_frames(room, CalibConfig(n_init=50))
    assert len(default_stats["min_flow_scans"]) == 1  # enough at the first threshold: no second scan
    with pytest.raises(ValueError, match="min_flow_halvings"):
        CalibConfig(min_flow_halvings=-1)


def test_frame_selection_reads_only_as_far_as_it_needs(room, monkeypatch):
    """Selection stops reading once it has ``n_init`` frames: past the last frame it examined it reads only
    the sharpness window's half; the frames are those a longer selection starts with."""
    longer, _ = select_init_frames(room, CalibConfig(n_init=50, max_frames=50, sharpness_window=9))
    read: list[int] = []
    original = Sequence.read_image

    def counting(self, index, *args, **kwargs):
        read.append(index)
        return original(self, index, *args, **kwargs)

    monkeypatch.setattr(Sequence, "read_image", counting)
    config = CalibConfig(n_init=4, sharpness_window=9)
    frames, stats = select_init_frames(room, config)
    assert len(longer) > 4 and frames == longer[:4]
    assert read == list(range(stats["n_scanned"]))  # in order, each frame once
    assert stats["n_examined"] == frames[-1] + 1
    assert stats["n_scanned"] == stats["n_examined"] + config.sharpness_window // 2 < len(room)
    read.clear()
    select_init_frames(room, CalibConfig(n_init=4, sharpness_window=0))  # a median over the whole scan
    assert read == list(range(len(room)))


def test_max_frames_keeps_the_selections_stretch_with_fewer_frames(room):
    every, stats = select_init_frames(room, CalibConfig(n_init=50, max_frames=50))
    thinned, thinned_stats = select_init_frames(room, CalibConfig(n_init=50, max_frames=5))
    assert len(every) > 5 and len(thinned) == 5 and set(thinned) <= set(every)
    assert thinned[0] == every[0] and thinned[-1] == every[-1]  # the same stretch of the video
    assert thinned_stats["n_found"] == stats["n_found"] == len(every)
    assert select_init_frames(room, CalibConfig(n_init=50, max_frames=len(every)))[0] == every
    with pytest.raises(ValueError, match="max_frames"):
        CalibConfig(max_frames=1)


def test_static_camera_falls_back_to_the_fov_prior(room, tmp_path):
    """No parallax at all (one frame repeated): no mapper runs, the documented prior is used."""
    import json as _json

    copy = tmp_path / "static"
    shutil.copytree(room.root, copy)
    seq = Sequence.load(copy)
    for i in range(1, len(seq)):
        shutil.copyfile(seq.image_path(0), seq.image_path(i))
    result = initialise_intrinsics(seq, tmp_path / "work", CalibConfig(fov_prior_deg=60.0))
    assert result.path == "fov_prior" and result.attempts == []
    assert "only 1 frames" in result.reason and "60° field-of-view prior" in result.reason
    expected = 160.0 / np.tan(np.radians(30.0))
    assert abs(result.intrinsics.focal - expected) < 1e-9
    assert _json.dumps(result.to_dict())


def test_failed_mappers_are_recorded_before_the_prior(room, tmp_path):
    """Mappers whose answer is implausible are reported one by one, then the turning camera's focal length
    (refused: a walk's homographies are not rotations), then the prior is used."""
    config = CalibConfig(n_init=10, max_num_features=500, min_fov_deg=170.0, max_fov_deg=179.0)
    result = initialise_intrinsics(room, tmp_path, config)
    assert result.path == "fov_prior"
    assert [a["mapper"] for a in result.attempts] == ["glomap", "incremental", "rotation"]
    assert all(not a["ok"] for a in result.attempts)
    assert "glomap" in result.reason and "incremental" in result.reason and "prior" in result.reason
    assert any("field of view" in a["reason"] for a in result.attempts)
    assert "not those of a turning camera" in result.attempts[-1]["reason"]


def test_a_camera_that_only_turns_is_calibrated_from_its_homographies(tmp_path):
    """A pan in place in the room (no parallax): the mappers triangulate nothing and refuse their models (a
    degenerate one is not run again with other seeds); the focal length that makes the pairs' homographies
    rotations is within 3 % of the truth."""
    from wildbench.core.geometry import look_at_w2c
    from wildbench.data.tiny import make_tiny_sequence

    yaw = np.linspace(-0.6, 0.6, 30)
    eye = np.tile([0.0, -2.0, 1.5], (len(yaw), 1))
    target = eye + np.stack([np.sin(yaw), np.cos(yaw), -0.1 * np.ones_like(yaw)], axis=1)
    pan = make_tiny_sequence(tmp_path / "pan", width=160, height=120, poses=look_at_w2c(eye, target, up=(0, 0, 1)))
    result = initialise_intrinsics(pan, tmp_path / "work", CalibConfig())
    assert result.path == "rotation", result.reason
    assert [a["mapper"] for a in result.attempts][-1] == "rotation" and result.attempts[-1]["ok"]
    assert abs(result.intrinsics.focal - pan.intrinsics.focal) / pan.intrinsics.focal < 0.03
    assert result.start is None and any(s.name == "calib.rotation" for s in result.stages)
    degenerate = [a for a in result.attempts if a.get("degenerate")]  # run once: its pairs are a turn
    assert degenerate and all("retries_skipped" in a and "degenerate_runs" not in a for a in degenerate)


def test_known_intrinsics_skip_the_initialisation(room, tmp_path):
    result = resolve_intrinsics(room, tmp_path, "sequence")
    assert result.path == "sequence" and result.intrinsics == room.intrinsics and result.frames == []
    given = Intrinsics.pinhole(fx=300, fy=300, cx=160, cy=120, width=320, height=240)
    for mode in ("auto", "sequence"):
        assert resolve_intrinsics(room, tmp_path, mode, given=given).path == "given"
    assert not (tmp_path / "calib").exists()
    with pytest.raises(ConfigError, match="320x240"):
        resolve_intrinsics(room, tmp_path, given=Intrinsics.pinhole(fx=1, fy=1, cx=1, cy=1, width=2, height=2))
    with pytest.raises(ConfigError, match="not one of"):
        resolve_intrinsics(room, tmp_path, "magic")


def test_calib_sequence_mode_needs_intrinsics(room, tmp_path):
    copy = tmp_path / "nointr"
    shutil.copytree(room.root, copy)
    data = json.loads((copy / "sequence.json").read_text())
    data["intrinsics"] = None
    (copy / "sequence.json").write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="calib=auto"):
        resolve_intrinsics(Sequence.load(copy), tmp_path, "sequence")


def test_fov_prior_and_config_validation():
    cam = fov_prior_intrinsics(640, 360, 90.0, "SIMPLE_PINHOLE")
    assert cam.model == "SIMPLE_PINHOLE" and abs(cam.focal - 320.0) < 1e-9 and cam.params[1:] == (320.0, 180.0)
    with pytest.raises(ValueError, match="mapper"):
        CalibConfig(mappers=("glomap", "magic"))
    with pytest.raises(ValueError, match="n_init"):
        CalibConfig(n_init=1)
    with pytest.raises(ValueError, match="matching"):
        CalibConfig(matching="vocab_tree")
    with pytest.raises(ValueError, match="overlap"):
        CalibConfig(matching="sequential", overlap=0)
    with pytest.raises(ValueError, match="screen_partners"):
        CalibConfig(matching="screened", screen_partners=0)
    with pytest.raises(ValueError, match="incremental_ba_global_ratio"):
        CalibConfig(incremental_ba_global_ratio=1.0)


@pytest.mark.slow
def test_the_incremental_mappers_global_adjustments_follow_the_ratio(room, tmp_path, monkeypatch):
    import pycolmap

    seen = []
    original = pycolmap.incremental_mapping

    def spy(database, image_root, out, options):
        seen.append((options.ba_global_frames_ratio, options.ba_global_points_ratio))
        return original(database, image_root, out, options)

    monkeypatch.setattr(pycolmap, "incremental_mapping", spy)
    config = CalibConfig(n_init=30, incremental_ba_global_ratio=1.5)  # after GLOMAP's view-graph calibration
    result = initialise_intrinsics(room, tmp_path, config, seed=0)
    assert seen == [(1.5, 1.5)]
    incremental = next(a for a in result.to_dict()["attempts"] if a["mapper"] == "incremental")
    assert incremental["ok"], incremental["reason"]
    assert abs(incremental["focal"] - room.intrinsics.focal) / room.intrinsics.focal < MAX_FOCAL_ERROR


@pytest.mark.slow
def test_glomap_positions_the_cameras_on_the_longest_tracks_and_still_calibrates(room, tmp_path, monkeypatch):
    """``glomap_tracks_per_view`` reaches GLOMAP's track selection (0: GLOMAP's own default, every track), and
    either way the focal is found."""
    import pycolmap

    seen = []
    original = pycolmap.global_mapping

    def spy(database, image_root, out, options):
        seen.append(options.mapper.track_required_tracks_per_view)
        return original(database, image_root, out, options)

    monkeypatch.setattr(pycolmap, "global_mapping", spy)
    every_track = pycolmap.GlobalMapperOptions().track_required_tracks_per_view
    focal = {}
    for tracks in (0, CalibConfig().glomap_tracks_per_view):
        config = CalibConfig(n_init=30, mappers=("glomap",), glomap_tracks_per_view=tracks)
        result = initialise_intrinsics(room, tmp_path / str(tracks), config, seed=0)
        assert result.path == "glomap", result.reason
        focal[tracks] = result.intrinsics.focal
    assert seen == [every_track, CalibConfig().glomap_tracks_per_view] and 0 < seen[1] < every_track
    for value in focal.values():
        assert abs(value - room.intrinsics.focal) / room.intrinsics.focal < MAX_FOCAL_ERROR
    with pytest.raises(ValueError, match="glomap_tracks_per_view"):
        CalibConfig(glomap_tracks_per_view=-1)


@pytest.mark.slow
def test_sequential_matching_pairs_each_frame_with_its_next_ones_and_still_calibrates(room, tmp_path):
    """``matching=sequential`` matches only each selected frame's next ``overlap`` frames (and the 2^k-th
    beyond); the answer keeps its focal."""
    import pycolmap

    def pairs(workdir) -> int:
        with pycolmap.Database.open(workdir / "calib" / "database.db") as db:
            return int(db.num_matched_image_pairs())

    exhaustive = initialise_intrinsics(room, tmp_path / "all", CalibConfig(n_init=30, mappers=("glomap",),
                                                                           matching="exhaustive"), seed=0)
    sequential = initialise_intrinsics(room, tmp_path / "seq", CalibConfig(n_init=30, mappers=("glomap",),
                                                                           matching="sequential", overlap=3), seed=0)
    assert sequential.frames == exhaustive.frames
    assert sequential.path == "glomap", sequential.reason
    assert _focal_error(sequential, room.intrinsics.focal) < MAX_FOCAL_ERROR
    assert pairs(tmp_path / "seq") < 0.6 * pairs(tmp_path / "all")


@pytest.mark.slow
def test_screened_matching_matches_fewer_pairs_and_still_calibrates(room, tmp_path):
    """``matching=screened`` matches each selected frame with its best-screened partners and the next frame,
    not every pair, records what it matched, and the answer keeps its focal."""
    import pycolmap

    config = CalibConfig(n_init=30, mappers=("glomap",), matching="screened", screen_partners=4)
    screened = initialise_intrinsics(room, tmp_path / "scr", config, seed=0)
    assert screened.path == "glomap", screened.reason
    assert _focal_error(screened, room.intrinsics.focal) < MAX_FOCAL_ERROR
    record = screened.to_dict()["matching"]
    n = len(screened.frames)
    assert record["method"] == "screened" and record["of"] == n * (n - 1) // 2
    assert n - 1 <= record["pairs"] <= n * 4
    with pycolmap.Database.open(tmp_path / "scr" / "calib" / "database.db") as db:
        assert int(db.num_matched_image_pairs()) == record["pairs"]


def _fake_image(name: str) -> types.SimpleNamespace:
    """A registered image of a fake mapper answer (identity pose; the answers have no points)."""
    import pycolmap

    return types.SimpleNamespace(name=name, has_pose=True, cam_from_world=lambda: pycolmap.Rigid3d())


def test_a_partial_answer_lets_the_next_mapper_try_and_the_better_one_wins(room, tmp_path, monkeypatch):
    """Without the cross-check: GLOMAP registering under ``good_registered_ratio`` of the frames lets
    incremental run too; more frames win, between equals the lower mean reprojection error."""

    import reconstructors.calib.init as init
    from wildbench.core.colmap_model import image_name

    W, H = room.width, room.height

    def fake_model(focal: float, n_reg: int, error: float, frames: list[int]):
        cam = types.SimpleNamespace(model=types.SimpleNamespace(name="SIMPLE_PINHOLE"), width=W, height=H,
                                    params=[focal, W / 2, H / 2])
        images = {i: _fake_image(image_name(room, f)) for i, f in enumerate(frames[:n_reg])}
        return types.SimpleNamespace(num_reg_images=lambda: n_reg, cameras={1: cam}, images=images, points3D={},
                                     num_points3D=lambda: 100, compute_mean_reprojection_error=lambda: error)

    answers = {}
    monkeypatch.setattr(init, "_build_database", lambda *a, **k: (tmp_path / "db", tmp_path))
    monkeypatch.setattr(init, "_run_mapper", lambda mapper, *a, **k: {0: answers[mapper]})
    config = CalibConfig(n_init=10, min_registered=3, cross_check=False)
    frames, _ = init.select_init_frames(room, config)
    n = len(frames)
    cases = [  # (glomap, incremental) as (focal, registered, error) -> expected path
        (((150.0, n, 0.5), (170.0, n, 0.4)), "glomap", ["glomap"]),  # complete: incremental never runs
        (((150.0, n // 2, 0.5), (170.0, n, 0.6)), "incremental", ["glomap", "incremental"]),
        (((150.0, n // 2, 0.5), (170.0, n // 2, 0.4)), "incremental", ["glomap", "incremental"]),
        (((150.0, n // 2, 0.3), (170.0, n // 2, 0.4)), "glomap", ["glomap", "incremental"]),
    ]
    for (glomap, incremental), path, tried in cases:
        answers["glomap"] = fake_model(*glomap, frames)
        answers["incremental"] = fake_model(*incremental, frames)
        result = init.initialise_intrinsics(room, tmp_path, config)
        assert result.path == path and [a["mapper"] for a in result.attempts] == tried, result.reason
        assert result.intrinsics.focal == (glomap if path == "glomap" else incremental)[0]


def test_the_cross_check_scores_every_answer_on_the_common_frames(room, tmp_path, monkeypatch):
    """Every mapper runs; answers with too few frames are out; the rest are scored on the frames all of them
    registered, and the lowest common-ground error wins whatever the mappers' own errors say."""

    import reconstructors.calib.init as init
    from wildbench.core.colmap_model import image_name

    W, H = room.width, room.height
    config = CalibConfig(n_init=10, min_registered=3)
    frames, _ = init.select_init_frames(room, config)
    n = len(frames)

    def fake_model(focal: float, registered: list[int], error: float):
        cam = types.SimpleNamespace(model=types.SimpleNamespace(name="SIMPLE_PINHOLE"), width=W, height=H,
                                    params=[focal, W / 2, H / 2])
        images = {i: _fake_image(image_name(room, f)) for i, f in enumerate(registered)}
        return types.SimpleNamespace(num_reg_images=lambda: len(registered), cameras={1: cam}, images=images,
                                     points3D={},
                                     num_points3D=lambda: 100, compute_mean_reprojection_error=lambda: error,
                                     focal=focal)

    answers, scored = {}, []

    def fake_score(model, keep_names, *args, **kwargs):
        scored.append((model.focal, set(keep_names)))
        return {"reprojection_error_px": common_error[model.focal], "n_observations": 10, "n_points": 5,
                "n_frames": len(keep_names), "focal": model.focal}

    monkeypatch.setattr(init, "_build_database", lambda *a, **k: (tmp_path / "db", tmp_path))
    monkeypatch.setattr(init, "_run_mapper", lambda mapper, *a, **k: {0: answers[mapper]})
    monkeypatch.setattr(init, "common_ground_score", fake_score)
    # both complete; GLOMAP's own error is lower, the common-ground score prefers incremental
    answers["glomap"] = fake_model(150.0, frames, 0.3)
    answers["incremental"] = fake_model(170.0, frames[1:], 0.5)
    common_error = {150.0: 0.7, 170.0: 0.55}
    result = init.initialise_intrinsics(room, tmp_path, config)
    assert [a["mapper"] for a in result.attempts] == ["glomap", "incremental"]
    assert result.path == "incremental" and result.intrinsics.focal == 170.0, result.reason
    names = {image_name(room, f) for f in frames[1:]}
    assert scored == [(150.0, names), (170.0, names)]  # the same frames for both
    assert "cross-check on the" in result.reason and "0.550 px" in result.reason
    assert result.attempts[0]["cross_check"]["reprojection_error_px"] == 0.7
    # an answer with far fewer frames is not scored: the complete one is used
    scored.clear()
    answers["incremental"] = fake_model(170.0, frames[: n // 2], 0.1)
    result = init.initialise_intrinsics(room, tmp_path, config)
    assert result.path == "glomap" and scored == [], result.reason
    assert "excluded" in result.attempts[1]["cross_check"]
    # a failed mapper leaves the other one alone: no score needed
    answers["incremental"] = fake_model(170.0, frames[:1], 0.1)  # below min_registered: not accepted
    result = init.initialise_intrinsics(room, tmp_path, config)
    assert result.path == "glomap" and not result.attempts[1]["ok"] and scored == []


def test_a_degenerate_model_is_refused_and_the_mapper_runs_again_with_the_next_seed(room, tmp_path, monkeypatch):
    """A GLOMAP model with a handful of points for all its frames (a collapsed global positioning) is refused
    and GLOMAP runs again with the next seed; every refused run is recorded; when every retry is degenerate
    the mapper failed."""

    import reconstructors.calib.init as init
    from wildbench.core.colmap_model import image_name

    W, H = room.width, room.height
    config = CalibConfig(n_init=10, min_registered=3, mappers=("glomap",))
    frames, _ = init.select_init_frames(room, config)

    def fake_model(focal: float, n_points: int):
        cam = types.SimpleNamespace(model=types.SimpleNamespace(name="SIMPLE_PINHOLE"), width=W, height=H,
                                    params=[focal, W / 2, H / 2])
        images = {i: _fake_image(image_name(room, f)) for i, f in enumerate(frames)}
        return types.SimpleNamespace(num_reg_images=lambda: len(frames), cameras={1: cam}, images=images,
                                     points3D={}, num_points3D=lambda: n_points,
                                     compute_mean_reprojection_error=lambda: 0.5)

    by_seed = {0: fake_model(400.0, 6), 1: fake_model(150.0, 30 * len(frames))}
    seeds: list[int] = []

    def fake_mapper(mapper, database, image_root, out, cfg, seed, database_ready=lambda: None):
        seeds.append(seed)
        return {0: by_seed.get(seed, by_seed[0])}

    monkeypatch.setattr(init, "_build_database", lambda *a, **k: (tmp_path / "db", tmp_path))
    monkeypatch.setattr(init, "_run_mapper", fake_mapper)
    result = init.initialise_intrinsics(room, tmp_path, config, seed=0)
    assert seeds == [0, 1] and result.path == "glomap" and result.intrinsics.focal == 150.0, result.reason
    (attempt,) = result.attempts
    assert attempt["seed"] == 1 and attempt["ok"]
    assert [r["seed"] for r in attempt["degenerate_runs"]] == [0]
    assert "6 points" in attempt["degenerate_runs"][0]["reason"]
    by_seed[1] = by_seed[0]  # every run degenerate: refused after the retries, the field-of-view prior is used
    seeds.clear()
    result = init.initialise_intrinsics(room, tmp_path, config, seed=0)
    assert seeds == [0, 1, 2] and result.path == "fov_prior" and "degenerate" in result.reason
    # pairs whose homographies are a turning camera's: no retry (no seed triangulates them), the rotation's focal
    monkeypatch.setattr(init, "_turning_focal", lambda *a: (500.0, {"mapper": "rotation", "ok": True,
                                                                    "reason": "rotation: a turning camera"}))
    seeds.clear()
    result = init.initialise_intrinsics(room, tmp_path, config, seed=0)
    assert seeds == [0] and result.path == "rotation" and result.intrinsics.focal == 500.0
    assert "turning camera" in result.attempts[0]["retries_skipped"] and "degenerate_runs" not in result.attempts[0]


def test_blur_is_judged_against_the_neighbouring_frames(room, tmp_path):
    """A stretch of low-detail frames (a plaza of distant facades) is not blur: with the local median
    (``sharpness_window``) only the frame softer than its neighbours is rejected; the whole-scan median
    rejected the whole stretch."""
    import cv2

    copy = tmp_path / "plaza"
    shutil.copytree(room.root, copy)
    seq = Sequence.load(copy)
    for i in range(20):  # the first half: uniformly low detail
        path = seq.image_path(i)
        cv2.imwrite(str(path), cv2.GaussianBlur(cv2.imread(str(path)), (0, 0), 2.0 if i != 12 else 6.0))
    local, stats = select_init_frames(seq, CalibConfig(n_init=50))
    scan_wide, wide_stats = select_init_frames(seq, CalibConfig(n_init=50, sharpness_window=0))
    assert wide_stats["n_blurry"] == 20 and min(scan_wide) == 20  # the whole stretch lost
    assert stats["n_blurry"] == 1 and 12 not in local  # only the really blurred frame
    assert local[0] == 0 and sum(i < 20 for i in local) >= 8
    with pytest.raises(ValueError, match="sharpness_window"):
        CalibConfig(sharpness_window=-1)


@pytest.mark.slow
def test_the_database_and_the_focal_do_not_depend_on_the_feature_threads(room, tmp_path):
    """SIFT on two threads writes the database one thread writes (the same image ids, keypoints, and so,
    matched on one thread, the same matches and verified pairs), so the self-calibration's answer is the same."""
    from tests.helpers.colmap_db import database_by_name

    results, databases = [], []
    for threads in (1, 2):
        config = CalibConfig(n_init=12, mappers=("glomap",), feature_threads=threads, cross_check=False)
        results.append(initialise_intrinsics(room, tmp_path / f"t{threads}", config, seed=0))
        databases.append(database_by_name(tmp_path / f"t{threads}" / "calib" / "database.db"))
    assert len(databases[0]) > 12 * 3 and any(key[0] == "matches" for key in databases[0])
    assert databases[0] == databases[1]
    assert results[0].intrinsics == results[1].intrinsics and results[0].frames == results[1].frames
    with pytest.raises(ValueError, match="feature_threads"):
        CalibConfig(feature_threads=0)
    with pytest.raises(ValueError, match="match_threads"):
        CalibConfig(match_threads=0)
    # SIFT from the frame's own size (first octave 0) finds fewer keypoints than from the doubled frame
    config = CalibConfig(n_init=12, mappers=("glomap",), cross_check=False, first_octave=0, double_below=0)
    initialise_intrinsics(room, tmp_path / "own", config, seed=0)
    own = database_by_name(tmp_path / "own" / "calib" / "database.db")
    keypoints = lambda db: sum(value[0] for key, value in db.items() if key[0] == "keypoints")  # noqa: E731
    assert 0 < keypoints(own) < 0.7 * keypoints(databases[0])


def test_the_mappers_side_by_side_give_the_models_they_give_one_after_the_other(room, tmp_path):
    """GLOMAP and the incremental mapper on threads of their own, the incremental one on a copy of the
    database as GLOMAP's view-graph calibration left it: the same attempts, camera and start poses."""
    results = []
    for side_by_side in (False, True):
        config = CalibConfig(n_init=14, mappers_side_by_side=side_by_side)
        results.append(initialise_intrinsics(room, tmp_path / f"s{side_by_side}", config, seed=0))
    one_after, side = results
    keys = ("mapper", "ok", "seed", "n_registered", "focal", "registered", "n_points", "reprojection_error_px")
    assert [{k: a.get(k) for k in keys} for a in one_after.attempts] == \
        [{k: a.get(k) for k in keys} for a in side.attempts]
    assert [a["mapper"] for a in side.attempts] == ["glomap", "incremental"]
    assert all("reprojection_error_px" in a["cross_check"] for a in side.attempts)
    assert side.intrinsics == one_after.intrinsics and side.path == one_after.path
    assert np.array_equal(side.start.R, one_after.start.R) and np.array_equal(side.start.t, one_after.start.t)
    names = {s.name for s in side.stages}
    assert "calib.mapping" in names and not names & {"calib.glomap", "calib.incremental"}
    assert {"calib.glomap", "calib.incremental"} <= {s.name for s in one_after.stages}
    assert sorted(p.name for p in (tmp_path / "sTrue" / "calib").glob("*.db")) == ["database.db"]


def test_sift_first_octave_follows_the_frame_size_as_extracted():
    from reconstructors.colmap.common import sift_first_octave

    assert sift_first_octave(512, 288, 0, 360) == -1  # small frames are doubled
    assert sift_first_octave(640, 480, 0, 360) == 0
    assert sift_first_octave(1920, 1080, 0, 360, max_image_size=1024) == 0  # 1024x576 as extracted
    assert sift_first_octave(1920, 1080, 0, 360, max_image_size=512) == -1  # 512x288
    assert sift_first_octave(640, 480, -1, 0) == -1
    for bad in ({"first_octave": -2}, {"double_below": -1}):
        with pytest.raises(ValueError, match="first_octave"):
            CalibConfig(**bad)
