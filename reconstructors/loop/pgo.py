"""Scale-aware Sim(3) pose-graph optimisation (Strasdat et al. 2010).

Unknowns are world-to-camera similarities ``S_i``.  An edge ``(i, j, D_ij)``
measures ``D_ij ≈ S_i S_j^-1`` (camera j coordinates to camera i
coordinates); its residual is ``r_ij = log(D_ij^-1 S_i S_j^-1)`` (7-vector,
see :mod:`reconstructors.loop.sim3`).  Levenberg-Marquardt on left
perturbations ``S_i <- exp(d_i) S_i``; Jacobians by vectorised central
differences (exact to ~1e-9, and valid far from the solution where the
small-residual approximation ``J ≈ ±I`` is not); the normal equations are
sparse (7N x 7N) and solved with SuperLU.  The gauge (7 DoF of a monocular
Sim(3) graph) is fixed explicitly by holding the poses in ``fixed`` constant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from reconstructors.loop.sim3 import Sim3, exp


@dataclass(kw_only=True)
class PoseGraph:
    """Edges ``i -> j`` with measurements ``D_ij ≈ S_i S_j^-1`` and per-edge information."""

    i: np.ndarray
    j: np.ndarray
    measurement: Sim3
    #: Per-edge information: (E,) scalars or (E, 7, 7) matrices.
    information: np.ndarray
    #: True for loop-closure edges (kept for reporting and robust weighting).
    is_loop: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.i = np.asarray(self.i, dtype=np.int64)
        self.j = np.asarray(self.j, dtype=np.int64)
        self.information = np.asarray(self.information, dtype=np.float64)
        if self.is_loop is None:
            self.is_loop = np.zeros(len(self.i), dtype=bool)

    @staticmethod
    def concat(graphs: list["PoseGraph"]) -> "PoseGraph":
        from reconstructors.loop.sim3 import concat

        info = [np.broadcast_to(g.information[:, None, None] * np.eye(7), (len(g.i), 7, 7))
                if g.information.ndim == 1 else g.information for g in graphs]
        return PoseGraph(i=np.concatenate([g.i for g in graphs]), j=np.concatenate([g.j for g in graphs]),
                         measurement=concat([g.measurement for g in graphs]), information=np.concatenate(info),
                         is_loop=np.concatenate([g.is_loop for g in graphs]))


def relative(poses: Sim3, i: np.ndarray, j: np.ndarray) -> Sim3:
    """``S_i S_j^-1`` for index arrays ``i``, ``j``."""
    return poses[i].compose(poses[j].inverse())


def odometry_edges(poses: Sim3, weight: float = 1.0) -> PoseGraph:
    """Edges between consecutive poses measuring their current relative transforms."""
    n = len(poses)
    i, j = np.arange(n - 1), np.arange(1, n)
    return PoseGraph(i=i, j=j, measurement=relative(poses, i, j), information=np.full(n - 1, weight))


def residuals(poses: Sim3, graph: PoseGraph) -> np.ndarray:
    """(E, 7) residuals ``log(D^-1 S_i S_j^-1)``."""
    return graph.measurement.inverse().compose(relative(poses, graph.i, graph.j)).log()


@dataclass(kw_only=True)
class PgoResult:
    poses: Sim3
    initial_cost: float
    final_cost: float
    iterations: int
    converged: bool


def _jacobians(poses: Sim3, graph: PoseGraph, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """d r / d d_i and d r / d d_j, each (E, 7, 7), by central differences."""
    E = len(graph.i)
    Dinv = graph.measurement.inverse()
    Si, Sj_inv = poses[graph.i], poses[graph.j].inverse()
    Ji, Jj = np.zeros((E, 7, 7)), np.zeros((E, 7, 7))
    for d in range(7):
        step = np.zeros((E, 7))
        step[:, d] = h
        plus, minus = exp(step), exp(-step)
        Ji[:, :, d] = (Dinv.compose(plus.compose(Si)).compose(Sj_inv).log()
                       - Dinv.compose(minus.compose(Si)).compose(Sj_inv).log()) / (2 * h)
        # S_j <- exp(d) S_j  =>  S_j^-1 <- S_j^-1 exp(-d)
        Jj[:, :, d] = (Dinv.compose(Si).compose(Sj_inv.compose(minus)).log()
                       - Dinv.compose(Si).compose(Sj_inv.compose(plus)).log()) / (2 * h)
    return Ji, Jj


def _whitening(graph: PoseGraph) -> np.ndarray:
    """(E, 7, 7) matrices L^T with L L^T = information."""
    info = graph.information
    if info.ndim == 1:
        return np.sqrt(info)[:, None, None] * np.eye(7)
    return np.transpose(np.linalg.cholesky(info), (0, 2, 1))


def _cost(poses: Sim3, graph: PoseGraph, L_t: np.ndarray, huber: float | None) -> tuple[float, np.ndarray]:
    r = np.einsum("eab,eb->ea", L_t, residuals(poses, graph))
    norm = np.linalg.norm(r, axis=1)
    if huber is None:
        return float(0.5 * (norm ** 2).sum()), np.ones(len(norm))
    quadratic = norm <= huber
    cost = np.where(quadratic, 0.5 * norm ** 2, huber * (norm - 0.5 * huber))
    weights = np.where(quadratic, 1.0, huber / np.maximum(norm, 1e-12))
    return float(cost.sum()), weights


def optimize(poses: Sim3, graph: PoseGraph, fixed: list[int] | np.ndarray = (0,), iterations: int = 50,
             huber: float | None = None, tolerance: float = 1e-10) -> PgoResult:
    """Levenberg-Marquardt on the pose graph; poses in ``fixed`` stay constant (the gauge)."""
    n = len(poses)
    fixed = np.unique(np.asarray(fixed, dtype=np.int64))
    if len(fixed) == 0:
        raise ValueError("a Sim(3) pose graph needs at least one fixed pose to fix its gauge")
    free = np.setdiff1d(np.arange(n), fixed)
    column_of = np.full(n, -1)
    column_of[free] = np.arange(len(free))
    L_t = _whitening(graph)
    cost, weights = _cost(poses, graph, L_t, huber)
    initial = cost
    lam = 1e-4
    converged = False
    it = 0
    for it in range(1, iterations + 1):
        r = np.einsum("eab,eb->ea", L_t, residuals(poses, graph)) * np.sqrt(weights)[:, None]
        Ji, Jj = _jacobians(poses, graph)
        Ji = np.einsum("eab,ebc->eac", L_t, Ji) * np.sqrt(weights)[:, None, None]
        Jj = np.einsum("eab,ebc->eac", L_t, Jj) * np.sqrt(weights)[:, None, None]
        rows, cols, vals = [], [], []
        E = len(graph.i)
        row_base = (np.arange(E) * 7)[:, None, None] + np.arange(7)[None, :, None]
        for J, idx in ((Ji, graph.i), (Jj, graph.j)):
            col = column_of[idx]
            keep = col >= 0
            col_base = (col[keep] * 7)[:, None, None] + np.arange(7)[None, None, :]
            rows.append(np.broadcast_to(row_base[keep], (keep.sum(), 7, 7)).ravel())
            cols.append(np.broadcast_to(col_base, (keep.sum(), 7, 7)).ravel())
            vals.append(J[keep].ravel())
        J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(7 * E, 7 * len(free)))
        H = (J.T @ J).tocsc()
        g = J.T @ r.ravel()
        diag = H.diagonal()
        while True:
            A = H + sp.diags(lam * (diag + 1e-9))
            delta = spla.spsolve(A.tocsc(), -g).reshape(-1, 7)
            step = np.zeros((n, 7))
            step[free] = delta
            candidate = exp(step).compose(poses)
            new_cost, new_weights = _cost(candidate, graph, L_t, huber)
            if new_cost < cost:
                improvement = cost - new_cost
                poses, cost, weights = candidate, new_cost, new_weights
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
            if lam > 1e8:
                improvement = 0.0
                break
        if improvement <= tolerance * max(cost, 1e-300) or np.abs(delta).max() < 1e-12:
            converged = True
            break
    return PgoResult(poses=poses, initial_cost=initial, final_cost=cost, iterations=it, converged=converged)


def se3_from_sim3(poses: Sim3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid world-to-camera poses of corrected similarities and the per-frame depth scale.

    ``x_c = s R x_w + t`` equals ``s (R x_w + t / s)``: the rigid pose is
    ``(R, t / s)`` and camera-frame points (patch depths) of frame i scale by
    ``1 / s_i`` (inverse depths by ``s_i``).
    """
    return poses.R.copy(), poses.t / poses.s[:, None], 1.0 / poses.s
