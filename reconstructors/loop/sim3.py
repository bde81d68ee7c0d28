"""Batched Sim(3) Lie group: similarity transforms ``x -> s R x + t``.

Elements are stored as ``(s, R, t)`` arrays of shapes (N,), (N, 3, 3), (N, 3).
The tangent vector is ``xi = [v (3), w (3), sigma]``: translation part,
rotation vector and log-scale, so that the 4x4 matrix of ``exp(xi)`` equals
``expm([[hat(w) + sigma I, v], [0, 0]])`` (Strasdat et al., "Scale drift-aware
large scale monocular SLAM", 2010).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from wildbench.core.geometry import hat

_EPS = 1e-8


def _w_coefficients(theta: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of ``W = A K + B K^2 + C I`` (the V matrix of sim(3))."""
    scale = np.exp(sigma)
    small_s = np.abs(sigma) < _EPS
    small_t = theta < _EPS
    th = np.where(small_t, 1.0, theta)
    sg = np.where(small_s, 1.0, sigma)
    th2, sg2 = th * th, sg * sg
    C = np.where(small_s, 1.0, (scale - 1.0) / sg)
    # sigma ~ 0
    A0 = np.where(small_t, 0.5, (1.0 - np.cos(th)) / th2)
    B0 = np.where(small_t, 1.0 / 6.0, (th - np.sin(th)) / (th2 * th))
    # theta ~ 0, sigma != 0
    A1 = ((sg - 1.0) * scale + 1.0) / sg2
    B1 = (scale * 0.5 * sg2 + scale - 1.0 - sg * scale) / (sg2 * sg)
    # general case
    a, b, c = scale * np.sin(th), scale * np.cos(th), th2 + sg2
    A2 = (a * sg + (1.0 - b) * th) / (th * c)
    B2 = (C - ((b - 1.0) * sg + a * th) / c) / th2
    A = np.where(small_s, A0, np.where(small_t, A1, A2))
    B = np.where(small_s, B0, np.where(small_t, B1, B2))
    return A, B, C


def _w_matrix(w: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    K = hat(w)
    A, B, C = _w_coefficients(np.linalg.norm(w, axis=1), sigma)
    return A[:, None, None] * K + B[:, None, None] * (K @ K) + C[:, None, None] * np.eye(3)


@dataclass(kw_only=True)
class Sim3:
    """A batch of similarity transforms ``x -> s R x + t``."""

    s: np.ndarray
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        self.s = np.asarray(self.s, dtype=np.float64).reshape(-1)
        self.R = np.asarray(self.R, dtype=np.float64).reshape(-1, 3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.s)

    def __getitem__(self, index) -> "Sim3":
        return Sim3(s=self.s[index], R=self.R[index], t=self.t[index])

    @classmethod
    def identity(cls, n: int) -> "Sim3":
        return cls(s=np.ones(n), R=np.tile(np.eye(3), (n, 1, 1)), t=np.zeros((n, 3)))

    @classmethod
    def from_se3(cls, R: np.ndarray, t: np.ndarray) -> "Sim3":
        R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
        return cls(s=np.ones(len(R)), R=R, t=t)

    def compose(self, other: "Sim3") -> "Sim3":
        """``self ∘ other``: apply ``other`` first."""
        return Sim3(s=self.s * other.s, R=self.R @ other.R,
                    t=self.s[:, None] * np.einsum("nij,nj->ni", self.R, other.t) + self.t)

    def inverse(self) -> "Sim3":
        Rt = np.transpose(self.R, (0, 2, 1))
        return Sim3(s=1.0 / self.s, R=Rt, t=-np.einsum("nij,nj->ni", Rt, self.t) / self.s[:, None])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points (N, 3) by the matching element (or by one element broadcast)."""
        return self.s[:, None] * np.einsum("nij,nj->ni", self.R, points) + self.t

    def matrix(self) -> np.ndarray:
        M = np.tile(np.eye(4), (len(self), 1, 1))
        M[:, :3, :3] = self.s[:, None, None] * self.R
        M[:, :3, 3] = self.t
        return M

    def log(self) -> np.ndarray:
        """Tangent vectors (N, 7) ``[v, w, sigma]``."""
        w = Rotation.from_matrix(self.R).as_rotvec()
        sigma = np.log(self.s)
        v = np.linalg.solve(_w_matrix(w, sigma), self.t[..., None])[..., 0]
        return np.concatenate([v, w, sigma[:, None]], axis=1)


def exp(xi: np.ndarray) -> Sim3:
    """Sim(3) elements of tangent vectors (N, 7) ``[v, w, sigma]``."""
    xi = np.asarray(xi, dtype=np.float64).reshape(-1, 7)
    v, w, sigma = xi[:, :3], xi[:, 3:6], xi[:, 6]
    R = Rotation.from_rotvec(w).as_matrix()
    t = np.einsum("nij,nj->ni", _w_matrix(w, sigma), v)
    return Sim3(s=np.exp(sigma), R=R, t=t)


def concat(items: list[Sim3]) -> Sim3:
    return Sim3(s=np.concatenate([x.s for x in items]), R=np.concatenate([x.R for x in items]),
                t=np.concatenate([x.t for x in items]))
