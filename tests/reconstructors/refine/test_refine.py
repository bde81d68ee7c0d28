"""Post-refinement (``reconstructors.refine``): re-triangulation with known poses, optional full BA."""

from __future__ import annotations

import json
import shutil

import cv2  # noqa: F401  - before pycolmap: the other order crashes cv2's PNG writer
import numpy as np
import pytest

from metrics.accuracy import ate
from reconstructors.base import ReconstructionFailed
from reconstructors.colmap.pairs import sequential_pairs
from reconstructors.oracle import OracleConfig, OracleReconstructor
from reconstructors.refine import RefineConfig, refine_reconstruction
from wildbench.core.colmap_model import build_reconstruction, image_name, model_poses
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.geometry import invert
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Intrinsics, Sequence

FRAMES, SIZE = 30, (320, 240)
#: Small but real settings for the 2-core CI: fewer features and a shorter sequential window.
FAST = dict(overlap=10, max_num_features=1024, threads=2)


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Sequence:
    """The tiny room at 320x240, 30 frames (read-only)."""
    from wildbench.data.tiny import make_tiny_sequence

    return make_tiny_sequence(tmp_path_factory.mktemp("refine") / "room", frames=FRAMES, width=SIZE[0],
                              height=SIZE[1])


def scaled(intrinsics: Intrinsics, factor: float) -> Intrinsics:
    """``intrinsics`` with the focal length(s) times ``factor``."""
    p = list(intrinsics.params)
    p[:2] = [v * factor for v in p[:2]]  # PINHOLE fx, fy
    return Intrinsics(model=intrinsics.model, width=intrinsics.width, height=intrinsics.height, params=tuple(p))


def gt_model(sequence: Sequence, frames: list[int], focal_factor: float = 1.0):
    gt = sequence.groundtruth()
    return build_reconstruction(scaled(sequence.intrinsics, focal_factor), [image_name(sequence, i) for i in frames],
                                gt.R[frames], gt.t[frames])


def pose_errors(rec, sequence: Sequence, alignment: str = "sim3") -> tuple[float, float]:
    """ATE RMSE (m) and mean rotation error (deg) of ``rec`` against the ground truth after ``alignment``."""
    gt = sequence.groundtruth()
    poses = model_poses(rec, sequence)
    ref_R, ref_C = invert(gt.R[poses.frame_indices], gt.t[poses.frame_indices])
    est_R, est_C = invert(poses.R, poses.t)
    result = ate(ref_R, ref_C, est_R, est_C, alignment)
    return float(result.stats.rmse), float(np.mean(result.rot_errors_deg))


def test_triangulate_refines_focal_and_reports_a_featureless_frame(room, tmp_path):
    """5 % focal error, a model of frames 2..29 with frame 15 black: the focal comes back within 1 %,
    frame 15 is lost with its reason, every other frame stays registered, the input is not modified."""
    seq_dir = tmp_path / "seq"
    shutil.copytree(room.root, seq_dir)
    sequence = Sequence.load(seq_dir)
    black = cv2.imread(str(sequence.image_path(15)))
    assert cv2.imwrite(str(sequence.image_path(15)), np.zeros_like(black))
    frames = list(range(2, FRAMES))
    rec = gt_model(sequence, frames, 1.05)
    true_f = sequence.intrinsics.params[0]
    calls: list[tuple[str, int, int | None]] = []

    result = refine_reconstruction(sequence, rec, tmp_path / "work", config=RefineConfig(**FAST), seed=0,
                                   progress=lambda stage, done, total=None, **_: calls.append((stage, done, total)))

    assert result.focal_before == pytest.approx(1.05 * true_f)
    assert abs(result.focal_after - true_f) / true_f < 0.01
    assert result.registered_before == len(frames) and result.registered_after == len(frames) - 1
    assert result.lost_frames == [15]
    lost = result.lost[0]
    assert lost.name == image_name(sequence, 15) and lost.stage == "triangulate" and lost.keypoints == 0
    assert "no SIFT features" in lost.reason
    registered = model_poses(result.reconstruction, sequence).frame_indices.tolist()
    assert registered == [i for i in frames if i != 15]
    # only the model's frames were extracted and paired
    assert result.details["pairs"]["sequential"] == len(sequential_pairs(len(frames), FAST["overlap"]))
    assert [s.name for s in result.stages] == ["extract", "match", "triangulate"]
    assert all(s.wall_s > 0 for s in result.stages)
    assert {c[0] for c in calls} >= {"extract", "match", "triangulate"}
    # triangulate mode keeps the SLAM poses exactly
    gt = sequence.groundtruth()
    poses = model_poses(result.reconstruction, sequence)
    np.testing.assert_allclose(poses.R, gt.R[poses.frame_indices], atol=1e-9)
    np.testing.assert_allclose(poses.t, gt.t[poses.frame_indices], atol=1e-9)
    assert result.reconstruction.num_points3D() > 100
    # the caller's model is untouched
    assert rec.num_points3D() == 0 and rec.num_reg_images() == len(frames)
    assert rec.cameras[1].params[0] == pytest.approx(1.05 * true_f)
    summary = json.loads(json.dumps(result.to_dict()))
    assert summary["n_lost"] == 1 and summary["lost"][0]["frame_index"] == 15
    assert summary["registered_after"] == len(frames) - 1 and summary["mode"] == "triangulate"
    assert {s["name"] for s in summary["stages"]} == {"extract", "match", "triangulate"}


def test_covisible_pairs_from_the_poses_and_scene_depth(room, tmp_path):
    """Given the scene depth per frame, the refinement matches the pairs the poses say overlap (fewer than the
    blind window here) and still refines the focal and keeps every frame; without depth it says why it fell
    back to the sequential window."""
    frames = list(range(FRAMES))
    rec = gt_model(room, frames, 1.05)
    depth = {}
    for i in frames:
        d = room.read_depth(i)
        depth[i] = float(np.median(d[np.isfinite(d) & (d > 0)]))
    cfg = RefineConfig(**{**FAST, "overlap": 20, "pairs_window": 20})
    result = refine_reconstruction(room, rec, tmp_path / "covisible", config=cfg, scene_depth=depth)
    selection = result.details["pair_selection"]
    assert selection["method"] == "covisible" and selection["kept"] == result.details["pairs"]["sequential"]
    assert selection["kept"] < len(sequential_pairs(FRAMES, 20))
    assert result.lost == [] and result.registered_after == FRAMES
    true_f = room.intrinsics.params[0]
    assert abs(result.focal_after - true_f) / true_f < 0.01

    fallback = refine_reconstruction(room, rec, tmp_path / "fallback", config=cfg)
    assert fallback.details["pair_selection"]["method"] == "sequential"
    assert "no scene depth" in fallback.details["pair_selection"]["reason"]
    assert fallback.details["pairs"]["sequential"] == len(sequential_pairs(FRAMES, 20))


def test_sift_from_the_image_size_finds_fewer_keypoints_and_still_refines(room, tmp_path):
    """``first_octave=0`` (no doubled image) extracts fewer keypoints than COLMAP's -1 and still brings a 5 %
    focal error back within 1 %, losing no frame; frames below ``double_below`` are doubled whatever it says."""
    frames = list(range(FRAMES))
    rec = gt_model(room, frames, 1.05)
    doubled = refine_reconstruction(room, rec, tmp_path / "m1", config=RefineConfig(**FAST, first_octave=-1))
    native = refine_reconstruction(room, rec, tmp_path / "o0",
                                   config=RefineConfig(**FAST, first_octave=0, double_below=0))
    assert doubled.details["first_octave"] == -1 and native.details["first_octave"] == 0
    assert native.details["keypoints_per_image"]["mean"] < doubled.details["keypoints_per_image"]["mean"]
    assert native.lost == [] and native.registered_after == FRAMES
    true_f = room.intrinsics.params[0]
    assert abs(native.focal_after - true_f) / true_f < 0.01
    small = RefineConfig(first_octave=0)  # the default double_below, 288
    assert small.octave_for(256, 144) == -1 and small.octave_for(512, 288) == 0 and small.octave_for(640, 480) == 0
    assert RefineConfig(first_octave=0, max_image_size=320).octave_for(640, 480) == -1  # extracted at 320x240
    with pytest.raises(ValueError, match="double_below"):
        RefineConfig(double_below=-1)


def test_ba_brings_noisy_poses_closer_to_the_truth(room, tmp_path):
    """Oracle poses with noise and a 5 % focal error: mode=ba keeps every frame, corrects the focal and
    reduces the position and rotation errors, staying in the input's frame (pycolmap's BA alone moved the
    scale 2x here); a loop pair outside the sequential window is matched too. threads=1: repeatable."""
    output = OracleReconstructor(OracleConfig(pose_noise=0.3, focal_error=0.05)).reconstruct(
        room, tmp_path / "oracle", seed=3, progress=null_progress)
    rec = output.reconstructions[0]
    true_f = room.intrinsics.params[0]
    ate_before, _ = pose_errors(rec, room)
    raw_before, rot_before = pose_errors(rec, room, "none")  # rotations unaligned: Sim(3) on centres adds roll

    result = refine_reconstruction(room, rec, tmp_path / "work", loop_pairs=[(0, FRAMES - 1)],
                                   config=RefineConfig(mode="ba", **{**FAST, "threads": 1}), seed=0)

    ate_after, _ = pose_errors(result.reconstruction, room)
    raw_after, rot_after = pose_errors(result.reconstruction, room, "none")  # still in the input's frame
    assert result.registered_before == result.registered_after == FRAMES and result.lost == []
    assert abs(result.focal_after - true_f) / true_f < 0.01 < abs(result.focal_before - true_f) / true_f
    assert ate_after < 0.5 * ate_before, (ate_before, ate_after)
    assert rot_after < 0.5 * rot_before, (rot_before, rot_after)
    assert raw_after < 0.5 * raw_before, (raw_before, raw_after)
    assert [s.name for s in result.stages] == ["extract", "match", "triangulate", "ba"]
    assert result.details["loop_pairs"] == {"given": 1, "used": 1, "skipped_outside_model": 0}
    assert result.details["pairs"]["extra"] == 1
    assert result.details["ba"]["mean_reprojection_error_px"] < 1.0 and len(result.details["ba"]["rounds"]) == 2


def test_mode_off_returns_an_unchanged_copy(room, tmp_path):
    rec = gt_model(room, list(range(FRAMES)), 1.05)
    result = refine_reconstruction(room, rec, tmp_path / "work", config=RefineConfig(mode="off"))
    assert result.reconstruction is not rec
    assert result.registered_after == result.registered_before == FRAMES
    assert result.focal_after == result.focal_before and result.stages == [] and result.lost == []
    assert not (tmp_path / "work").exists()


def test_bad_input_gives_clear_errors(room, tmp_path):
    import pycolmap

    work = tmp_path / "work"
    with pytest.raises(InputError, match="no registered images"):
        refine_reconstruction(room, pycolmap.Reconstruction(), work)
    gt = room.groundtruth()
    foreign = build_reconstruction(room.intrinsics, ["elsewhere/000000.png", image_name(room, 1)], gt.R[:2], gt.t[:2])
    with pytest.raises(InputError, match="not frames of this sequence.*elsewhere/000000.png"):
        refine_reconstruction(room, foreign, work)
    small = build_reconstruction(room.intrinsics.scaled(160, 120), [image_name(room, i) for i in range(2)],
                                 gt.R[:2], gt.t[:2])
    with pytest.raises(InputError, match="160x120"):
        refine_reconstruction(room, small, work)
    two_cameras = gt_model(room, [0, 1])
    camera = pycolmap.Camera(model="PINHOLE", width=SIZE[0], height=SIZE[1], params=list(room.intrinsics.params),
                             camera_id=2)
    two_cameras.add_camera_with_trivial_rig(camera)
    image = pycolmap.Image(name=image_name(room, 2), camera_id=2, image_id=3)
    two_cameras.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(gt.R[2]), gt.t[2]))
    with pytest.raises(InputError, match="one camera"):
        refine_reconstruction(room, two_cameras, work)
    with pytest.raises(InputError, match=r"loop pair \(0, 99\)"):
        refine_reconstruction(room, gt_model(room, [0, 1]), work, loop_pairs=[(0, 99)])
    assert not (work / "database.db").exists()  # nothing ran


def test_featureless_sequence_fails_with_a_reason(room, tmp_path):
    seq_dir = tmp_path / "seq"
    shutil.copytree(room.root, seq_dir)
    sequence = Sequence.load(seq_dir)
    frames = [0, 1, 2]
    for i in frames:
        image = cv2.imread(str(sequence.image_path(i)))
        assert cv2.imwrite(str(sequence.image_path(i)), np.zeros_like(image))
    with pytest.raises(ReconstructionFailed, match="no SIFT features"):
        refine_reconstruction(sequence, gt_model(sequence, frames), tmp_path / "work", config=RefineConfig(**FAST))


def test_a_map_of_too_few_points_fails_rather_than_refine_the_camera_on_it(room, tmp_path):
    """A re-triangulation under ``min_points`` is a failure (the caller keeps the model unrefined), not a
    camera refined on a handful of points."""
    frames = list(range(6))
    enough = refine_reconstruction(room, gt_model(room, frames), tmp_path / "ok", config=RefineConfig(**FAST))
    n = enough.details["triangulation"]["points3D"]
    with pytest.raises(ReconstructionFailed, match=rf"only {n} 3D points \(min_points={n + 1}\)"):
        refine_reconstruction(room, gt_model(room, frames), tmp_path / "few",
                              config=RefineConfig(**FAST, min_points=n + 1))
    with pytest.raises(ValueError, match="min_points"):
        RefineConfig(min_points=-1)


def test_config_validation_and_overrides():
    assert RefineConfig().mode == "triangulate" and RefineConfig().overlap == 20
    assert RefineConfig.from_overrides({"mode": "ba", "min_observations": "30"}) == RefineConfig(
        mode="ba", min_observations=30)
    with pytest.raises(ConfigError, match="mode"):
        RefineConfig.from_overrides({"mode": "full"})
    with pytest.raises(ValueError, match="overlap"):
        RefineConfig(overlap=0)
    assert RefineConfig().verify_by_poses and not RefineConfig(mode="ba").verify_by_poses
    assert RefineConfig(mode="ba", verify="poses").verify_by_poses
    with pytest.raises(ConfigError, match="verify"):
        RefineConfig.from_overrides({"verify": "guess"})
    with pytest.raises(ValueError, match="verify_max_error"):
        RefineConfig(verify_max_error=0.0)
    with pytest.raises(TypeError):
        RefineConfig("ba")  # type: ignore[misc]  - keyword-only
    assert all(help_text for _, help_text in RefineConfig.field_help().values())


def test_linked_parts_split_where_few_points_are_shared():
    """The full BA's gauge groups: frames 0-1 and 2-3 share 25 points each, 1-2 only 5."""
    import pycolmap

    from reconstructors.refine.gauge_ba import linked_parts

    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="SIMPLE_PINHOLE", width=100, height=100,
                                                    params=[100.0, 50.0, 50.0], camera_id=1))
    for i in range(4):
        points = [pycolmap.Point2D(np.array([float(k), 1.0])) for k in range(30)]
        image = pycolmap.Image(name=f"{i}.png", camera_id=1, image_id=i + 1, points2D=points)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d())

    def link(a: int, b: int, n: int, first: int) -> None:
        for k in range(first, first + n):
            track = pycolmap.Track()
            track.add_element(a + 1, k)
            track.add_element(b + 1, k)
            rec.add_point3D(np.array([0.0, 0.0, 1.0]), track)

    link(0, 1, 25, 0)
    link(2, 3, 25, 0)
    link(1, 2, 5, 25)
    order = {f"{i}.png": i for i in range(4)}
    assert [[im.name for im in part] for part in linked_parts(rec, 20, order)] == [["0.png", "1.png"],
                                                                                   ["2.png", "3.png"]]
    assert len(linked_parts(rec, 5, order)) == 1


def test_a_frame_with_a_bad_slam_pose_is_re_posed_not_lost(room, tmp_path):
    """Frame 20 of a ground-truth model gets a pose 15 deg off (as the SLAM's pose jumps in a turn with a wrong
    focal): its features then do not triangulate and re-triangulation alone deregisters it; with
    ``resect_weak`` (default) it is re-posed by PnP on the refined map, close to the truth, and stays
    registered.  The other frames keep their poses exactly (triangulate mode)."""
    from scipy.spatial.transform import Rotation

    frames = list(range(FRAMES))
    gt = room.groundtruth()
    R, t = gt.R.copy(), gt.t.copy()
    bad, axis = 20, np.array([1.0, -0.2, 0.4]) / np.linalg.norm([1.0, -0.2, 0.4])
    C = -R[bad].T @ t[bad]
    R[bad] = Rotation.from_rotvec(np.deg2rad(15.0) * axis).as_matrix() @ R[bad]
    t[bad] = -R[bad] @ C
    rec = build_reconstruction(room.intrinsics, [image_name(room, i) for i in frames], R[frames], t[frames])

    plain = refine_reconstruction(room, rec, tmp_path / "plain", config=RefineConfig(resect_weak=False, **FAST))
    assert plain.lost_frames == [bad], plain.lost_frames
    assert plain.details["resection"] == []

    result = refine_reconstruction(room, rec, tmp_path / "work", config=RefineConfig(**FAST))
    assert result.lost == [] and result.registered_after == FRAMES
    # the bad frame's pairs fail the test by the SLAM poses and are verified by RANSAC instead
    verification = result.details["verification"]
    assert verification["verifier"] == "slam_poses" and verification["left_to_ransac"] > 0, verification
    assert result.details["pairs"]["verified"] == result.details["pairs"]["total"]
    resection = result.details["resection"][0]
    assert resection["pass"] == 1 and resection["weak"] == [bad]
    assert [r["frame"] for r in resection["resected"]] == [bad]
    assert 13.0 < resection["resected"][0]["rotation_change_deg"] < 17.0
    assert resection["observations_after"][bad] >= RefineConfig().min_observations
    poses = model_poses(result.reconstruction, room)
    for k, Rk, tk in zip(poses.frame_indices, poses.R, poses.t):
        err = np.degrees(np.linalg.norm(Rotation.from_matrix(Rk @ gt.R[k].T).as_rotvec()))
        assert err < (0.3 if k == bad else 1e-6), (k, err)
        if k != bad:
            np.testing.assert_allclose(tk, gt.t[k], atol=1e-9)
    assert abs(result.focal_after - room.intrinsics.params[0]) / room.intrinsics.params[0] < 0.01


def test_slam_path_refuses_a_pose_that_jumps_off_a_smooth_path():
    """A frame on a smooth turn in place: a pose a few degrees or steps off what its neighbours predict does not
    keep to the path; one off by as much as the frame's own (bad) pose, or closer, does."""
    import pycolmap
    from scipy.spatial.transform import Rotation

    from reconstructors.refine.weak import SlamPath

    n = 9
    yaw = np.radians(5.0 * np.arange(n))
    R = Rotation.from_euler("y", yaw[:, None]).as_matrix()
    C = np.c_[0.1 * np.arange(n) * (np.arange(n) < 4), np.zeros(n), np.zeros(n)]  # a walk, then a turn in place
    t = -np.einsum("nij,nj->ni", R, C)

    def pose(Rk, Ck):
        return pycolmap.Rigid3d(pycolmap.Rotation3d(Rk), -Rk @ Ck)

    names = {f"{i:06d}.png": i for i in range(n)}
    path = SlamPath.of({name: pose(R[i], C[i]) for name, i in names.items()}, names)
    own = pose(R[6], C[6])
    assert path.keeps_to(6, own, own)[0]
    turned = Rotation.from_euler("y", np.radians(6.0)).as_matrix() @ R[6]
    ok, why = path.keeps_to(6, own, pose(turned, C[6]))
    assert not ok and "deg" in why
    assert not path.keeps_to(6, own, pose(R[6], C[6] + np.array([0.3, 0.0, 0.0])))[0]
    assert path.keeps_to(6, pose(turned, C[6]), own)[0]  # a bad own pose may be corrected
    assert path.keeps_to(0, own, pose(R[0], C[0]))[0]  # an end frame: its one neighbour predicts it


def test_keyframes_carry_the_pairs_and_the_other_frames_are_extracted_smaller(room, tmp_path):
    """Every third frame a keyframe: the other frames get fewer keypoints (half the size, in the frame's own
    pixels) and only their two nearest keyframes as partners, so fewer pairs are matched than with
    ``frames=all``; the focal still comes back within 1 % of a 5 % error and no frame is lost."""
    frames = list(range(FRAMES))
    rec = gt_model(room, frames, 1.05)
    keyframes = frames[::3]
    cfg = RefineConfig(**FAST)
    light = refine_reconstruction(room, rec, tmp_path / "kf", config=cfg, keyframes=keyframes)
    every = refine_reconstruction(room, rec, tmp_path / "all", config=RefineConfig(**FAST, frames="all"),
                                  keyframes=keyframes)
    roles = light.details["frames"]
    assert roles["mode"] == "keyframes" and roles["keyframes"] == len(keyframes)
    assert roles["others"] == FRAMES - len(keyframes)
    others = roles["others_extraction"]
    assert others["frames"] == roles["others"] and others["max_image_size"] == cfg.others_sift(*SIZE)[0]
    assert others["keypoints_per_image"]["mean"] < light.details["keypoints_per_image"]["mean"]
    assert every.details["frames"] == {"mode": "all"}
    key_pairs = len(sequential_pairs(len(keyframes), FAST["overlap"]))
    assert light.details["pair_selection"]["others_with_keyframes"] == 2 * roles["others"]
    assert light.details["pairs"]["sequential"] == key_pairs + 2 * roles["others"]
    assert light.details["pairs"]["sequential"] < every.details["pairs"]["sequential"]
    true_f = room.intrinsics.params[0]
    for result in (light, every):
        assert result.lost == [] and result.registered_after == FRAMES
        assert abs(result.focal_after - true_f) / true_f < 0.01
    # the other frames' keypoints are in their own pixels: they reach past the smaller extraction size
    import pycolmap

    with pycolmap.Database.open(tmp_path / "kf" / "database.db") as db:
        image = next(im for im in db.read_all_images() if im.name == image_name(room, 1))
        assert db.read_keypoints(image.image_id)[:, 0].max() > 0.75 * SIZE[0]


def test_keyframes_fall_back_to_every_frame_with_a_reason(room, tmp_path):
    """Fewer than two keyframes in the model, or none given: every frame is treated as a keyframe, and
    ``details.frames`` says why."""
    frames = list(range(10))
    rec = gt_model(room, frames)
    cfg = RefineConfig(**FAST)
    one = refine_reconstruction(room, rec, tmp_path / "one", config=cfg, keyframes=[4, 25])
    assert one.details["frames"]["mode"] == "all" and "only 1 of the model's frames" in one.details["frames"]["reason"]
    none = refine_reconstruction(room, rec, tmp_path / "none", config=cfg)
    assert none.details["frames"]["mode"] == "all" and "no keyframes" in none.details["frames"]["reason"]
    assert one.details["pairs"]["sequential"] == none.details["pairs"]["sequential"] == len(
        sequential_pairs(len(frames), FAST["overlap"]))
