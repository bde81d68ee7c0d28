"""Rigid-body helpers and every convention change used in the project.

Inside wildbench poses are **world-to-camera** with OpenCV camera axes
(x right, y down, z forward), exactly as COLMAP stores them:
``x_cam = R @ x_world + t``.  Arrays are batched: ``R`` has shape (N, 3, 3)
and ``t`` shape (N, 3).  Conversions to other conventions live here and
nowhere else:

* TUM / evo trajectory files: camera-to-world, quaternion ``qx qy qz qw``.
* mitsuba ``look_at``: camera-to-world with +X left, +Y up, +Z forward.
* nerfstudio / OpenGL: camera-to-world with +X right, +Y up, +Z backward.
* TartanAir: camera-to-world of an NED camera body (+X forward, +Y right, +Z down).
* EuRoC: quaternions stored ``w x y z``.
"""

from __future__ import annotations

import numpy as np

#: OpenCV camera axes expressed in mitsuba's camera frame (x and y flipped).
MITSUBA_FROM_OPENCV = np.diag([-1.0, -1.0, 1.0])
#: OpenCV camera axes expressed in OpenGL's camera frame (y and z flipped).
OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])
#: OpenCV camera axes expressed in an NED camera body frame (x forward, y right, z down; TartanAir).
NED_FROM_OPENCV = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def as_batch(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``R`` as (N, 3, 3) and ``t`` as (N, 3) float64 arrays."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
    if len(R) != len(t):
        raise ValueError(f"{len(R)} rotations but {len(t)} translations")
    return R, t


def invert(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert rigid transforms: (R, t) -> (R^T, -R^T t). Works both ways
    between world-to-camera and camera-to-world."""
    R, t = as_batch(R, t)
    Rt = np.transpose(R, (0, 2, 1))
    return Rt, -np.einsum("nij,nj->ni", Rt, t)


def camera_centers(R_w2c: np.ndarray, t_w2c: np.ndarray) -> np.ndarray:
    """Camera centres in world coordinates, C = -R^T t, shape (N, 3)."""
    return invert(R_w2c, t_w2c)[1]


def compose(R_a, t_a, R_b, t_b) -> tuple[np.ndarray, np.ndarray]:
    """Compose transforms: (a ∘ b)(x) = R_a (R_b x + t_b) + t_a."""
    R_a, t_a = as_batch(R_a, t_a)
    R_b, t_b = as_batch(R_b, t_b)
    return R_a @ R_b, np.einsum("nij,nj->ni", R_a, t_b) + t_a


def quat_xyzw_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) in ``x y z w`` order (normalised here) to rotation matrices (N, 3, 3)."""
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) to unit quaternions ``x y z w`` with w >= 0 (Markley's method: built
    from the largest of the diagonal and the trace, so it stays accurate near 180 degrees)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R[:, 0].T, R[:, 1].T, R[:, 2].T
    trace = r00 + r11 + r22
    candidates = np.stack([  # (N, 4 candidates, x y z w), one led by each of x, y, z, w
        np.stack([1 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12], axis=1),
        np.stack([r01 + r10, 1 - r00 + r11 - r22, r12 + r21, r02 - r20], axis=1),
        np.stack([r02 + r20, r12 + r21, 1 - r00 - r11 + r22, r10 - r01], axis=1),
        np.stack([r21 - r12, r02 - r20, r10 - r01, 1 + trace], axis=1),
    ], axis=1)
    choice = np.argmax(np.stack([r00, r11, r22, trace], axis=1), axis=1)
    q = candidates[np.arange(len(R)), choice]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, 3:4] < 0, -1.0, 1.0)


def tum_to_w2c(position: np.ndarray, q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TUM camera-to-world (position, quaternion) to world-to-camera (R, t)."""
    R_c2w = quat_xyzw_to_matrix(q_xyzw)
    return invert(R_c2w, np.asarray(position, dtype=np.float64).reshape(-1, 3))


def w2c_to_tum(R_w2c: np.ndarray, t_w2c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R, t) to TUM camera-to-world (position, quaternion xyzw)."""
    R_c2w, position = invert(R_w2c, t_w2c)
    return position, matrix_to_quat_xyzw(R_c2w)


def mitsuba_c2w_to_w2c(T_c2w_mitsuba: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """mitsuba sensor ``to_world`` 4x4 matrices (N, 4, 4) to OpenCV world-to-camera."""
    T = np.asarray(T_c2w_mitsuba, dtype=np.float64).reshape(-1, 4, 4)
    R_c2w = T[:, :3, :3] @ MITSUBA_FROM_OPENCV
    return invert(R_c2w, T[:, :3, 3])


def w2c_to_mitsuba_c2w(R_w2c: np.ndarray, t_w2c: np.ndarray) -> np.ndarray:
    """OpenCV world-to-camera to mitsuba ``to_world`` 4x4 matrices (N, 4, 4)."""
    R_c2w, C = invert(R_w2c, t_w2c)
    T = np.tile(np.eye(4), (len(C), 1, 1))
    T[:, :3, :3] = R_c2w @ MITSUBA_FROM_OPENCV
    T[:, :3, 3] = C
    return T


def w2c_to_opengl_c2w(R_w2c: np.ndarray, t_w2c: np.ndarray) -> np.ndarray:
    """OpenCV world-to-camera to OpenGL/nerfstudio camera-to-world 4x4 (N, 4, 4)."""
    R_c2w, C = invert(R_w2c, t_w2c)
    T = np.tile(np.eye(4), (len(C), 1, 1))
    T[:, :3, :3] = R_c2w @ OPENGL_FROM_OPENCV
    T[:, :3, 3] = C
    return T


def opengl_c2w_to_w2c(T_c2w_opengl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenGL/nerfstudio camera-to-world 4x4 to OpenCV world-to-camera."""
    T = np.asarray(T_c2w_opengl, dtype=np.float64).reshape(-1, 4, 4)
    return invert(T[:, :3, :3] @ OPENGL_FROM_OPENCV, T[:, :3, 3])


def quat_wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) stored ``w x y z`` (EuRoC) to ``x y z w``."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(-1, 4)
    return q[:, [1, 2, 3, 0]]


def quat_xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) ``x y z w`` to the ``w x y z`` order EuRoC stores."""
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)
    return q[:, [3, 0, 1, 2]]


def ned_c2w_to_w2c(position: np.ndarray, q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TartanAir camera-to-world poses of an NED camera body to OpenCV world-to-camera.

    Only the camera axes change; the world frame is kept as given (NED, z down).
    """
    R_c2w = quat_xyzw_to_matrix(q_xyzw) @ NED_FROM_OPENCV
    return invert(R_c2w, np.asarray(position, dtype=np.float64).reshape(-1, 3))

def look_at_w2c(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)
                ) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera pose (OpenCV axes) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world up direction; the image y axis points against it.
    Batched over leading dimension of ``eye``/``target``.
    """
    eye = np.asarray(eye, dtype=np.float64).reshape(-1, 3)
    target = np.broadcast_to(np.asarray(target, dtype=np.float64).reshape(-1, 3), eye.shape)
    up = np.broadcast_to(np.asarray(up, dtype=np.float64).reshape(-1, 3), eye.shape)
    z = target - eye
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(z, up)
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R_c2w = np.stack([x, y, z], axis=2)
    return invert(R_c2w, eye)


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices (N, 3, 3) of vectors (N, 3): ``hat(w) @ x == cross(w, x)``."""
    w = np.asarray(w, dtype=np.float64).reshape(-1, 3)
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -w[:, 2], w[:, 1]
    K[:, 1, 0], K[:, 1, 2] = w[:, 2], -w[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -w[:, 1], w[:, 0]
    return K


def fundamental_from_pose(K1: np.ndarray, K2: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Fundamental matrices (N, 3, 3) of relative poses ``x2 = R x1 + t`` (N, 3, 3), (N, 3) between cameras
    ``K1`` and ``K2`` (3, 3): ``p2^T F p1 = 0`` for pixels p1, p2 of one point.  Zero where ``t`` is zero."""
    R, t = as_batch(R, t)
    E = hat(t) @ R
    return np.linalg.inv(K2).T[None] @ E @ np.linalg.inv(K1)[None]


def sampson_distance(F: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """First-order geometric distance (pixels) of matches ``p1`` -> ``p2`` (M, 2) to the epipolar geometry ``F``
    (3, 3); infinite where F constrains nothing (a zero F)."""
    x1 = np.concatenate([np.asarray(p1, np.float64), np.ones((len(p1), 1))], axis=1)
    x2 = np.concatenate([np.asarray(p2, np.float64), np.ones((len(p2), 1))], axis=1)
    Fx1 = x1 @ F.T
    Ftx2 = x2 @ F
    num = np.einsum("mi,mi->m", x2, Fx1) ** 2
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = num / den
    return np.sqrt(np.where(den > 0, d2, np.inf))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle in radians of each matrix in (N, 3, 3)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    cos = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def check_rotations(R: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Boolean mask of matrices that are proper rotations within ``atol``."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    ortho = np.abs(R @ np.transpose(R, (0, 2, 1)) - np.eye(3)).max(axis=(1, 2)) < atol
    return ortho & (np.abs(np.linalg.det(R) - 1.0) < atol)
