"""Camera paths, presets and the procedural world (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from wildbench.core.geometry import camera_centers, rotation_angle
from wildbench.data.synth.paths import MIN_LENGTH, PRESETS, build_path, frame_poses
from wildbench.data.synth.world import build_world


def _poses(preset: str, frames: int, seed: int = 0):
    path = build_path(preset, frames=frames, fps=10.0, seed=seed)
    R, t, _ = frame_poses(path, frames, seed=seed)
    return path, R, t


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_presets_are_long_enough_and_scale_with_frames(preset):
    lengths = []
    for frames in (10, 300, 1000):
        path, R, t = _poses(preset, frames)
        C = camera_centers(R, t)
        walked = np.linalg.norm(np.diff(C[:, :2], axis=0), axis=1).sum()
        assert path.length >= MIN_LENGTH and walked >= 0.9 * MIN_LENGTH
        assert path.duration >= frames / 10.0
        assert np.all(np.isfinite(C)) and np.allclose(np.linalg.det(R), 1.0)
        lengths.append(path.length)
    assert lengths[2] > 2.0 * lengths[1] and lengths[1] >= lengths[0]  # 1000 vs 300 frames


def test_rotation_preset_turns_in_place_repeatedly():
    _, R, t = _poses("rotation", 400)
    C = camera_centers(R, t)
    still = np.linalg.norm(np.diff(C, axis=0), axis=1) < 1e-9
    # spans of frames where the camera centre does not move at all (pure rotation)
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(int), 0]))
    spans = [(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= 5]
    angles = [np.rad2deg(rotation_angle(R[b] @ R[a].T)[0]) for a, b in spans]
    assert len(spans) >= 4
    assert all(80 <= a <= 185 for a in angles), angles


def test_loop_returns_to_start_every_lap():
    _, R, t = _poses("loop", 600)
    C = camera_centers(R, t)
    assert np.linalg.norm(C[-1] - C[0]) < 0.05
    near = np.linalg.norm(C[:, :2] - C[0, :2], axis=1) < 0.3
    returns = np.flatnonzero(np.diff(near.astype(int)) == 1)
    assert len(returns) >= 1  # at least one more pass through the start besides the end
    assert rotation_angle(R[-1] @ R[0].T)[0] < np.deg2rad(5)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_presets_have_no_cut(preset):
    """The view never jumps between two frames (a cut no tracker can follow): at about 10 frames/s of path
    time the camera turns less than 15 degrees per frame, segment joins included."""
    for frames in (300, 1000):
        _, R, _ = _poses(preset, frames)
        step = rotation_angle(np.einsum("nij,nkj->nik", R[1:], R[:-1]))
        assert np.degrees(step).max() < 15.0, (frames, int(np.argmax(step)))


def test_drone_and_far_presets():
    path, R, t = _poses("drone", 200)
    assert camera_centers(R, t)[:, 2].min() > 25.0
    world = build_world(path, 0)
    heights = np.concatenate([m.arrays()["vertices"][:, 2] for k, m in world.meshes.items() if k == "roof"])
    assert heights.max() < 25.0 and len(world.buildings) > 50
    path, R, t = _poses("far", 200)
    world = build_world(path, 0)
    C = camera_centers(R, t)
    r = world.buildings
    dx = np.maximum(np.maximum(r[:, None, 0] - C[None, :, 0], C[None, :, 0] - r[:, None, 2]), 0)
    dy = np.maximum(np.maximum(r[:, None, 1] - C[None, :, 1], C[None, :, 1] - r[:, None, 3]), 0)
    assert np.hypot(dx, dy).min() > 44.0 and len(r) > 20


def test_world_faces_have_their_own_textures_and_textureless_walls_exist():
    path, _, _ = _poses("textureless", 200)
    world = build_world(path, 0)
    uvs = []
    for name, mesh in world.meshes.items():
        if name.startswith("facade"):
            uv = mesh.arrays()["uv"].reshape(-1, 4, 2)
            uvs += [(name, *np.round(q, 5).ravel()) for q in uv]
    assert len(uvs) > 40 and len(set(uvs)) == len(uvs)  # no two faces show the same texture region
    flat = world.meshes["flat"].arrays()
    building = world.meshes["flat"].arrays()["label"] == 3
    assert building.sum() // 2 > len(uvs) // 2  # this preset: most walls textureless
    assert flat["vertices"].shape[0] == flat["colour"].shape[0]


def test_actors_move_and_worlds_are_seeded():
    path, _, _ = _poses("crowd", 200)
    world = build_world(path, 0)
    peds = [a for a in world.actors if a.kind == "pedestrian"]
    assert len(peds) > 30
    a, b = world.actor_vertices(1.0), world.actor_vertices(2.0)
    moved = np.linalg.norm(a["pedestrian"] - b["pedestrian"], axis=1)
    assert np.median(moved) > 0.5
    again = build_world(build_path("crowd", frames=200, fps=10.0, seed=0), 0)
    np.testing.assert_array_equal(again.meshes["roof"].arrays()["vertices"], world.meshes["roof"].arrays()["vertices"])
    other = build_world(build_path("crowd", frames=200, fps=10.0, seed=1), 1)
    assert len(other.buildings) != len(world.buildings) or not np.allclose(other.buildings, world.buildings)
