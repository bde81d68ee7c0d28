"""Batched SO(3)/SE(3) exponentials and pose helpers used by the VO (numpy, no loops).

Poses are world-to-camera ``(R, t)`` as everywhere in wildbench.  An update
``xi = (omega, v)`` acts on the left, in the camera frame:
``T <- exp(xi) T``.
"""

from __future__ import annotations

import numpy as np

from wildbench.core.geometry import hat


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vectors (N, 3) -> matrices (N, 3, 3)."""
    w = np.asarray(w, dtype=np.float64).reshape(-1, 3)
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(theta) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(theta)) / safe**2)
    W = hat(w)
    return np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) -> rotation vectors (N, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)).as_rotvec()


def se3_exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twists (N, 6) = (omega, v) -> (R, t) with the SE(3) left Jacobian V."""
    xi = np.asarray(xi, dtype=np.float64).reshape(-1, 6)
    w, v = xi[:, :3], xi[:, 3:]
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(theta)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (theta - np.sin(theta)) / safe**3)
    W = hat(w)
    V = np.eye(3) + b[:, None, None] * W + c[:, None, None] * (W @ W)
    return so3_exp(w), np.einsum("nij,nj->ni", V, v)


def se3_log(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(R, t) -> twists (N, 6), inverse of :func:`se3_exp`."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
    w = so3_log(R)
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    half = 0.5 * safe
    coef = np.where(small, 1.0 / 12.0, (1.0 - half * np.cos(half) / np.sin(half)) / safe**2)
    W = hat(w)
    Vinv = np.eye(3) - 0.5 * W + coef[:, None, None] * (W @ W)
    return np.concatenate([w, np.einsum("nij,nj->ni", Vinv, t)], axis=1)


def left_update(R: np.ndarray, t: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``exp(xi) * T`` for batched poses."""
    dR, dt = se3_exp(xi)
    return dR @ R, np.einsum("nij,nj->ni", dR, t) + dt


def relative(R_a: np.ndarray, t_a: np.ndarray, R_b: np.ndarray, t_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_a * T_b^-1`` (maps camera b to camera a for world-to-camera poses)."""
    R = R_a @ np.swapaxes(R_b, -1, -2)
    return R, t_a - np.einsum("...ij,...j->...i", R, t_b)


def interpolate(Ra: np.ndarray, ta: np.ndarray, Rb: np.ndarray, tb: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose a fraction ``s`` of the way from pose a to pose b on the SE(3) geodesic:
    ``exp(s log(T_b T_a^-1)) T_a`` (world-to-camera poses)."""
    dR, dt = relative(Rb, tb, Ra, ta)
    ER, Et = se3_exp(s * se3_log(dR, dt))
    return ER[0] @ Ra, ER[0] @ ta + Et[0]
