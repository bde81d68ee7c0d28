"""Reports of sequences with a GPS track: the GPS rows of the accuracy table and the track in the trajectory plot."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from reports.columns import ACCURACY
from reports.tables import build_tables
from tests.conftest import run_cli
from wildbench.core.geometry import camera_centers, look_at_w2c

GPS_ROWS = ("GPS ATE (m)", "GPS ATE (% path)", "# GPS frames", "GPS accuracy (m)")
NOISE_M, ACCURACY_M = 2.0, 2.0


def _walk(frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera poses of a curving walk of about 60 m (world = ENU metres)."""
    s = np.arange(frames) / fps
    eye = np.column_stack([30.0 * np.sin(s / 8.0), 20.0 * (1 - np.cos(s / 6.0)), 1.6 + 0.5 * np.sin(s / 10.0)])
    ahead = np.gradient(eye, axis=0)
    return look_at_w2c(eye, eye + ahead / np.linalg.norm(ahead, axis=1, keepdims=True), up=(0.0, 0.0, 1.0))


@pytest.fixture(scope="module")
def gps_compare(tmp_path_factory):
    """A compare of two oracle variants (one moved by a random similarity, one split in two models) on a walk
    with a noisy synthetic GPS track and on a sequence without one."""
    from wildbench.data.ingest.gps import attach_gps
    from wildbench.data.synth.gps import synthetic_gps_track
    from wildbench.data.tiny import make_tiny_sequence

    root = tmp_path_factory.mktemp("gps_report")
    R, t = _walk(40, 2.0)
    walk = make_tiny_sequence(root / "walk", poses=(R, t), width=32, height=24, fps=2.0)
    track = synthetic_gps_track(camera_centers(R, t), walk.timestamps, root / "walk.gpx", noise_m=NOISE_M, seed=3)
    attach_gps(walk.root, track.path, accuracy_m=ACCURACY_M)
    info = json.loads((walk.root / "sequence.json").read_text())
    info["name"] = "walk"
    (walk.root / "sequence.json").write_text(json.dumps(info))
    plain = make_tiny_sequence(root / "plain", frames=12, width=32, height=24)
    info = json.loads((plain.root / "sequence.json").read_text())
    info["name"] = "plain"
    (plain.root / "sequence.json").write_text(json.dumps(info))
    suite = root / "suite.toml"
    suite.write_text(f'sequences = ["{walk.root}", "{plain.root}"]\nseeds = 1\n'
                     '[methods.moved]\nmethod = "oracle"\ntransform = true\n'
                     '[methods.split]\nmethod = "oracle"\nsplit = 2\n')
    out = root / "cmp"
    proc = run_cli("compare", "--suite", str(suite), "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def _table_rows(md: str, heading: str) -> dict[str, list[str]]:
    """``label -> cells`` of the Markdown table under the ``### heading...`` line."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"### {heading}"))
    rows = {}
    for line in lines[start + 3:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.split("|")[1:-1]]
        rows[cells[0]] = cells[1:]
    return rows


def _accuracy_section(md: str) -> str:
    return md.split("## Accuracy against ground truth")[1].split("\n## ")[0]


def test_gps_rows_appear_in_every_format_only_for_the_sequence_with_gps(gps_compare):
    report = gps_compare / "report"
    md = (report / "report.md").read_text()
    accuracy = _accuracy_section(md)
    assert accuracy.startswith(" and GPS") and "GPS rows: against the sequence's GPS track" in accuracy
    walk, plain = _table_rows(accuracy, "walk"), _table_rows(accuracy, "plain")
    assert all(row in walk for row in GPS_ROWS) and not any(row in plain for row in GPS_ROWS)
    runs = pd.read_parquet(gps_compare / "results.parquet").set_index(["sequence", "method"])
    for k, method in enumerate(("moved", "split")):
        flat = runs.loc[("walk", method)]
        assert walk["GPS ATE (m)"][k] == f"{flat['gps_ate_m']:.2f}"
        assert walk["GPS ATE (% path)"][k] == f"{flat['gps_ate_pct']:.2f}"
        assert walk["# GPS frames"][k] == f"{flat['gps_frames']:.0f}"
        assert walk["GPS accuracy (m)"][k] == f"{ACCURACY_M:.1f}"
    # the oracle's exact poses score about the track's own noise; the split's largest model has half the frames
    # (the 1 Hz track ends at 19 s, so the last frame, at 19.5 s, has no fix)
    assert 0.5 * NOISE_M < runs.loc[("walk", "moved"), "gps_ate_m"] < 1.5 * NOISE_M
    assert walk["# GPS frames"] == ["39", "20"]
    html = (report / "report.html").read_text()
    assert "<h2>Accuracy against ground truth and GPS</h2>" in html
    assert html.count("<td>GPS ATE (m)</td>") == 1 and html.count("<td># GPS frames</td>") == 1
    tex = (report / "tables.tex").read_text()
    body = tex.split(r"\begin{document}")[1]
    assert body.count(r"& GPS ATE (m) &") == 1 and body.count(r"& GPS accuracy (m) &") == 1
    assert "GPS rows: against the sequence's GPS track" in body


def test_gps_rows_rank_the_ate_but_not_the_frames_or_the_tracks_accuracy():
    rows = []
    for method, ate in (("A", 2.5), ("B", 4.0)):
        rows.append({"sequence": "s", "method": method, "seed": 0, "status": "ok", "error": None, "n_frames": 10,
                     "gps_ate_m": ate, "gps_ate_pct": ate, "gps_frames": 10 if method == "A" else 8,
                     "gps_accuracy_m": 3.0})
    rows.append({"sequence": "t", "method": "A", "seed": 0, "status": "ok", "error": None, "n_frames": 10,
                 "gps_ate_m": None, "gps_ate_pct": None, "gps_frames": None, "gps_accuracy_m": None})
    with_gps, without = build_tables(pd.DataFrame(rows), ACCURACY)
    assert with_gps.cells["gps_ate_m"]["A"].rank == 1 and with_gps.cells["gps_ate_m"]["B"].rank == 2
    assert {c.rank for c in with_gps.cells["gps_frames"].values()} == {None}
    assert {c.rank for c in with_gps.cells["gps_accuracy_m"].values()} == {None}
    assert not any(column.startswith("gps_") for column in without.cells)


def _lines(ax) -> dict[str, np.ndarray]:
    return {line.get_label(): np.asarray(line.get_xydata()) for line in ax.get_lines()}


def test_the_trajectory_plot_draws_the_track_through_the_metrics_alignment(gps_compare):
    """With ground truth: ENU -> the largest model's frame by the inverse of the gps_ate alignment, then by the
    model's alignment to the ground truth, in a dotted black style with a legend entry."""
    import matplotlib.pyplot as plt

    from metrics.align import align
    from reports.load import load_compare
    from reports.plots import _plane, trajectory_plot
    from wildbench.core.alignment import umeyama
    from wildbench.core.colmap_model import model_poses
    from wildbench.core.run import RunFolder
    from wildbench.core.sequence import Sequence

    results = load_compare(gps_compare)
    fig = trajectory_plot(results, "walk")
    try:
        ax = fig.axes[0]  # the oracle moved by a random similarity
        label = f"GPS track (±{ACCURACY_M:g} m)"
        drawn = _lines(ax)
        assert label in drawn and label in [t.get_text() for t in ax.get_legend().get_texts()]
        gps_line = next(line for line in ax.get_lines() if line.get_label() == label)
        assert gps_line.get_linestyle() == ":" and gps_line.get_marker() == "o"
        # the same numbers, straight from the sequence and the run
        row = results.runs[(results.runs["sequence"] == "walk") & (results.runs["method"] == "moved")].iloc[0]
        seq = Sequence.load(row["sequence_path"])
        gps, gt = seq.gps(), seq.groundtruth()
        model = [model_poses(rec, seq) for rec in RunFolder(results.run_dir(row)).reconstructions()][0]
        assert gps.frame_indices.tolist() == list(range(39))
        to_enu = umeyama(model.centers[:39], gps.enu, with_scale=True)
        to_gt = align(model.centers, gt.centers, "sim3")
        expected = to_gt.apply_points((gps.enu - to_enu.t) @ to_enu.R / to_enu.s) @ _plane(gt.centers)
        np.testing.assert_allclose(drawn[label], expected, atol=1e-6)
        # it lies on the ground truth within the track's noise
        offset = np.linalg.norm(drawn[label] - drawn["ground truth"][:39], axis=1)
        assert np.sqrt(np.mean(offset ** 2)) < 1.5 * NOISE_M
        split = _lines(fig.axes[1])
        assert label in split and "model 1 (20)" in split
    finally:
        plt.close(fig)


def test_without_ground_truth_the_plot_is_the_tracks_east_north_frame(gps_compare, tmp_path):
    """A real video's case: no ground truth, so models are put into ENU by the gps_ate alignment."""
    import matplotlib.pyplot as plt

    from metrics.gps import gps_alignment, gps_ate
    from reports.load import load_compare
    from reports.plots import trajectory_plot
    from wildbench.core.colmap_model import model_poses
    from wildbench.core.run import RunFolder
    from wildbench.core.sequence import Sequence

    runs = pd.read_parquet(gps_compare / "results.parquet")
    runs = runs[runs["sequence"] == "walk"].copy()
    source = Sequence.load(runs["sequence_path"].iloc[0])
    copy = tmp_path / "walk"
    shutil.copytree(source.root, copy)
    (copy / "groundtruth.txt").unlink()
    info = json.loads((copy / "sequence.json").read_text())
    info["ground_truth"] = {key: False for key in info["ground_truth"]}
    (copy / "sequence.json").write_text(json.dumps(info))
    runs["run_dir"] = [str(load_compare(gps_compare).run_dir(row)) for _, row in runs.iterrows()]
    runs["sequence_spec"] = runs["sequence_path"] = str(copy)
    (tmp_path / "cmp").mkdir()
    runs.to_csv(tmp_path / "cmp" / "results.csv", index=False)
    fig = trajectory_plot(load_compare(tmp_path / "cmp"), "walk")
    try:
        ax = fig.axes[0]
        assert ax.get_xlabel() == "east (m)" and ax.get_ylabel() == "north (m)"
        assert "aligned to GPS, east/north" in fig._suptitle.get_text()
        drawn = _lines(ax)
        seq = Sequence.load(copy)
        gps = seq.gps()
        np.testing.assert_allclose(drawn[f"GPS track (±{ACCURACY_M:g} m)"], gps.enu[:, :2])
        model = [model_poses(rec, seq) for rec in RunFolder(runs["run_dir"].iloc[0]).reconstructions()][0]
        fit = gps_alignment(model.frame_indices, model.centers, gps)
        np.testing.assert_allclose(drawn["model 0 (40)"], fit.sim.apply_points(model.centers)[:, :2])
        # east/north residuals of the drawn model are those of the metric (3D RMSE >= its horizontal part)
        residual = drawn["model 0 (40)"][fit.i_model] - gps.enu[fit.i_gps, :2]
        horizontal = np.sqrt(np.mean(np.sum(residual ** 2, axis=1)))
        ate = gps_ate(model.frame_indices, model.centers, gps)
        assert horizontal <= ate.rmse_m and horizontal == pytest.approx(
            gps_ate(model.frame_indices, model.centers, gps, horizontal=True).rmse_m)
    finally:
        plt.close(fig)
