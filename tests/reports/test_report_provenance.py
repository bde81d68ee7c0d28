"""Reports a paper can use: provenance in every format, AUC columns, the oracle as a reference, time ties
within noise, timeout/oom cells, LaTeX packages and captions, plot legends and progress."""

import hashlib
import json
from pathlib import Path

import pandas as pd
import pytest

from reports.build import collect, to_html, to_latex, to_markdown, write_report
from reports.columns import ACCURACY, ROBUSTNESS
from reports.latex import document, robustness_table
from reports.load import CompareResults
from reports.tables import Cell, build_tables, failure_kind, markdown_table, noise_ranks

COMMIT = "0123456789abcdef0123456789abcdef01234567"
SUITE_TEXT = 'sequences = ["s1"]\n[methods.A]\nmethod = "colmap"\n'


def _row(sequence, method, seed, **values):
    row = {"sequence": sequence, "method": method, "method_name": "oracle" if method == "oracle" else "colmap",
           "seed": seed, "status": "ok", "error": None, "n_frames": 100, "reference": int(method == "oracle"),
           "config": json.dumps({"threads": 1} if method != "oracle" else {}), "config_hash": f"h{method}",
           "code_version": f"wildbench-0.1.0+{method}-src1", "run_dir": f"runs/{sequence}/{method}/seed-{seed}",
           "started_at": f"2026-01-0{seed + 1}T10:00:00+00:00", "finished_at": f"2026-01-0{seed + 1}T11:00:00+00:00",
           "n_registered": 100, "n_models": 1, "n_breaks": 0, "wall_s": 60.0, "ate_rmse": 0.1,
           "rpe_trans": 0.01, "scale_drift_pct": 2.0, "auc_1deg": 40.0, "auc_5deg": 70.0, "auc_10deg": 80.0,
           "machine_hostname": "box", "machine_cpu": "Test CPU 9000", "machine_cores": 8, "machine_memory_gb": 31.2,
           "machine_platform": "Linux-test", "version_python": "3.11.7", "version_wildbench": "0.1.0",
           "version_numpy": "2.4.6"}
    row.update(values)
    return row


def _compare_folder(tmp_path, rows, harness=True):
    """A compare folder: results.csv, compare.json (with the suite's hash) and each run's result.json."""
    root = tmp_path / "cmp"
    root.mkdir()
    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE_TEXT)
    runs = pd.DataFrame(rows)
    runs.to_csv(root / "results.csv", index=False)
    (root / "compare.json").write_text(json.dumps({
        "format": "wildbench-compare/1", "updated_at": "2026-01-03T00:00:00+00:00", "wildbench": "0.1.0",
        "git_commit": COMMIT, "git_dirty": False,
        "suite": {"source": str(suite), "source_path": str(suite),
                  "source_sha256": hashlib.sha256(SUITE_TEXT.encode()).hexdigest(), "timeout": 600.0,
                  "memory_limit": None, "seeds": [0, 1]}}))
    for row in rows:
        folder = root / row["run_dir"]
        folder.mkdir(parents=True)
        result = {"status": row["status"], "seed": row["seed"], "config": {"threads": 1},
                  "versions": {k[8:]: v for k, v in row.items() if k.startswith("version_")},
                  "machine": {k[8:]: v for k, v in row.items() if k.startswith("machine_")},
                  "started_at": row["started_at"], "finished_at": row["finished_at"],
                  "error": row["error"], "details": {}}
        if harness:
            result["details"]["harness"] = {"git_commit": COMMIT, "git_dirty": False, "timeout_s": 600.0,
                                            "memory_limit_gb": None}
        (folder / "result.json").write_text(json.dumps(result))
    return root


def test_provenance_in_html_report_json_and_latex(tmp_path):
    rows = [_row("s1", m, k) for m in ("oracle", "A", "B") for k in (0, 1)]
    root = _compare_folder(tmp_path, rows)
    write_report(root, plots=False)
    sha = hashlib.sha256(SUITE_TEXT.encode()).hexdigest()
    html = (root / "report" / "report.html").read_text()
    assert "<h2>Provenance</h2>" in html
    for text in (sha, COMMIT, "Test CPU 9000, 8 cores, 31.2 GiB memory", "timeout 600 s", "numpy 2.4.6",
                 "2026-01-01T10:00:00+00:00", "2026-01-02T11:00:00+00:00"):
        assert text in html, text
    md = (root / "report" / "report.md").read_text()
    assert "## Provenance" in md and sha in md and COMMIT in md
    prov = json.loads((root / "report" / "report.json").read_text())["provenance"]
    assert prov["suite"]["sha256"] == sha and prov["suite"]["sha256_recorded"]
    assert prov["git"]["commits"] == [{"value": COMMIT, "runs": 6}]
    assert prov["machines"][0]["cpu"] == "Test CPU 9000" and prov["machines"][0]["runs"] == 6
    assert prov["seeds"] == [0, 1] and prov["limits"]["timeout_s"] == [{"value": 600, "runs": 6}]
    assert prov["runs"]["started_first"].startswith("2026-01-01T10:00")
    assert prov["methods"]["A"]["config"] == {"threads": 1} and prov["methods"]["A"]["versions"]["numpy"] == "2.4.6"
    assert prov["methods"]["oracle"]["reference"] and prov["disagreements"] == []
    assert prov["built_at"]
    tex = (root / "report" / "tables.tex").read_text()
    head = tex.split(r"\documentclass")[0]
    assert all(line.startswith("%") for line in head.splitlines())  # a comment block above the document
    assert sha in head and COMMIT in head and "Test CPU 9000" in head


def test_provenance_says_when_runs_disagree(tmp_path):
    rows = [_row("s1", "A", 0), _row("s1", "B", 0, machine_cpu="Other CPU", machine_cores=64, version_numpy="2.0.0")]
    root = _compare_folder(tmp_path, rows, harness=False)  # run folders written before details.harness
    report = collect(CompareResults(root=root, runs=pd.DataFrame(rows)))
    prov = report.provenance
    assert len(prov["machines"]) == 2
    assert any("2 different machines" in d for d in prov["disagreements"])
    assert any(d.startswith("numpy differs") for d in prov["disagreements"])
    items = dict(report.provenance_items)
    assert "runs disagree, 2 machines" in items["Machine"] and "Other CPU" in items["Machine"]
    # no per-run commit: the compare.json commit is said to be the last compare's, not the runs'
    assert "not recorded by the runs" in items["Code"] and COMMIT in items["Code"]
    assert "Runs disagree" in items


def test_accuracy_table_has_auc_and_scale_drift_and_rpe_unit():
    runs = pd.DataFrame([_row("s1", m, 0, auc_1deg=a) for m, a in (("A", 40.0), ("B", 55.0))])
    table = build_tables(runs, ACCURACY)[0]
    for column in ("auc_1deg", "auc_5deg", "auc_10deg", "scale_drift_pct"):
        assert column in table.cells, column
    assert table.cells["auc_1deg"]["B"].rank == 1  # higher is better
    md = markdown_table(table, ACCURACY)
    assert "AUC@1° (%)" in md and "AUC@10° (%)" in md and "Scale drift (%)" in md and "RPE trans (m)" in md
    report = collect(CompareResults(root=Path("/nonexistent"), runs=runs))
    tex = to_latex(report)
    assert r"AUC@1$^{\circ}$ (\%)" in tex and r"\label{tab:accuracy}" in tex


def test_oracle_is_marked_as_reference_and_never_ranked(tmp_path):
    rows = [_row("s1", "oracle", 0, wall_s=1.0, ate_rmse=0.0), _row("s1", "A", 0, wall_s=60.0, ate_rmse=0.2),
            _row("s1", "B", 0, wall_s=600.0, ate_rmse=0.5)]
    runs = pd.DataFrame(rows)
    for frame in (runs, runs.drop(columns=["reference"])):  # also a results table without the reference column
        table = build_tables(frame, ROBUSTNESS + ACCURACY)[0]
        assert table.header("oracle") == "oracle (reference)" and table.header("A") == "A"
        assert all(row["oracle"].rank is None for row in table.cells.values())
        assert table.cells["wall_s"]["A"].rank == 1 and table.cells["ate_rmse"]["A"].rank == 1
    report = collect(CompareResults(root=tmp_path, runs=runs))
    html = to_html(report)
    assert "<th>oracle (reference)</th>" in html and 'class="ref"' in html
    tex = to_latex(report)
    average = next(line for line in tex.splitlines() if line.startswith(r"\textbf{Time Average}"))
    assert average.split("&")[3].strip() == "--"  # the oracle is left out of the Time Average
    assert r"\fs 1.00" in average  # A, best of the methods
    assert "| oracle (reference) |" in to_markdown(report)


def test_time_ties_within_noise():
    one = {"A": Cell(mean=60.0, n_ok=1, n_runs=1), "B": Cell(mean=64.0, n_ok=1, n_runs=1),
           "C": Cell(mean=120.0, n_ok=1, n_runs=1), "D": Cell(mean=300.0, n_ok=1, n_runs=1)}
    assert noise_ranks(one, "lower", 0.10) == {"A": 1, "B": 1, "C": 2, "D": 3}
    # several seeds: overlapping ranges tie, separate ranges rank even when within 10 %
    seeds = {"A": Cell(mean=60.0, minimum=55.0, maximum=65.0, n_ok=3, n_runs=3),
             "B": Cell(mean=66.0, minimum=64.0, maximum=68.0, n_ok=3, n_runs=3),
             "C": Cell(mean=70.0, minimum=69.0, maximum=71.0, n_ok=3, n_runs=3)}
    assert noise_ranks(seeds, "lower", 0.10) == {"A": 1, "B": 1, "C": 2}
    runs = pd.DataFrame([_row(s, m, 0, wall_s=w) for s in ("s1",)
                         for m, w in (("A", 60.0), ("B", 63.0), ("C", 120.0))])
    cells = build_tables(runs, ROBUSTNESS)[0].cells["wall_s"]
    assert (cells["A"].rank, cells["B"].rank, cells["C"].rank) == (1, 1, 2)
    # other metrics still rank every distinct value
    runs = pd.DataFrame([_row("s1", m, 0, n_registered=r) for m, r in (("A", 100), ("B", 99))])
    cells = build_tables(runs, ROBUSTNESS)[0].cells["n_registered"]
    assert (cells["A"].rank, cells["B"].rank) == (1, 2)


def test_timeout_and_oom_cells(tmp_path):
    assert failure_kind("timeout") == "timeout" and failure_kind("oom") == "oom"
    assert failure_kind("failed", "MemoryError: cannot allocate") == "oom"
    assert failure_kind("failed", "colmap mapper timed out after 600 s") == "timeout"
    assert failure_kind("failed", "mapper: no init pair") == "failed"
    rows = [_row("s1", "A", 0, status="timeout", error="run exceeded the wall-time limit of 600 s; killed"),
            _row("s1", "B", 0, status="oom", error="run exceeded the memory limit of 8.00 GiB"),
            _row("s1", "C", 0, status="failed", error="mapper: no init pair"),
            _row("s1", "D", 0), _row("s1", "D", 1, status="timeout", error="killed")]
    runs = pd.DataFrame(rows)
    table = build_tables(runs, ROBUSTNESS)[0]
    texts = {m: table.cells["n_registered"][m].text(ROBUSTNESS[0]) for m in "ABCD"}
    assert texts == {"A": "timeout", "B": "oom", "C": "failed", "D": "100 (1/2 timeout)"}
    report = collect(CompareResults(root=tmp_path, runs=runs))
    assert "| timeout | oom | failed |" in to_markdown(report)
    html = to_html(report)
    assert ">timeout</td>" in html and ">oom</td>" in html
    tex = to_latex(report)
    assert r"\textcolor{gray}{timeout}" in tex and r"\textcolor{gray}{oom}" in tex


def test_latex_packages_and_captions():
    runs = pd.DataFrame([_row("s1", m, 0) for m in ("A", "B")])
    tex = document(robustness_table(build_tables(runs, ROBUSTNESS), ROBUSTNESS, caption="x"))
    preamble = tex.split(r"\begin{document}")[0]
    assert r"\usepackage{multirow}" not in preamble and r"\usepackage{arydshln}" not in preamble
    assert r"\multirow" not in tex and r"\hdashline" not in tex
    head = preamble.split(r"\documentclass")[0]
    assert "texlive-latex-recommended" in head and "booktabs" in head and "xcolor" in head
    report = collect(CompareResults(root=Path("/nonexistent"), runs=runs))
    tex = to_latex(report)
    assert "italic" not in tex.split(r"\begin{document}")[1]  # nothing is published: no claim about italics
    assert r"\textit{A}" not in tex  # headers are plain: italics mark published values only
    tables = build_tables(runs, ROBUSTNESS, published={"s1": {"colmap": {"n_registered": 90.0}}})
    report.robustness = tables
    tex = to_latex(report)
    caption = next(line for line in tex.splitlines() if line.startswith(r"\caption{Reconstruction"))
    assert "published numbers from the paper in italics" in caption and r"\textit{90}" in tex


def test_time_legend_is_outside_the_bars_and_plots_report_progress(tmp_path):
    from reports.plots import make_plots, time_plot

    rows = [_row("s1", m, 0, time_extract_s=2.0, time_match_s=3.0, time_map_s=1.0) for m in ("A", "B")]
    results = CompareResults(root=tmp_path, runs=pd.DataFrame(rows))
    fig = time_plot(results)
    ax = fig.axes[0]
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1  # right of the axes: it covers no bar
    assert ax.get_legend().get_texts()[0].get_fontsize() >= 10
    import matplotlib.pyplot as plt

    plt.close(fig)
    calls = []
    plots = make_plots(results, tmp_path / "plots", progress=lambda stage, done, total=None, **info:
                       calls.append((stage, done, total, info)))
    assert "time per stage" in plots
    assert [c[1] for c in calls] == list(range(len(calls))) and calls[-1][1] == calls[-1][2] == 3
    assert {c[0] for c in calls} == {"plots"} and calls[0][3]["plot"] == "s1: trajectories"


@pytest.mark.parametrize("runner_wrote", [False, True])
def test_harness_details_record_commit_and_limits(tmp_path, runner_wrote):
    """A run's result.json records the git commit and its limits (details.harness), also when the
    runner writes it for a killed run."""
    from wildbench.app.runner.plan import RunTask
    from wildbench.app.runner.provenance import harness_details

    task = RunTask(key="k", sequence="s", sequence_spec="s", sequence_path=str(tmp_path), sequence_hash="h",
                   n_frames=1, label="A", method="oracle", overrides={}, config={}, config_hash="c", seed=0,
                   code_version="v", out_dir=str(tmp_path), timeout_s=123.0, memory_limit_gb=4.0)
    if runner_wrote:
        from wildbench.app.runner.isolate import _failure_result

        _failure_result(task, "timeout", "killed", wall_s=1.0, peak_rss=0, started_at="", exit_code=None, log="")
        details = json.loads((task.run_dir / "result.json").read_text())["details"]["harness"]
    else:
        details = harness_details(task)
    assert details["timeout_s"] == 123.0 and details["memory_limit_gb"] == 4.0
    assert set(details) >= {"git_commit", "git_dirty"}
    import subprocess

    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    if head:
        assert details["git_commit"] == head


def test_suite_file_hash_is_recorded(tmp_path):
    from wildbench.app.runner.suite import load_suite

    path = tmp_path / "s.toml"
    path.write_text(SUITE_TEXT)
    data = load_suite(path).to_dict()
    assert data["source_sha256"] == hashlib.sha256(SUITE_TEXT.encode()).hexdigest()
    assert data["source_path"] == str(path.resolve())
