"""Report tables, LaTeX and the regression gate on results tables the tests build."""

import hashlib
import json
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from reports.columns import ROBUSTNESS
from reports.latex import document, robustness_table
from reports.regress import baseline_from_runs, compare_to_baseline, gate_metrics, merge_worse, verdict_for
from reports.tables import build_tables, dense_ranks, markdown_table
from tests.conftest import run_cli


def _runs(seeds=(0,), registered=None, breaks=None):
    registered = registered or {"A": 100, "B": 90, "C": 100}
    breaks = breaks or {"A": 0, "B": 3, "C": 1}
    rows = []
    for seq in ("s1", "s2"):
        for method in ("A", "B", "C"):
            for seed in seeds:
                rows.append({"sequence": seq, "method": method, "seed": seed, "status": "ok", "error": None,
                             "n_frames": 100, "n_registered": registered[method], "n_models": 1 if method != "B" else 2,
                             "n_breaks": breaks[method], "wall_s": {"A": 60.0, "B": 600.0, "C": 120.0}[method],
                             "ate_rmse": {"A": 0.1, "B": 0.5, "C": 0.2}[method] + 0.001 * seed})
    return pd.DataFrame(rows)


def test_dense_ranks_follow_the_paper():
    # Table II, Yanshan Park: registered 2989 / 3327 / 3327 -> nd / fs / fs
    assert dense_ranks({"colmap": 2989, "glomap": 3327, "ours": 3327}, "higher") == {"colmap": 2, "glomap": 1,
                                                                                    "ours": 1}
    # breaks 3 / 5 / 0 -> nd / rd / fs
    assert dense_ranks({"colmap": 3, "glomap": 5, "ours": 0}, "lower") == {"colmap": 2, "glomap": 3, "ours": 1}


def test_tables_rank_and_mark_failures():
    runs = _runs()
    runs.loc[(runs.sequence == "s2") & (runs.method == "C"), ["status", "error"]] = ["failed", "mapper: no init pair"]
    tables = build_tables(runs, ROBUSTNESS)
    s1, s2 = tables
    assert s1.cells["n_registered"]["A"].rank == 1 and s1.cells["n_registered"]["B"].rank == 2
    assert s1.cells["n_breaks"]["B"].rank == 3
    failed = s2.cells["n_registered"]["C"]
    assert failed.failed and failed.rank is None and "no init pair" in failed.failure
    assert s2.cells["n_registered"]["B"].rank == 2


def test_seed_aggregation_mean_std():
    runs = _runs(seeds=(0, 1, 2))
    runs.loc[runs.seed == 1, "n_breaks"] += 3
    table = build_tables(runs, ROBUSTNESS)[0]
    cell = table.cells["n_breaks"]["A"]
    assert cell.mean == pytest.approx(1.0) and cell.std == pytest.approx(np.std([0, 3, 0]))
    assert cell.n_ok == 3


def test_latex_layout_and_colours():
    tex = robustness_table(build_tables(_runs(), ROBUSTNESS), ROBUSTNESS, caption="x")
    assert r"s1 & 100 & \# Registered" in tex and r"\textbf{Time Average} (min)" in tex
    row = next(line for line in tex.splitlines() if "# Breaks" in line)  # the first sequence's row
    assert r"\fs 0" in row and r"\nd 1" in row and r"\rd 3" in row
    # sequences are separated by a booktabs rule (no multirow, no arydshln)
    assert tex.count(r"\cmidrule") == 1 and r"\toprule" in tex and r"\bottomrule" in tex
    assert r"\multirow" not in tex and r"\hdashline" not in tex


def _pdflatex(folder, name: str, tex: str):
    """Compile ``tex`` as ``folder/name.tex``; the PDF's path (the log's tail in the assertion otherwise)."""
    (folder / f"{name}.tex").write_text(tex)
    proc = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", f"{name}.tex"], cwd=folder,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:]
    return folder / f"{name}.pdf"


#: Long method labels, as suites name ablations: side by side they are wider than a landscape page.
WIDE_METHODS = ("oracle", "colmap", "glomap", "wildslam", "wildslam+simulated-depth", "wildslam+no-masks",
                "wildslam+no-depth-prior", "wildslam+no-loop-closure", "wildslam+no-backward-pass")


@pytest.fixture(scope="module")
def compiled_report(tmp_path_factory):
    """The whole tables.tex of a report (provenance comment, robustness, accuracy with GPS rows and PSNR tables,
    failed and published cells, nine long method labels over eight sequences) compiled with pdflatex."""
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex is not installed (apt-get install texlive-latex-recommended to run this check)")
    from reports.build import collect, to_latex
    from reports.load import CompareResults

    folder = tmp_path_factory.mktemp("latex")
    rng = np.random.default_rng(0)
    rows = [{"sequence": f"sequence_{k}", "method": m, "method_name": "oracle" if m == "oracle" else "x", "seed": seed,
             "status": "ok", "error": None, "n_frames": 2700, "n_registered": int(rng.integers(1000, 2700)),
             "n_models": int(rng.integers(1, 4)), "n_breaks": int(rng.integers(0, 9)), "n_outliers": 0,
             "wall_s": float(rng.uniform(60, 6000)), "ate_rmse": float(rng.uniform(0.1, 3)), "auc_1deg": 50.0,
             "scale_drift_pct": 1.5, "psnr_proxy_avg": 20.0, "gps_ate_m": float(rng.uniform(2, 30)),
             "gps_ate_pct": 1.0, "gps_frames": 2000, "gps_accuracy_m": 5.0,
             "input": "simulated-depth" if "simulated" in m else "monocular"}
            for k in range(8) for m in WIDE_METHODS for seed in (0, 1)]
    runs = pd.DataFrame(rows)
    runs.loc[(runs.sequence == "sequence_1") & (runs.method == "colmap") & (runs.seed == 1), ["status", "error"]] = \
        ["timeout", "run exceeded the wall-time limit"]
    report = collect(CompareResults(root=folder, runs=runs))
    report.robustness = build_tables(runs, ROBUSTNESS, published={"sequence_0": {"colmap": {"n_registered": 90.0}}})
    tex = to_latex(report)
    assert r"\label{tab:psnr}" in tex and r"\label{tab:accuracy}" in tex and "GPS ATE (m)" in tex
    return _pdflatex(folder, "t", tex), tex


def test_latex_compiles(compiled_report, tmp_path):
    pdf, tex = compiled_report
    assert pdf.stat().st_size > 1000
    log = pdf.with_suffix(".log").read_text(errors="replace")
    assert "Overfull \\hbox" not in log and "Float too large" not in log  # every table fits its page
    # long tables continue in further floats, whole sequences at a time; the label stays on the first
    assert tex.count(r"\label{tab:overall_res}") == 1 and r"\caption{Reconstruction results (continued).}" in tex
    assert r"\begin{tabular}[b]{@{}c@{}}wildslam+simulated-depth\\{}[simulated depth]\end{tabular}" in tex
    tex = document(robustness_table(build_tables(_runs(), ROBUSTNESS), ROBUSTNESS, caption="Results & more"))
    assert _pdflatex(tmp_path, "u", tex).is_file()


def _ink(image) -> np.ndarray:
    """Whether each pixel of an RGB image is drawn on (not near-white)."""
    return np.asarray(image.convert("L")) < 235


def test_latex_page_one_renders_inside_its_margins(compiled_report, tmp_path):
    """Page 1 of tables.tex as a PNG (pdftoppm): not blank, the rank colours shown, nothing in the side margins."""
    if shutil.which("pdftoppm") is None:
        pytest.skip("pdftoppm is not installed (apt-get install poppler-utils to render page 1 to PNG)")
    from PIL import Image

    pdf, _ = compiled_report
    proc = subprocess.run(["pdftoppm", "-png", "-r", "60", "-f", "1", "-l", "1", "-singlefile", str(pdf),
                           str(tmp_path / "page1")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    image = Image.open(tmp_path / "page1.png").convert("RGB")
    width, height = image.size
    assert (width, height) == (660, 510)  # landscape letter at 60 dpi
    ink = _ink(image)
    assert 0.03 < ink.mean() < 0.6  # a table, not a blank or a black page
    pixels = np.asarray(image).reshape(-1, 3).astype(int)
    green = np.abs(pixels - (153, 218, 161)).max(axis=1) < 25  # \fs: Green!40
    assert green.mean() > 0.002
    margin = int(1.5 / 2.54 * 60) - 3  # geometry's 1.5 cm, less antialiasing
    assert not ink[:, :margin].any() and not ink[:, width - margin:].any()


def test_html_report_screenshot_is_not_blank(tmp_path):
    """The single-file HTML page as headless chromium renders it: a page of text and coloured tables."""
    browser = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)),
                   None)
    if browser is None:
        pytest.skip("no headless browser (apt-get install chromium to screenshot the HTML report)")
    from PIL import Image

    from reports.build import collect, to_html
    from reports.load import CompareResults

    runs = _runs(seeds=(0, 1))
    runs["method_name"] = runs["method"].map({"A": "oracle", "B": "colmap", "C": "wildslam"})
    runs.loc[(runs.sequence == "s2") & (runs.method == "C"), ["status", "error"]] = ["oom", "MemoryError"]
    page = tmp_path / "report.html"
    page.write_text(to_html(collect(CompareResults(root=tmp_path, runs=runs))))
    shot = tmp_path / "shot.png"
    proc = subprocess.run([browser, "--headless", "--disable-gpu", "--no-sandbox", "--hide-scrollbars",
                           f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}", "--window-size=1400,2000",
                           page.as_uri()], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    image = Image.open(shot).convert("RGB")
    assert image.size == (1400, 2000) and shot.stat().st_size > 20_000
    ink = _ink(image)
    assert 0.01 < ink.mean() < 0.6
    rows = np.nonzero(ink.any(axis=1))[0]
    assert rows.max() - rows.min() > 500  # headings, lists and tables down the page, not one line
    pixels = np.asarray(image).reshape(-1, 3).astype(int)
    assert (np.abs(pixels - (0x8F, 0xD1, 0x8F)).max(axis=1) < 12).mean() > 0.001  # the best cells' green


def test_input_condition_is_shown_beside_labels_that_are_not_monocular(tmp_path):
    """A run labelled RGB-D (depth=file) or with a simulated depth prior says so in every report format."""
    from reports.build import collect, to_html, to_latex, to_markdown
    from reports.load import CompareResults

    runs = _runs()
    runs["input"] = runs["method"].map({"A": "monocular", "B": "rgbd", "C": "simulated-depth"})
    runs["reference"] = 0
    tables = build_tables(runs, ROBUSTNESS)
    assert tables[0].header("A") == "A" and tables[0].header("B") == "B [RGB-D]"
    assert tables[0].header("C") == "C [simulated depth]"
    header = markdown_table(tables[0], ROBUSTNESS).splitlines()[0]
    assert header == "| Metric | A | B [RGB-D] | C [simulated depth] |"
    report = collect(CompareResults(root=tmp_path, runs=runs))
    assert set(report.methods) == {"A", "B [RGB-D]", "C [simulated depth]"}
    assert "depth=file" in report.methods["B [RGB-D]"] and "depth=oracle" in report.methods["C [simulated depth]"]
    assert "B [RGB-D]" in to_markdown(report) and "<th>B [RGB-D]</th>" in to_html(report)
    # LaTeX breaks the heading before the tag, so that it does not widen its column
    assert r"& \begin{tabular}[b]{@{}c@{}}B\\{}[RGB-D]\end{tabular} &" in to_latex(report)
    assert r"\textit{A}" not in to_latex(report)
    legacy = _runs()  # a results table written before the input column: no tags
    assert build_tables(legacy, ROBUSTNESS)[0].header("B") == "B"


def test_regress_verdicts():
    base = _runs(seeds=(0, 1, 2))
    findings = compare_to_baseline(base, baseline_from_runs(base))
    assert {f.verdict for f in findings} == {"equivalent"}
    worse = base.copy()
    worse.loc[(worse.sequence == "s1") & (worse.method == "A"), "n_breaks"] += 1
    worse.loc[(worse.sequence == "s2") & (worse.method == "C"), "n_registered"] -= 2
    bad = {(f.sequence, f.method, f.metric) for f in compare_to_baseline(worse, baseline_from_runs(base))
           if f.verdict == "worse"}
    assert bad == {("s1", "A", "n_breaks"), ("s2", "C", "n_registered")}
    # a tolerance of one break accepts the planted break
    tolerant = compare_to_baseline(worse, baseline_from_runs(base), gate_metrics({"n_breaks": 1}))
    assert ("s1", "A", "n_breaks") not in {(f.sequence, f.method, f.metric) for f in tolerant if f.verdict == "worse"}


def test_regress_ignores_floating_point_noise_in_an_exact_ate():
    """An exact reference's ATE (1e-15 m) that moves by 20 % of itself is no regression; a real one is."""
    base = _runs(seeds=(0,))
    base["ate_rmse"] = 2.0e-15
    noisy = base.copy()
    noisy["ate_rmse"] = 2.5e-15
    assert {f.verdict for f in compare_to_baseline(noisy, baseline_from_runs(base)) if f.metric == "ate_rmse"} \
        == {"equivalent"}
    real = base.copy()
    real["ate_rmse"] = 0.05
    assert {f.verdict for f in compare_to_baseline(real, baseline_from_runs(base)) if f.metric == "ate_rmse"} \
        == {"worse"}


def test_a_merged_baseline_holds_the_worse_of_two_machines_values(tmp_path):
    """``regress --update --merge``: the same runs recorded on two machines whose floating point differs give
    one baseline that both meet; a real regression still fails it."""
    first, second = _runs(seeds=(0, 1)), _runs(seeds=(0, 1))
    second.loc[(second.sequence == "s1") & (second.method == "A"), "ate_rmse"] *= 1.3
    first.loc[(first.sequence == "s2") & (first.method == "C"), "n_registered"] -= 1
    base_dir, other_dir = tmp_path / "first", tmp_path / "second"
    base_dir.mkdir(), other_dir.mkdir()
    first.to_csv(base_dir / "results.csv", index=False)
    second.to_csv(other_dir / "results.csv", index=False)
    baseline = tmp_path / "b.json"
    assert run_cli("regress", str(base_dir), "--baseline", str(baseline), "--update").returncode == 0
    assert run_cli("regress", str(other_dir), "--baseline", str(baseline)).returncode == 1  # differs
    proc = run_cli("regress", str(other_dir), "--baseline", str(baseline), "--update", "--merge")
    assert proc.returncode == 0 and "merged into" in proc.stdout, proc.stdout + proc.stderr
    for folder in (base_dir, other_dir):
        proc = run_cli("regress", str(folder), "--baseline", str(baseline))
        assert proc.returncode == 0, proc.stdout + proc.stderr
    merged = merge_worse(baseline_from_runs(first), baseline_from_runs(second))
    entry = merged["entries"]["s1|A"]
    assert entry["ate_rmse"] == baseline_from_runs(second)["entries"]["s1|A"]["ate_rmse"]
    assert merged["entries"]["s2|C"]["n_registered"] == baseline_from_runs(first)["entries"]["s2|C"]["n_registered"]
    worse = second.copy()
    worse.loc[(worse.sequence == "s1") & (worse.method == "A"), "n_breaks"] += 1
    assert [(f.sequence, f.method) for f in compare_to_baseline(worse, merged)
            if f.metric == "n_breaks" and f.verdict == "worse"] == [("s1", "A")]
    assert run_cli("regress", str(base_dir), "--baseline", str(baseline), "--merge").returncode == 2


def test_bootstrap_verdicts():
    assert verdict_for(np.array([0.0, 0.0, 0.0]), 0.0)[0] == "equivalent"
    assert verdict_for(np.array([1.0, 1.2, 0.9]), 0.0)[0] == "worse"
    assert verdict_for(np.array([-1.0, -1.2, -0.9]), 0.0)[0] == "better"
    assert verdict_for(np.array([-1.0, 1.0, 0.0, 2.0]), 0.1)[0] == "inconclusive"


def test_regress_cli(tmp_path):
    base_dir, cur_dir = tmp_path / "base", tmp_path / "cur"
    base_dir.mkdir(), cur_dir.mkdir()
    runs = _runs()
    runs.to_csv(base_dir / "results.csv", index=False)
    proc = run_cli("regress", str(base_dir), "--baseline", str(tmp_path / "b.json"), "--update")
    assert proc.returncode == 0, proc.stderr
    runs.to_csv(cur_dir / "results.csv", index=False)
    proc = run_cli("regress", str(cur_dir), "--baseline", str(tmp_path / "b.json"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    runs.loc[0, "n_breaks"] += 1
    runs.loc[2, "n_registered"] -= 2
    runs.to_csv(cur_dir / "results.csv", index=False)
    proc = run_cli("regress", str(cur_dir), "--baseline", str(tmp_path / "b.json"))
    assert proc.returncode == 1
    assert "WORSE  s1 / A / n_breaks" in proc.stdout and "WORSE  s1 / C / n_registered" in proc.stdout
    proc = run_cli("regress", str(cur_dir), "--baseline", str(tmp_path / "missing.json"))
    assert proc.returncode == 2 and "missing.json" in proc.stderr


def test_report_of_a_compare_shows_breaks_and_models(tmp_path):
    """A compare of oracle variants: the report's tables show the injected break and the split models."""
    suite = tmp_path / "suite.toml"
    suite.write_text('sequences = ["tiny"]\nseeds = 1\n[methods.clean]\nmethod = "oracle"\n'
                     '[methods.breaks]\nmethod = "oracle"\njumps = 1\n'
                     '[methods.split]\nmethod = "oracle"\nsplit = 2\n')
    out = tmp_path / "cmp"
    proc = run_cli("compare", "--suite", str(suite), "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    md = (out / "report" / "report.md").read_text()
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in md.splitlines() if line.startswith("| #")}
    # columns: clean, breaks, split; all three are references (oracle), so shown but never ranked
    assert rows["# Breaks"][:2] == ["0", "1"]
    assert rows["# Models"][0] == "1" and rows["# Models"][2] == "2"
    assert rows["# Registered"][0] == "24" and rows["# Registered"][2] == "12"
    assert "¹" not in "".join(c for r in rows.values() for c in r)
    plots = sorted(p.name for p in (out / "report" / "plots").iterdir())
    assert "trajectory_tiny.png" in plots and "time_per_stage.png" in plots
    html = (out / "report" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(plots)
    assert "Breaks: per model" in md and "Penalised ATE" in md  # the definitions are printed
    tex = (out / "report" / "tables.tex").read_text()
    assert r"\textbf{Time Average}" in tex and r"\fs" not in tex.split(r"\begin{document}")[1]
    # provenance: the suite file's hash and each run's commit and limits, recorded at the source
    sha = hashlib.sha256(suite.read_bytes()).hexdigest()
    assert json.loads((out / "compare.json").read_text())["suite"]["source_sha256"] == sha
    result = json.loads(next((out / "runs").glob("*/clean/seed-0/result.json")).read_text())
    assert set(result["details"]["harness"]) >= {"git_commit", "git_dirty", "timeout_s", "memory_limit_gb"}
    provenance = json.loads((out / "report" / "report.json").read_text())["provenance"]
    assert provenance["suite"]["sha256"] == sha and provenance["limits"]["source"].startswith("result.json")
    assert sha in tex.split(r"\documentclass")[0] and "## Provenance" in md


def test_the_report_command_shows_the_papers_numbers_of_a_manifest_sequence(tmp_path):
    """``wildbench report`` gives the report the datasets manifest's published numbers (here of ``lund``)."""
    runs = _runs()
    runs["sequence"] = runs["sequence"].map({"s1": "lund", "s2": "s2"})
    runs.to_csv(tmp_path / "results.csv", index=False)
    proc = run_cli("report", str(tmp_path), "--format", "md", "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    md = (tmp_path / "report" / "report.md").read_text()
    header = next(line for line in md.splitlines() if "colmap (published)" in line)
    registered = next(line for line in md.splitlines()[md.splitlines().index(header):] if "# Registered" in line)
    assert "1437" in registered
