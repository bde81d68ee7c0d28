"""Evaluate a run folder: :func:`evaluate_run` -> :class:`RunMetrics` -> ``metrics.json``.

``evaluate_run(run_dir, sequence=None, config=None)`` reads ``result.json`` and
``models/`` (and the sequence's ground truth and GPS when it has them; without a
``sequence`` argument the path recorded in ``result.json`` is tried).  A run
whose status is not ``ok`` gives metrics with that status and failure-aware
scores (nothing registered, every frame ``run_failed``), never an exception.  Each frame outside the
largest model has a reason (:mod:`metrics.unregistered`): counted per kind in the flat columns, listed
per frame (``unregistered_frames``: frame, kind, reason) in ``metrics.json``'s full dict.  Definitions are in
:mod:`metrics.robustness`, :mod:`metrics.accuracy` and :mod:`metrics.gps` and are printed by
:meth:`MetricsConfig.describe`.

Flat columns (:meth:`RunMetrics.to_flat`; every key is always present, ``None``
when it does not apply, except that stage columns depend on the method's stages
and AUC columns on ``auc_thresholds_deg``; lengths in ground-truth units, metres):

* ``status``: run status: ok, failed, timeout, oom, killed
* ``error``: first line of the run's error, or None
* ``method``, ``label``, ``seed``, ``reference``, ``sequence``: what was run (reference: oracle-like)
* ``n_frames``: frames in the sequence
* ``n_registered``: sequence frames registered in the largest model
* ``n_registered_all``: sequence frames registered in any model
* ``n_models``: models with at least one registered frame
* ``model_sizes``: registered frames per model, ``;``-separated, largest first
* ``n_breaks``: translation breaks in the largest model
* ``break_frames``: their frame indices (last frame before each jump), ``;``-separated
* ``n_breaks_all``: translation breaks summed over all models
* ``n_outliers``: frames of the largest model thrown off the path and back (beyond the paper)
* ``outlier_frames``: their frame indices, ``;``-separated
* ``n_rotation_jumps``: rotation jumps in the largest model
* ``rotation_jump_frames``: their frame indices, ``;``-separated
* ``travel_over_depth``: camera travel of the largest model over its scene depth (:mod:`metrics.robustness`;
  None without 3D points); below ``robustness.LOW_TRAVEL`` a note says its breaks are jitter
* ``unregistered_reasons``: frames not in the largest model per reason kind, ``kind=count`` ``;``-separated,
  kinds sorted (``in_other_model``, ``not_registered``, ``run_failed`` or the reconstructor's own kinds from
  ``details.unregistered_frames``; see :mod:`metrics.unregistered`), None when the largest model has every frame
* ``wall_s``, ``cpu_s``, ``peak_rss_mb``: whole-run time and memory (result.json)
* ``time_<stage>_s``, ``cpu_<stage>_s``: wall / CPU seconds per stage
* ``has_gt``: ground-truth poses were available
* ``n_gt_frames``: frames with ground-truth poses
* ``alignment``: alignment used for ATE/RPE: none, se3, sim3
* ``ate_rmse``, ``ate_mean``, ``ate_median``, ``ate_max``, ``ate_std``: ATE of the largest model
* ``ate_rot_deg``: RMS orientation error of the largest model after alignment (degrees)
* ``ate_rmse_pct_path``: ate_rmse / path_length * 100
* ``ate_rmse_all_models``: RMSE over all models, each aligned on its own
* ``sim3_scale``: scale of the alignment (1 for none/se3)
* ``rpe_trans``, ``rpe_trans_mean``: RMSE / mean translational RPE of the largest model
* ``rpe_rot_deg``, ``rpe_rot_mean_deg``: RMSE / mean rotational RPE (degrees)
* ``scale_drift_pct``: local-scale range along the path, percent
* ``focal_error_pct``: focal-length error, percent
* ``completeness``: registered frames of the largest model / frames with ground truth (or all frames)
* ``ate_penalised``: ATE over all ground-truth frames, unregistered ones at the penalty
* ``auc_<T>deg``: COLMAP-style relative pose AUC at T degrees, percent
* ``path_length``: ground-truth path length over the largest model's matched frames
* ``est_path_length``: path length of the largest model, in its own units
* ``gps_ate_m``: RMSE in metres of the largest model's camera centres against the sequence's GPS positions
  (``gps.csv``, local ENU) after a 3D Sim(3) alignment on the frames with both (:mod:`metrics.gps`);
  horizontal only with ``gps_horizontal``; None without GPS
* ``gps_ate_pct``: gps_ate_m / GPS path length over those frames * 100
* ``gps_frames``: frames used for gps_ate_m (in the largest model and with GPS)
* ``gps_accuracy_m``: the GPS track's stated accuracy (metres), None when not stated
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from metrics import accuracy, robustness
from metrics.gps import common_frames, gps_ate
from metrics.align import AlignmentError
from metrics.records import Flat, MetricsConfig, ModelMetrics, RunMetrics, auc_key
from metrics.unregistered import explain
from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json
from wildbench.core.geometry import invert

if TYPE_CHECKING:
    from wildbench.core.gps import FrameGps
    from wildbench.core.sequence import Intrinsics, Sequence
    from wildbench.core.trajectory import Trajectory

__all__ = ["FORMAT", "Flat", "MetricsConfig", "ModelMetrics", "RunMetrics", "auc_key", "evaluate_models",
           "evaluate_run", "read_metrics", "write_metrics"]

FORMAT = "wildbench-metrics/1"


def _recorded_sequence(result) -> "Sequence | None":
    from wildbench.core.sequence import Sequence

    path = (result.sequence or {}).get("path")
    if not path or not Path(path).is_dir():
        return None
    try:
        return Sequence.load(path, check="none")
    except InputError:
        return None


def _first_line(text: str | None) -> str | None:
    return text.strip().splitlines()[0] if text and text.strip() else None


def _unregistered(m: RunMetrics, frame_sets: list[np.ndarray], details: Mapping[str, Any] | None) -> None:
    """Fill the reason of every frame outside the largest model, and the counts per kind."""
    why = explain(m.n_frames, frame_sets, details, status=m.status, error=m.error)
    m.unregistered, m.unregistered_frames = why.counts(), why.to_list()


def _jumps(model, cfg: MetricsConfig) -> tuple[robustness.Jumps, robustness.Jumps]:
    return robustness.pose_breaks(model.R, model.t, model.frame_indices, k=cfg.break_k, tau=cfg.break_tau,
                                  floor=cfg.break_floor, rot_tau=cfg.rot_tau, rot_floor_deg=cfg.rot_floor_deg)


def evaluate_models(models: list, *, n_frames: int | None, gt: "Trajectory | None" = None,
                    intrinsics: "Intrinsics | None" = None, config: MetricsConfig | None = None,
                    metrics: RunMetrics | None = None, details: Mapping[str, Any] | None = None,
                    gps: "FrameGps | None" = None) -> RunMetrics:
    """Score model poses (``ModelPoses``-like: frame_indices, R, t, intrinsics) against optional ground truth.

    ``gt`` is a world-to-camera :class:`~wildbench.core.trajectory.Trajectory` with
    frame indices; ``intrinsics`` the sequence's camera; ``details`` the run's
    ``result.json`` details (per-frame reasons of unregistered frames); ``gps`` the
    sequence's per-frame GPS positions.  No I/O.
    """
    cfg = config or MetricsConfig()
    m = metrics or RunMetrics(status="ok")
    m.n_frames = n_frames if n_frames is not None else m.n_frames
    _unregistered(m, [mp.frame_indices for mp in models], details)
    m.auc_thresholds_deg = cfg.auc_thresholds_deg
    sizes = robustness.model_sizes([mp.frame_indices for mp in models], m.n_frames)
    order = np.argsort(-sizes, kind="stable")
    models = [models[k] for k in order if sizes[k] > 0]
    sizes = sizes[order][sizes[order] > 0]
    m.model_sizes = [int(s) for s in sizes]
    m.n_models = len(models)
    m.n_registered = int(sizes[0]) if len(sizes) else 0
    all_frames = np.concatenate([mp.frame_indices for mp in models]) if models else np.zeros(0, int)
    m.n_registered_all = int(len(np.unique(all_frames)) if len(models) > 1 else len(all_frames))
    has_gt = gt is not None and len(gt) > 0
    m.has_gt = bool(has_gt)
    if has_gt:
        m.n_gt_frames = int(len(gt))
        m.alignment = cfg.alignment
        gt_R_c2w, gt_C = invert(gt.R, gt.t)
        m.completeness = accuracy.completeness(
            int(np.isin(models[0].frame_indices, gt.frame_indices).sum()) if models else 0, len(gt))
        penalty_error = cfg.penalty * accuracy.rms_radius(gt_C)
    elif m.n_frames:
        m.completeness = accuracy.completeness(m.n_registered, m.n_frames)
    if gps is not None:
        m.gps_accuracy_m, m.gps_frames = gps.accuracy_m, 0
    if not models:
        if has_gt:
            m.ate_penalised = penalty_error
            m.auc = {t: 0.0 for t in cfg.auc_thresholds_deg}
        return m
    sse_total, n_total = 0.0, 0
    for k, mp in enumerate(models):
        breaks, rot = _jumps(mp, cfg)
        outliers = robustness.path_outliers(mp.centers, mp.frame_indices, k=cfg.outlier_k,
                                            factor=cfg.outlier_factor, floor=cfg.break_floor)
        mm = ModelMetrics(index=int(order[k]), n_registered=int(len(mp.frame_indices)), n_breaks=breaks.count,
                          break_frames=[int(f) for f in breaks.frames], n_rotation_jumps=rot.count,
                          rotation_jump_frames=[int(f) for f in rot.frames], n_outliers=outliers.count,
                          outlier_frames=[int(f) for f in outliers.frames],
                          travel_over_depth=robustness.travel_over_depth(mp.centers, getattr(mp, "points", None)))
        if has_gt:
            _, i_est, i_gt = np.intersect1d(mp.frame_indices, gt.frame_indices, return_indices=True)
            mm.n_gt_matched = int(len(i_est))
            if len(i_est) >= 3:
                est_R_c2w, est_C = invert(mp.R[i_est], mp.t[i_est])
                try:
                    res = accuracy.ate(gt_R_c2w[i_gt], gt_C[i_gt], est_R_c2w, est_C, cfg.alignment)
                except AlignmentError as exc:
                    m.notes.append(f"model {mm.index}: {exc}")
                else:
                    _model_accuracy(mm, cfg, res, gt_R_c2w[i_gt], gt_C[i_gt], m.notes)
                    sse_total, n_total = sse_total + res.stats.sse, n_total + res.stats.n
                    if k == 0:
                        s = res.stats
                        m.ate_rmse, m.ate_mean, m.ate_median, m.ate_max, m.ate_std = (s.rmse, s.mean, s.median,
                                                                                       s.max, s.std)
                        for key in ("ate_rot_deg", "sim3_scale", "rpe_trans", "rpe_trans_mean", "rpe_rot_deg",
                                    "rpe_rot_mean_deg", "scale_drift_pct", "path_length"):
                            setattr(m, key, getattr(mm, key))
                        m.ate_rmse_pct_path = 100.0 * s.rmse / m.path_length if m.path_length else None
                        m.ate_penalised = accuracy.penalised_ate(res.errors, len(gt), penalty_error)
        m.models.append(mm)
    largest = m.models[0]
    m.n_breaks, m.break_frames = largest.n_breaks, largest.break_frames
    m.n_outliers, m.outlier_frames = largest.n_outliers, largest.outlier_frames
    m.n_rotation_jumps, m.rotation_jump_frames = largest.n_rotation_jumps, largest.rotation_jump_frames
    m.n_breaks_all = int(sum(mm.n_breaks for mm in m.models))
    m.travel_over_depth = largest.travel_over_depth
    if m.travel_over_depth is not None and m.travel_over_depth < robustness.LOW_TRAVEL:
        m.notes.append(f"largest model: camera travel {100 * m.travel_over_depth:.1f} % of the scene depth "
                       "(a still or rotating camera): its breaks measure jitter, not a split path")
    m.est_path_length = float(np.linalg.norm(np.diff(models[0].centers, axis=0), axis=1).sum())
    if n_total:
        m.ate_rmse_all_models = float(np.sqrt(sse_total / n_total))
    if has_gt:
        if m.ate_penalised is None:  # the largest model could not be aligned: every frame counts as missing
            m.ate_penalised = penalty_error
        m.auc = _auc(models, gt, cfg)
    if gps is not None:
        _gps_accuracy(m, models[0], gps, cfg)
    if intrinsics is not None and models[0].intrinsics:
        cams = models[0].intrinsics
        m.focal_error_pct = accuracy.focal_error_pct(float(np.mean([c.focal for c in cams])), cams[0].width,
                                                     intrinsics.focal, intrinsics.width)
    return m


def _model_accuracy(mm: ModelMetrics, cfg: MetricsConfig, res: accuracy.AteResult, ref_R: np.ndarray,
                    ref_C: np.ndarray, notes: list[str]) -> None:
    """Fill one model's accuracy figures from its ATE result (RPE reuses the ATE's alignment)."""
    mm.ate, mm.sim3_scale = res.stats.to_dict(), res.alignment.s
    mm.ate_rot_deg = float(np.sqrt(np.mean(res.rot_errors_deg ** 2)))
    mm.path_length = float(np.linalg.norm(np.diff(ref_C, axis=0), axis=1).sum())
    try:
        r = accuracy.rpe(ref_R, ref_C, res.est_R, res.est_C, delta=cfg.rpe_delta, delta_unit=cfg.rpe_delta_unit,
                         alignment="none", pairs_from_reference=True)
        mm.rpe_trans, mm.rpe_trans_mean = r.trans_stats.rmse, r.trans_stats.mean
        mm.rpe_rot_deg, mm.rpe_rot_mean_deg = r.rot_stats.rmse, r.rot_stats.mean
    except ValueError as exc:
        notes.append(f"model {mm.index} RPE: {exc}")
    mm.scale_drift_pct = accuracy.scale_drift_pct(ref_C, res.est_C, cfg.scale_window)


def _gps_accuracy(m: RunMetrics, model, gps: "FrameGps", cfg: MetricsConfig) -> None:
    """The GPS ATE columns of the largest ``model`` (:mod:`metrics.gps`)."""
    m.gps_frames = int(len(common_frames(model.frame_indices, gps)[0]))
    try:
        res = gps_ate(model.frame_indices, model.centers, gps, horizontal=cfg.gps_horizontal)
    except AlignmentError as exc:
        m.notes.append(f"GPS ATE: {exc}")
        return
    m.gps_ate_m, m.gps_ate_pct, m.gps_scale = res.rmse_m, res.pct_path, res.scale


def _auc(models: list, gt, cfg: MetricsConfig) -> dict[float, float]:
    n = len(gt)
    model_of = np.full(n, -1, dtype=np.int64)
    est_R = np.tile(np.eye(3), (n, 1, 1))
    est_t = np.zeros((n, 3))
    for k in reversed(range(len(models))):  # largest model last, so it wins for frames in several models
        mp = models[k]
        _, i_est, i_gt = np.intersect1d(mp.frame_indices, gt.frame_indices, return_indices=True)
        model_of[i_gt], est_R[i_gt], est_t[i_gt] = k, mp.R[i_est], mp.t[i_est]
    i, j = accuracy.sample_pairs(n, cfg.auc_max_pairs, cfg.seed)
    if len(i) == 0:
        return {}
    errors = accuracy.relative_pose_errors(gt.R, gt.t, est_R, est_t, model_of, i, j,
                                           min_baseline=cfg.auc_min_baseline)
    aucs = accuracy.pose_auc(errors, cfg.auc_thresholds_deg)
    return {t: float(a) for t, a in zip(cfg.auc_thresholds_deg, aucs)}


def evaluate_run(run_dir: Path, sequence: "Sequence | None" = None, config: MetricsConfig | None = None
                 ) -> RunMetrics:
    """Metrics of one run folder (see the module docstring); a failed run gives failed metrics."""
    from wildbench.core.run import RunFolder

    from metrics.io import read_models

    cfg = config or MetricsConfig()
    folder = RunFolder(run_dir)
    res = folder.result
    if sequence is None:
        sequence = _recorded_sequence(res)
    n_frames = len(sequence) if sequence is not None else (res.sequence or {}).get("n_frames")
    m = RunMetrics(status=res.status, error=_first_line(res.error), method=res.method, label=res.label,
                   seed=res.seed, reference=bool(res.reference),
                   sequence=sequence.name if sequence is not None else (res.sequence or {}).get("name"),
                   n_frames=int(n_frames) if n_frames is not None else None, wall_s=res.wall_s, cpu_s=res.cpu_s,
                   peak_rss_mb=res.peak_rss_mb, stages={s.name: (s.wall_s, s.cpu_s) for s in res.stages})
    if sequence is None:
        m.notes.append("no sequence: frames are ordered by image name and every registered image counts")
    gt = sequence.groundtruth() if sequence is not None else None
    intrinsics = sequence.intrinsics if sequence is not None else None
    gps = sequence.gps() if sequence is not None else None
    models = read_models(folder.root, sequence) if res.status == "ok" else []
    return evaluate_models(models, n_frames=m.n_frames, gt=gt, intrinsics=intrinsics, config=cfg, metrics=m,
                           details=res.details, gps=gps)


def write_metrics(run_dir: Path, metrics: RunMetrics, config: MetricsConfig | None = None) -> Path:
    """Write ``metrics.json`` (flat row, per-model figures, definitions) into the run folder."""
    cfg = config or MetricsConfig()
    path = Path(run_dir) / "metrics.json"
    atomic_write_json(path, {"format": FORMAT, "flat": metrics.to_flat(), "metrics": metrics.to_dict(),
                             "config": cfg.to_dict(), "definitions": cfg.describe()})
    return path


def read_metrics(run_dir: Path) -> Flat:
    """The flat row of a run folder's ``metrics.json``."""
    import json

    path = Path(run_dir) / "metrics.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "missing metrics.json (run 'wildbench metrics' first)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot parse metrics.json ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("flat"), dict):
        raise InputError(path, f"not a {FORMAT} file")
    return data["flat"]
