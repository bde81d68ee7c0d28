"""Report plots (matplotlib, PNG): top-down trajectories, per-stage time bars, ATE over frames.

Trajectories are drawn per sequence, one panel per method (its first
successful seed), each model in its own colour.  With ground truth, every
model is Sim(3)-aligned to it separately (disconnected models have
independent gauges) and the ground truth is drawn in grey; breaks found by
the metrics (in the largest model) are marked with red crosses.  The top-down
view is the plane of the two main axes of the ground-truth (else each panel's
largest model's) centres.

A sequence with a GPS track (``gps.csv``) has it drawn too, black dotted with
open circles (:data:`GPS_STYLE`), taken into the panel's frame by the very
alignment the ``gps_ate_m`` metric scores (:func:`metrics.gps.gps_alignment`
of the largest model): with ground truth, the track goes through the inverse
of that alignment into the model's frame and then by the model's own
alignment to the ground truth; without ground truth the panel is the track's
ENU frame (east, north in metres) and each model is put there by that
alignment.

Fonts are sized for a page (:data:`TITLE_SIZE`, :data:`LEGEND_SIZE`), and
legends sit outside the axes so they never hide what is drawn.
:func:`make_plots` reports each figure to a progress callback
(:mod:`wildbench.core.progress`), stage ``plots``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from reports.load import CompareResults, Resolve, as_folder  # noqa: E402
from reports.tables import display_label, method_inputs  # noqa: E402
from wildbench.core.progress import Progress, null_progress  # noqa: E402

MODEL_COLOURS = plt.get_cmap("tab10").colors
#: Font sizes (points) of figure titles, panel titles, legends and tick labels.
SUPTITLE_SIZE = 15
TITLE_SIZE = 13
LEGEND_SIZE = 11
TICK_SIZE = 10
#: Most trajectory panels in one row of a figure (more methods take more rows).
PANELS_PER_ROW = 3


def _plane(points: np.ndarray) -> np.ndarray:
    """(3, 2) projection onto the two main axes of ``points``."""
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return vt[:2].T


def _break_frames(row: pd.Series) -> list[int]:
    value = row.get("break_frames")
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return []
    if isinstance(value, str):  # metrics writes ``;``-separated frame indices
        return [int(v) for v in value.replace(",", ";").split(";") if v.strip().lstrip("-").isdigit()]
    return [int(v) for v in np.atleast_1d(value)]


def _models(run_dir: Path, sequence):
    from wildbench.core.colmap_model import model_poses
    from wildbench.core.run import RunFolder

    return [model_poses(rec, sequence) for rec in RunFolder(run_dir).reconstructions()]


def _gt_alignment(model, gt):
    """The Sim(3) of ``model``'s centres onto the ground truth (None without ground truth, or with fewer than
    3 common frames, or when they cannot be aligned)."""
    from metrics.align import AlignmentError, align

    if gt is None:
        return None
    gt_centres = dict(zip(gt.frame_indices.tolist(), gt.centers))
    common = [k for k, f in enumerate(model.frame_indices) if int(f) in gt_centres]
    if len(common) < 3:
        return None
    try:
        return align(model.centers[common], np.array([gt_centres[int(model.frame_indices[k])] for k in common]),
                     "sim3")
    except AlignmentError:
        return None


def _aligned_centres(model, gt) -> tuple[np.ndarray, np.ndarray]:
    """Centres of ``model`` Sim(3)-aligned to ground truth (when ≥ 3 frames overlap) and their frame ids."""
    sim = _gt_alignment(model, gt)
    return (model.centers if sim is None else sim.apply_points(model.centers)), model.frame_indices


def _gps_alignment(model, gps):
    """The metric's alignment of ``model`` onto the GPS track (:func:`metrics.gps.gps_alignment`), or None."""
    from metrics.gps import gps_alignment
    from wildbench.core.alignment import AlignmentError

    try:
        return gps_alignment(model.frame_indices, model.centers, gps).sim
    except AlignmentError:
        return None


def _largest(models: list, n_frames: int | None) -> int:
    """Index of the largest model, as the metrics choose it (the first on ties)."""
    from metrics.robustness import largest_model, model_sizes

    index = largest_model(model_sizes([m.frame_indices for m in models], n_frames))
    return 0 if index is None else int(index)


#: How a GPS track is drawn: distinct from the grey ground truth and the coloured models.
GPS_STYLE = dict(color="black", ls=":", lw=1.4, marker="o", ms=3.5, mfc="none", mew=0.8)
GROUND_TRUTH_STYLE = dict(color="0.7", lw=2.5)


def _gps_label(gps) -> str:
    accuracy = getattr(gps, "accuracy_m", None)
    return "GPS track" + ("" if accuracy is None else f" (±{accuracy:g} m)")


def _first_ok_runs(results: CompareResults, sequence: str) -> list[tuple[str, pd.Series]]:
    runs = results.runs[(results.runs["sequence"] == sequence)]
    chosen = []
    for method in results.methods:
        rows = runs[runs["method"] == method].sort_values("seed")
        ok = rows[rows["status"] == "ok"]
        if len(rows):
            chosen.append((method, ok.iloc[0] if len(ok) else rows.iloc[0]))
    return chosen


def _load_sequence(row: pd.Series, resolve: Resolve):
    from wildbench.core.errors import InputError
    from wildbench.core.sequence import Sequence

    spec = row.get("sequence_spec", row.get("sequence_path"))
    if spec is None or (isinstance(spec, float) and np.isnan(spec)):
        return None
    try:
        return Sequence.load(resolve(str(spec)), check="none")
    except InputError:
        return None


def trajectory_plot(results: CompareResults, sequence_name: str, resolve: Resolve = as_folder):
    """The figure of :func:`trajectory_figure` (not saved), or None when no run or sequence can be drawn."""
    chosen = _first_ok_runs(results, sequence_name)
    if not chosen:
        return None
    inputs = method_inputs(results.runs)
    sequence = _load_sequence(chosen[0][1], resolve)
    if sequence is None:
        return None
    gt = sequence.groundtruth()
    gt = gt if gt is not None and len(gt) else None
    from wildbench.core.errors import InputError

    try:
        gps = sequence.gps()
    except InputError:  # a broken gps.csv is the metrics' to report; the plot goes without the track
        gps = None
    gps = gps if gps is not None and len(gps) else None
    enu = gt is None and gps is not None  # no ground truth: the GPS track's ENU frame is the plot's
    # at most PANELS_PER_ROW panels side by side: a wider figure is shrunk on a page until its text is illegible
    ncols = min(len(chosen), PANELS_PER_ROW)
    nrows = -(-len(chosen) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 5.6 * nrows), squeeze=False)
    for ax in axes.flat[len(chosen):]:
        fig.delaxes(ax)
    shared = _plane(gt.centers) if gt is not None and len(gt) >= 3 else np.eye(3)[:, :2] if enu else None
    for ax, (method, row) in zip(axes.flat, chosen):
        ax.set_title(f"{display_label(method, inputs)}\n(seed {int(row['seed'])})", fontsize=TITLE_SIZE)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=TICK_SIZE)
        if enu:
            ax.set_xlabel("east (m)", fontsize=TICK_SIZE)
            ax.set_ylabel("north (m)", fontsize=TICK_SIZE)
        run_dir = results.run_dir(row)
        if row["status"] != "ok" or run_dir is None or not run_dir.is_dir():
            ax.text(0.5, 0.5, f"{row['status']}", ha="center", va="center", transform=ax.transAxes, color="gray",
                    fontsize=TITLE_SIZE)
            continue
        models = [m for m in _models(run_dir, sequence) if len(m)]
        if not models:
            continue
        largest = _largest(models, len(sequence))
        # each panel's own projection without ground truth or GPS: models of different runs share no frame
        projection = shared if shared is not None else \
            _plane(models[largest].centers) if len(models[largest]) >= 3 else np.eye(3)[:, :2]
        if gt is not None:
            g = gt.centers @ projection
            ax.plot(g[:, 0], g[:, 1], label="ground truth", zorder=1, **GROUND_TRUTH_STYLE)
        to_gps = _gps_alignment(models[largest], gps) if gps is not None else None
        if gps is not None:
            style = dict(GPS_STYLE, markevery=max(1, len(gps) // 80))
            if enu:
                track = gps.enu
            elif to_gps is not None:  # ENU -> the model's frame (the metric's alignment undone) -> the plot's
                to_gt = _gt_alignment(models[largest], gt)
                track = to_gps.inverse().apply_points(gps.enu)
                track = track if to_gt is None else to_gt.apply_points(track)
            else:
                track = None
            if track is not None:
                t = track @ projection
                ax.plot(t[:, 0], t[:, 1], label=_gps_label(gps), zorder=1.5, **style)
            else:
                ax.plot([], [], label="GPS track: not drawn (< 3 frames to align)", **style)
        breaks = set(_break_frames(row))
        for k, model in enumerate(models):
            sim = _gps_alignment(model, gps) if enu else _gt_alignment(model, gt)
            colour = MODEL_COLOURS[k % len(MODEL_COLOURS)]
            if enu and sim is None:  # no place for it in the ENU frame
                ax.plot([], [], "-", color=colour, lw=1.2, label=f"model {k} ({len(model)}): < 3 GPS frames")
                continue
            centres = model.centers if sim is None else sim.apply_points(model.centers)
            p = centres @ projection
            ax.plot(p[:, 0], p[:, 1], "-", color=colour, lw=1.2, label=f"model {k} ({len(model)})", zorder=2)
            if k == largest and breaks:
                at = np.isin(model.frame_indices, list(breaks))
                ax.plot(p[at, 0], p[at, 1], "x", color="red", ms=9, mew=2, label="break", zorder=3)
        # below the panel, so it hides no part of the path
        ax.legend(fontsize=LEGEND_SIZE, loc="upper center", bbox_to_anchor=(0.5, -0.13 if enu else -0.08), ncol=2,
                  frameon=False)
    frame = ("Sim(3)-aligned to ground truth" if gt is not None else
             "Sim(3)-aligned to GPS, east/north" if enu else "")
    fig.suptitle(f"{sequence_name}: top-down trajectories" + (f"\n({frame})" if frame else ""),
                 fontsize=SUPTITLE_SIZE)
    fig.tight_layout()
    return fig


def trajectory_figure(results: CompareResults, sequence_name: str, out: Path,
                      resolve: Resolve = as_folder) -> Path | None:
    """Top-down trajectories of ``sequence_name``, one panel per method, saved as PNG ``out``."""
    fig = trajectory_plot(results, sequence_name, resolve)
    if fig is None:
        return None
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def time_plot(results: CompareResults):
    """The figure of :func:`time_figure` (not saved), or None without per-stage timings.

    The legend (one entry per stage that took time) stands to the right of the axes, outside them.
    """
    runs = results.runs[results.runs["status"] == "ok"]
    stage_cols = [c for c in runs.columns if c.startswith("time_") and c.endswith("_s")]  # metrics.evaluate columns
    if runs.empty or not stage_cols:
        return None
    means = runs.groupby(["sequence", "method"], sort=False)[stage_cols].mean().fillna(0.0)
    stage_cols = [c for c in stage_cols if (means[c] > 0).any()] or stage_cols  # stages no run spent time in
    labels = [f"{s}\n{m}" for s, m in means.index]
    fig, ax = plt.subplots(figsize=(max(6, 1.0 * len(labels) + 3), 5))
    bottom = np.zeros(len(means))
    for k, col in enumerate(stage_cols):
        ax.bar(range(len(means)), means[col].to_numpy(), bottom=bottom, label=col[5:-2],
               color=plt.get_cmap("tab20").colors[k % 20])
        bottom += means[col].to_numpy()
    ax.set_xticks(range(len(means)), labels, fontsize=TICK_SIZE, rotation=45, ha="right")
    ax.tick_params(axis="y", labelsize=TICK_SIZE)
    ax.set_ylabel("wall time (s)", fontsize=LEGEND_SIZE)
    ax.set_title("time per stage (mean over successful seeds)", fontsize=TITLE_SIZE)
    ax.legend(fontsize=LEGEND_SIZE, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              ncol=max(1, int(np.ceil(len(stage_cols) / 18))), title="stage", title_fontsize=LEGEND_SIZE)
    fig.tight_layout()
    return fig


def time_figure(results: CompareResults, out: Path) -> Path | None:
    """Stacked per-stage wall time (mean over ok seeds) per sequence and method."""
    fig = time_plot(results)
    if fig is None:
        return None
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def ate_figure(results: CompareResults, sequence_name: str, out: Path, resolve: Resolve = as_folder) -> Path | None:
    """Camera-centre error of each method's largest model (Sim(3)-aligned) along the frames."""
    chosen = [(m, r) for m, r in _first_ok_runs(results, sequence_name) if r["status"] == "ok"]
    if not chosen:
        return None
    inputs = method_inputs(results.runs)
    sequence = _load_sequence(chosen[0][1], resolve)
    gt = sequence.groundtruth() if sequence is not None else None
    if gt is None:
        return None
    gt_centres = dict(zip(gt.frame_indices.tolist(), gt.centers))
    fig, ax = plt.subplots(figsize=(9, 4.5))
    drawn = False
    for method, row in chosen:
        run_dir = results.run_dir(row)
        if run_dir is None or not run_dir.is_dir():
            continue
        models = _models(run_dir, sequence)
        if not models or len(models[0]) < 3:
            continue
        centres, frames = _aligned_centres(models[0], gt)
        known = np.array([int(f) in gt_centres for f in frames])
        errors = np.linalg.norm(centres[known] - np.array([gt_centres[int(f)] for f in frames[known]]), axis=1)
        ax.plot(frames[known], errors, lw=1, label=display_label(method, inputs))
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("frame", fontsize=LEGEND_SIZE)
    ax.set_ylabel("camera-centre error (Sim(3)-aligned)", fontsize=LEGEND_SIZE)
    ax.tick_params(labelsize=TICK_SIZE)
    ax.set_title(f"{sequence_name}: ATE over frames (largest model)", fontsize=TITLE_SIZE)
    ax.legend(fontsize=LEGEND_SIZE, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)[:80]


def make_plots(results: CompareResults, folder: Path, progress: Progress = null_progress,
               resolve: Resolve = as_folder) -> dict[str, Path]:
    """Every plot of a report, as ``caption -> PNG path``; ``resolve`` finds the runs' sequence folders.

    ``progress("plots", done, total, plot=...)`` is called before each figure is drawn (loading a sequence
    and its models can take a while) and once when all are done.
    """
    folder.mkdir(parents=True, exist_ok=True)
    plots: dict[str, Path] = {}
    jobs = []
    for sequence in results.sequences:
        jobs.append((f"{sequence}: trajectories",
                     lambda s=sequence: trajectory_figure(results, s, folder / f"trajectory_{_safe(s)}.png", resolve)))
        jobs.append((f"{sequence}: ATE over frames",
                     lambda s=sequence: ate_figure(results, s, folder / f"ate_{_safe(s)}.png", resolve)))
    jobs.append(("time per stage", lambda: time_figure(results, folder / "time_per_stage.png")))
    for done, (caption, draw) in enumerate(jobs):
        progress("plots", done, len(jobs), plot=caption)
        path = draw()
        if path:
            plots[caption] = path
    progress("plots", len(jobs), len(jobs), drawn=len(plots))
    return plots
