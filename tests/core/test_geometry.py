import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wildbench.core import geometry as g


@pytest.fixture
def poses():
    rng = np.random.default_rng(3)
    R = Rotation.random(20, random_state=1).as_matrix()
    t = rng.normal(size=(20, 3))
    return R, t


def test_invert_roundtrip(poses):
    R, t = poses
    R2, t2 = g.invert(*g.invert(R, t))
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_camera_center_projects_to_origin(poses):
    R, t = poses
    C = g.camera_centers(R, t)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, C) + t, 0.0, atol=1e-12)


def test_tum_roundtrip(poses):
    R, t = poses
    position, q = g.w2c_to_tum(R, t)
    assert np.all(q[:, 3] >= 0)
    R2, t2 = g.tum_to_w2c(position, q)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_mitsuba_convention_axes():
    # mitsuba look_at frame: +X left, +Y up, +Z forward.  A camera at the origin looking along +Y (world z up)
    # in mitsuba has to_world columns X=(-1,0,0), Y=(0,0,1), Z=(0,1,0).
    T = np.eye(4)
    T[:3, :3] = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]).T
    R, t = g.mitsuba_c2w_to_w2c(T)
    R_ref, t_ref = g.look_at_w2c([0, 0, 0], [0, 1, 0], up=(0, 0, 1))
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    np.testing.assert_allclose(g.w2c_to_mitsuba_c2w(R, t), T[None], atol=1e-12)


def test_look_at_opencv_axes():
    R, t = g.look_at_w2c([1.0, 2.0, 3.0], [1.0, 5.0, 3.0], up=(0, 0, 1))
    # world +Y is forward (camera +z), world +Z is up (camera -y), world +X is right (camera +x)
    np.testing.assert_allclose(R[0] @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R[0] @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[0] @ [1, 0, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g.camera_centers(R, t)[0], [1, 2, 3], atol=1e-12)


def test_opengl_roundtrip(poses):
    R, t = poses
    T = g.w2c_to_opengl_c2w(R, t)
    np.testing.assert_allclose(T[:, :3, 2], -g.invert(R, t)[0][:, :, 2], atol=1e-12)  # OpenGL looks down -z
    R2, t2 = g.opengl_c2w_to_w2c(T)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_check_rotations(poses):
    R, _ = poses
    bad = R.copy()
    bad[3] *= 1.1
    assert g.check_rotations(R).all()
    assert g.check_rotations(bad).tolist().count(False) == 1


def test_quaternion_conversions_agree_with_scipy():
    from scipy.spatial.transform import Rotation

    from wildbench.core.geometry import matrix_to_quat_xyzw, quat_xyzw_to_matrix

    rot = Rotation.random(500, random_state=3)
    # near 180 degrees and the identity too, where a trace-only formula loses precision
    extra = Rotation.from_rotvec(np.array([[np.pi - 1e-9, 0, 0], [0, np.pi, 0], [0, 0, 1e-12], [1, 2, 2]]) * [[1], [1], [1], [np.pi / 3]])
    R = np.concatenate([rot.as_matrix(), extra.as_matrix()])
    q_ref = Rotation.from_matrix(R).as_quat()
    q_ref *= np.where(q_ref[:, 3:4] < 0, -1.0, 1.0)
    q = matrix_to_quat_xyzw(R)
    # q and -q are the same rotation (w = 0 leaves the sign open)
    np.testing.assert_allclose(np.abs(np.sum(q * q_ref, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_xyzw_to_matrix(q_ref), R, atol=1e-12)
    np.testing.assert_allclose(quat_xyzw_to_matrix(2.0 * q_ref), R, atol=1e-12)  # normalised first
