"""Sliding-window bundle adjustment over SE(3) poses and patch inverse depths.

Minimises the reprojection error of paper Eq. 1: for every edge (patch k of
host frame i observed in frame j) the residual is
``r = Pi(G_j G_i^-1 Pi^-1(x_ik, d_ik)) - x_hat_ikj`` in pixels, weighted by the
correspondence confidence and a robust loss (Huber or Cauchy, by IRLS).
Levenberg-Marquardt on the normal equations; every patch has one inverse
depth, so the depth block is diagonal and is eliminated with the Schur
complement, leaving a dense 6m x 6m reduced camera system (m = free poses,
<= the optimisation window).  Everything is vectorised over edges: per-edge
6x6 blocks are summed per (host, target) pair with ``np.add.reduceat`` after
one sort, per-patch terms with ``np.bincount``.

Gauge: poses with ``free == False`` are held fixed (at least one must be).
When exactly one fixed pose takes part, the monocular scale is free too; it
is fixed explicitly by ``scale_anchor = (a, b)``: the distance between the
centres of fixed pose ``a`` and free pose ``b`` is kept constant (a linear
constraint on b's translation step, then an exact rescaling after each step).
When the fixed poses share one centre (a turn in place, a pan) the scale is
free whatever their number; ``gauge_inv_depth`` then fixes it by convention:
after each step the free part of the map is scaled about that centre so that
the median inverse depth of the problem's patches is this value (a scaling
about the common centre leaves every residual unchanged), or, with
``gauge_targets``, so that the chosen patches sit at their target depths in
the median (the ground's depths through a turn in place).

Extra per-patch residuals on the inverse depth (part 2's depth prior,
``DepthPrior``: ``sqrt(w) * (d - value)``) only add to the diagonal depth
block and its gradient, so they enter without any change of structure.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg

from reconstructors.wildslam.lie import left_update, relative


@dataclass(kw_only=True)
class BAProblem:
    """A compact BA problem: only the frames and patches that edges use."""

    R: np.ndarray  # (F, 3, 3) world-to-camera rotations
    t: np.ndarray  # (F, 3)
    free: np.ndarray  # (F,) bool: pose is optimised
    host: np.ndarray  # (P,) frame index (into R/t) of each patch
    bearing: np.ndarray  # (P, 3) normalised ray [x, y, 1] of the patch centre in its host
    inv_depth: np.ndarray  # (P,) inverse depth
    edge_patch: np.ndarray  # (E,) patch index
    edge_frame: np.ndarray  # (E,) target frame index (into R/t)
    target: np.ndarray  # (E, 2) observed pixel position in the target frame
    weight: np.ndarray  # (E,) confidence >= 0
    K: tuple[float, float, float, float]  # fx, fy, cx, cy
    #: (fixed frame, free frame) whose centre distance fixes the monocular scale, or None.
    scale_anchor: tuple[int, int] | None = None
    #: Median inverse depth that fixes the scale when the fixed poses share one centre, or None.
    gauge_inv_depth: float | None = None
    #: (P,) inverse depth per patch (NaN: none), or None: with ``gauge_inv_depth`` set, the scale is fixed
    #: instead so that the median ratio of these patches' inverse depths to their targets is 1.
    gauge_targets: np.ndarray | None = None
    #: (F,) bool or None: free poses whose centre is held (only their rotation is optimised).
    rotation_only: np.ndarray | None = None


@dataclass(kw_only=True)
class DepthPrior:
    """Per-patch prior residual ``sqrt(weight) * (inv_depth[patch] - value)``."""

    patch: np.ndarray
    value: np.ndarray
    weight: np.ndarray


@dataclass(kw_only=True)
class BAOptions:
    iterations: int = 2
    robust: Literal["huber", "cauchy", "none"] = "huber"
    robust_scale: float = 1.5  # pixels
    lm_lambda: float = 1e-4
    min_inv_depth: float = 1e-4
    max_inv_depth: float = 1e3


@dataclass(kw_only=True)
class BAResult:
    R: np.ndarray
    t: np.ndarray
    inv_depth: np.ndarray
    costs: list[float] = field(default_factory=list)
    residual: np.ndarray | None = None  # (E,) final pixel residual norms (inf where behind the camera)
    accepted: int = 0


def _robust(sq: np.ndarray, kind: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Robust cost rho(s) and IRLS weight rho'(s) for squared norms ``sq``."""
    if kind == "none":
        return sq, np.ones_like(sq)
    s2 = scale * scale
    if kind == "huber":
        norm = np.sqrt(sq)
        inside = norm <= scale
        return np.where(inside, sq, 2.0 * scale * norm - s2), np.where(inside, 1.0, scale / np.maximum(norm, 1e-12))
    return s2 * np.log1p(sq / s2), 1.0 / (1.0 + sq / s2)


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product (N, a, b) x (N, b) -> (N, a), without einsum/BLAS overhead."""
    return np.sum(M * v[:, None, :], axis=2)


def _jtj(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Batched ``A^T B`` for (N, 2, a) and (N, 2, b) -> (N, a, b) (two residual rows)."""
    return A[:, 0, :, None] * B[:, 0, None, :] + A[:, 1, :, None] * B[:, 1, None, :]


class _Linearisation:
    """Residuals (and optionally Jacobians) of all edges at one estimate."""

    def __init__(self, pb: BAProblem, R: np.ndarray, t: np.ndarray, d: np.ndarray, jacobians: bool):
        fx, fy, cx, cy = pb.K
        p = pb.edge_patch
        h, j = pb.host[p], pb.edge_frame
        R_fr, t_fr = relative(R[:, None], t[:, None], R[None], t[None])  # all frame pairs (F, F): cheap, F small
        R_jh, t_jh = R_fr[j, h], t_fr[j, h]
        X = pb.bearing[p]
        dp = d[p]
        P = _mv(R_jh, X) + t_jh * dp[:, None]
        Z = P[:, 2]
        self.valid = Z > 1e-6 * np.maximum(dp, 1e-12)
        Zs = np.where(self.valid, Z, 1.0)
        iz = 1.0 / Zs
        uv = np.stack([fx * P[:, 0] * iz + cx, fy * P[:, 1] * iz + cy], axis=1)
        self.r = np.where(self.valid[:, None], uv - pb.target, 0.0)
        if not jacobians:
            return
        n = len(p)
        v = self.valid.astype(np.float64)
        # d(uv)/dP rows: [fx/Z, 0, -fx X/Z^2], [0, fy/Z, -fy Y/Z^2]
        a0, a2 = fx * iz * v, -fx * P[:, 0] * iz * iz * v
        b1, b2 = fy * iz * v, -fy * P[:, 1] * iz * iz * v
        # rows of the projection Jacobian times R_jh, written out (Jpi is sparse)
        JR = np.empty((n, 2, 3))
        JR[:, 0] = a0[:, None] * R_jh[:, 0] + a2[:, None] * R_jh[:, 2]
        JR[:, 1] = b1[:, None] * R_jh[:, 1] + b2[:, None] * R_jh[:, 2]
        # target pose: dP = -[P]x w + d v ; host pose: dP = R_jh [X]x w - d R_jh v ; depth: dP = t_jh
        # (row r times [P]x equals the cross product r x P)
        J = np.zeros((n, 2, 12))  # [host | target] per residual row: the pair blocks of normal_equations
        Jh, Jj = J[:, :, :6], J[:, :, 6:]
        Jj[:, 0, :3] = -np.cross(np.stack([a0, np.zeros(n), a2], axis=1), P)
        Jj[:, 1, :3] = -np.cross(np.stack([np.zeros(n), b1, b2], axis=1), P)
        Jj[:, 0, 3], Jj[:, 0, 5] = a0 * dp, a2 * dp
        Jj[:, 1, 4], Jj[:, 1, 5] = b1 * dp, b2 * dp
        Jh[:, 0, :3] = np.cross(JR[:, 0], X)
        Jh[:, 1, :3] = np.cross(JR[:, 1], X)
        Jh[:, :, 3:] = -JR * dp[:, None, None]
        self.J, self.Jj, self.Jh = J, Jj, Jh
        self.Jd = np.stack([a0 * t_jh[:, 0] + a2 * t_jh[:, 2], b1 * t_jh[:, 1] + b2 * t_jh[:, 2]], axis=1)


def _cost(pb: BAProblem, lin: _Linearisation, d: np.ndarray, opts: BAOptions, prior: DepthPrior | None) -> float:
    rho, _ = _robust(np.sum(lin.r**2, axis=1), opts.robust, opts.robust_scale)
    cost = float(np.sum(pb.weight * lin.valid * rho))
    if prior is not None:
        cost += float(np.sum(prior.weight * (d[prior.patch] - prior.value) ** 2))
    return cost


def normal_equations(pb: BAProblem, lin: _Linearisation, d: np.ndarray, opts: BAOptions,
                     prior: DepthPrior | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Blocks of the Gauss-Newton system: ``Hpp (6m,6m), gp (6m,), Hpd (6m,P), Hdd (P,), gd (P,)``
    with ``g = -J^T W r`` (the step solves ``H delta = g``)."""
    n_frames, n_patches = len(pb.R), len(pb.host)
    var = np.full(n_frames, -1, dtype=np.int64)
    var[pb.free] = np.arange(int(pb.free.sum()))
    m = int(pb.free.sum())
    p = pb.edge_patch
    h, j = pb.host[p], pb.edge_frame
    _, irls = _robust(np.sum(lin.r**2, axis=1), opts.robust, opts.robust_scale)
    w = pb.weight * irls * lin.valid
    Wr = w[:, None] * lin.r
    # depth block (diagonal) and its gradient
    Hdd = np.bincount(p, w * np.sum(lin.Jd**2, axis=1), minlength=n_patches)
    gd = -np.bincount(p, np.sum(lin.Jd * Wr, axis=1), minlength=n_patches)
    if prior is not None:
        Hdd += np.bincount(prior.patch, prior.weight, minlength=n_patches)
        gd -= np.bincount(prior.patch, prior.weight * (d[prior.patch] - prior.value), minlength=n_patches)
    Hpp = np.zeros((m, m, 6, 6))
    gp = np.zeros((m, 6))
    Hpd = np.zeros((m, 6, n_patches))
    if m:
        vh, vj = var[h], var[j]
        # per-edge blocks summed per (host, target) pair: one sort, then one 12x12 product per frame pair
        order = np.lexsort((j, h))
        key = (h * n_frames + j)[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        ends = np.r_[starts[1:], len(order)]
        A = lin.J
        presorted = bool(np.all(order[1:] > order[:-1]))  # solve() sorts the edges once
        if not presorted:
            A = A[order]
        A = A.reshape(-1, 12)  # two rows per edge
        WA = A * np.repeat(w[order], 2)[:, None]
        vh_o, vj_o = vh[order], vj[order]
        H4 = Hpp
        for s0, s1 in zip(starts, ends):  # loop over frame pairs (a few hundred), not residuals
            ph, pj = vh_o[s0], vj_o[s0]
            if ph < 0 and pj < 0:
                continue
            B = A[2 * s0:2 * s1].T @ WA[2 * s0:2 * s1]
            if ph >= 0:
                H4[ph, ph] += B[:6, :6]
            if pj >= 0:
                H4[pj, pj] += B[6:, 6:]
            if ph >= 0 and pj >= 0:
                H4[ph, pj] += B[:6, 6:]
                H4[pj, ph] += B[6:, :6]
        g_pair = -(lin.J[:, 0] * Wr[:, :1] + lin.J[:, 1] * Wr[:, 1:])  # (E, 12): host | target
        wJd = w[:, None] * lin.Jd
        c_pair = lin.J[:, 0] * wJd[:, :1] + lin.J[:, 1] * wJd[:, 1:]
        cols = np.arange(6)
        for v, g, c in ((vh, g_pair[:, :6], c_pair[:, :6]), (vj, g_pair[:, 6:], c_pair[:, 6:])):
            sel = v >= 0
            idx = (v[sel, None] * 6 + cols[None]).ravel()
            gp += np.bincount(idx, g[sel].ravel(), minlength=6 * m).reshape(m, 6)
            flat = (idx.reshape(-1, 6) * n_patches + p[sel, None]).ravel()
            Hpd += np.bincount(flat, c[sel].ravel(), minlength=6 * m * n_patches).reshape(m, 6, n_patches)
    Hpp = Hpp.transpose(0, 2, 1, 3).reshape(6 * m, 6 * m)
    return Hpp, gp.reshape(-1), Hpd.reshape(6 * m, n_patches), Hdd, gd


def _gauge_basis(pb: BAProblem, var: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """Basis (6m, k) of the pose steps allowed: those that keep the scale anchor distance (first order) and
    leave the centres of ``rotation_only`` poses where they are; None when every step is allowed."""
    m = int(pb.free.sum())
    rows = []
    if pb.scale_anchor is not None:
        a, b = pb.scale_anchor
        Ca, Cb = -R[a].T @ t[a], -R[b].T @ t[b]
        u = Cb - Ca
        if np.linalg.norm(u) >= 1e-12:
            # exp(xi) T moves the centre by -R^T v, so the distance changes by -(R u).v / |u|
            n = np.zeros(6 * m)
            n[6 * var[b] + 3: 6 * var[b] + 6] = R[b] @ u / np.linalg.norm(u)
            rows.append(n[None])
    if pb.rotation_only is not None:
        held = var[pb.free & pb.rotation_only]  # exp((omega, 0)) T keeps the centre
        cols = (6 * held[:, None] + np.arange(3, 6)[None]).ravel()
        rows.append(np.eye(6 * m)[cols])
    if not rows:
        return None
    C = np.concatenate(rows)
    _, sv, vt = np.linalg.svd(C)
    rank = int(np.sum(sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)))
    return vt[rank:].T


def solve_step(Hpp: np.ndarray, gp: np.ndarray, Hpd: np.ndarray, Hdd: np.ndarray, gd: np.ndarray,
               lam: float, basis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Damped step by the Schur complement on the diagonal depth block."""
    Hdd_l = Hdd * (1.0 + lam) + 1e-9 * (1.0 + Hdd.max(initial=0.0))
    if Hpp.size == 0:
        return np.zeros(0), gd / Hdd_l
    A = Hpp + lam * np.diag(np.diag(Hpp)) + 1e-9 * (1.0 + np.trace(Hpp) / len(Hpp)) * np.eye(len(Hpp))
    inv = 1.0 / Hdd_l
    S = A - (Hpd * inv) @ Hpd.T
    rhs = gp - Hpd @ (inv * gd)
    if basis is not None:
        S, rhs = basis.T @ S @ basis, basis.T @ rhs
    try:
        y = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), rhs)
    except (np.linalg.LinAlgError, ValueError):
        y = np.linalg.lstsq(S, rhs, rcond=None)[0]
    dp = basis @ y if basis is not None else y
    dd = inv * (gd - Hpd.T @ dp)
    return dp, dd


def solve(pb: BAProblem, opts: BAOptions | None = None, prior: DepthPrior | None = None) -> BAResult:
    """Run Levenberg-Marquardt on ``pb``; returns the refined poses and inverse depths."""
    opts = opts or BAOptions()
    if pb.free.all():
        raise ValueError("gauge: at least one pose must be fixed")
    # sort the edges once by (host, target) so that every iteration sums frame-pair blocks in place
    perm = np.lexsort((pb.edge_frame, pb.host[pb.edge_patch]))
    pb = dataclasses.replace(pb, edge_patch=pb.edge_patch[perm], edge_frame=pb.edge_frame[perm],
                             target=pb.target[perm], weight=pb.weight[perm])
    R, t, d = pb.R.copy(), pb.t.copy(), pb.inv_depth.astype(np.float64).copy()
    var = np.full(len(R), -1, dtype=np.int64)
    var[pb.free] = np.arange(int(pb.free.sum()))
    anchor_dist = None
    if pb.scale_anchor is not None:
        a, b = pb.scale_anchor
        if pb.free[a] or not pb.free[b]:
            raise ValueError("scale_anchor must be (fixed frame, free frame)")
        anchor_dist = float(np.linalg.norm(R[b].T @ t[b] - R[a].T @ t[a]))
    lin = _Linearisation(pb, R, t, d, jacobians=opts.iterations > 0)
    cost = _cost(pb, lin, d, opts, prior)
    result = BAResult(R=R, t=t, inv_depth=d, costs=[cost])
    lam = opts.lm_lambda
    for _ in range(opts.iterations):
        if not hasattr(lin, "Jd"):
            lin = _Linearisation(pb, R, t, d, jacobians=True)
        Hpp, gp, Hpd, Hdd, gd = normal_equations(pb, lin, d, opts, prior)
        dp, dd = solve_step(Hpp, gp, Hpd, Hdd, gd, lam, _gauge_basis(pb, var, R, t))
        R_new, t_new = R.copy(), t.copy()
        if len(dp):
            R_new[pb.free], t_new[pb.free] = left_update(R[pb.free], t[pb.free], dp.reshape(-1, 6))
        d_new = np.clip(d + dd, opts.min_inv_depth, opts.max_inv_depth)
        if anchor_dist is not None and anchor_dist > 0:
            R_new, t_new, d_new = _rescale(pb, R_new, t_new, d_new, anchor_dist)
        elif pb.gauge_inv_depth is not None:
            R_new, t_new, d_new = _rescale_to_depth(pb, R_new, t_new, d_new)
        lin_new = _Linearisation(pb, R_new, t_new, d_new, jacobians=False)
        cost_new = _cost(pb, lin_new, d_new, opts, prior)
        if np.isfinite(cost_new) and cost_new <= cost:
            R, t, d, cost, lin = R_new, t_new, d_new, cost_new, lin_new  # Jacobians computed when needed
            lam = max(lam / 3.0, 1e-7)
            result.accepted += 1
        else:
            lam = min(lam * 8.0, 1e6)
        result.costs.append(cost)
    result.R, result.t, result.inv_depth = R, t, d
    residual = np.empty(len(perm))
    residual[perm] = np.where(lin.valid, np.linalg.norm(lin.r, axis=1), np.inf)
    result.residual = residual
    return result


def _rescale_to_depth(pb: BAProblem, R: np.ndarray, t: np.ndarray, d: np.ndarray):
    """Scale the free part of the map about the fixed poses' mean centre so the median inverse depth is
    ``pb.gauge_inv_depth`` (or the median ratio to ``pb.gauge_targets`` is 1)."""
    C = -np.einsum("nji,nj->ni", R, t)
    C0 = C[~pb.free].mean(axis=0)
    if pb.gauge_targets is not None:
        has = np.isfinite(pb.gauge_targets)
        s = float(np.median(d[has] / pb.gauge_targets[has])) if has.any() else 1.0
    else:
        s = float(np.median(d)) / pb.gauge_inv_depth  # type: ignore[operator]
    if not np.isfinite(s) or s <= 0:
        return R, t, d
    C_new = np.where(pb.free[:, None], C0 + s * (C - C0), C)
    t_new = -np.einsum("nij,nj->ni", R, C_new)
    return R, t_new, np.clip(d / s, 1e-12, None)


def _rescale(pb: BAProblem, R: np.ndarray, t: np.ndarray, d: np.ndarray, dist: float):
    """Scale the free part of the map about the fixed anchor so the anchor distance is ``dist``."""
    a, b = pb.scale_anchor  # type: ignore[misc]
    Ca = -R[a].T @ t[a]
    C = -np.einsum("nji,nj->ni", R, t)
    cur = float(np.linalg.norm(C[b] - Ca))
    if cur < 1e-12:
        return R, t, d
    s = dist / cur
    C_new = np.where(pb.free[:, None], Ca + s * (C - Ca), C)
    t_new = -np.einsum("nij,nj->ni", R, C_new)
    return R, t_new, np.clip(d / s, 1e-12, None)
