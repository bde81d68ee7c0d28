"""Assemble a compare's report: Markdown, single-file HTML (images embedded), LaTeX and ``report.json``.

Every format carries the provenance of the numbers (:mod:`reports.provenance`: when the report
was built and the runs ran, code version and git commit, machines, seeds, limits, the suite file and
its SHA-256, package versions and each method's config); ``report.json`` holds it under
``provenance``.

What the report knows of the datasets comes from its caller: the paper's published numbers of the
sequences (``published``) and the way from a sequence spec to its folder for the plots (``resolve``).
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from reports.columns import ACCURACY, GPS_COLUMNS, PSNR, ROBUSTNESS, TIME_TOLERANCE
from reports.latex import accuracy_table, document, has_published, psnr_table, robustness_table
from reports.load import CompareResults, Resolve, as_folder, load_compare
from reports.provenance import collect_provenance, provenance_items
from reports.tables import (INPUT_TAGS, SequenceTable, build_tables, display_label, markdown_table, method_inputs,
                            reference_methods)
from wildbench.core.fsutil import atomic_write_text
from wildbench.core.logs import brief
from wildbench.core.progress import Progress, null_progress

FORMATS = ("md", "html", "latex")


@dataclass(kw_only=True)
class Report:
    """Everything a report shows, independent of the output format."""

    title: str
    robustness: list[SequenceTable]
    accuracy: list[SequenceTable]
    psnr: list[SequenceTable]
    definitions: list[str]
    methods: dict[str, str]  # method label (with its input tag when not monocular) -> description
    #: sequence, method, seed, the whole reason (from the run folder's result.json), status, run folder
    failures: list[tuple[str, str, int, str, str, str]]
    plots: dict[str, Path] = field(default_factory=dict)  # caption -> PNG
    #: :func:`reports.provenance.collect_provenance` of the compare folder.
    provenance: dict = field(default_factory=dict)

    @property
    def provenance_items(self) -> list[tuple[str, str]]:
        return provenance_items(self.provenance) if self.provenance else []


def _definitions() -> list[str]:
    from metrics.evaluate import MetricsConfig
    from metrics.psnr import PROXY_LABEL

    lines = []
    text = MetricsConfig().describe()
    lines += [line for line in str(text).splitlines() if line.strip()]
    lines.append(f"PSNR: {PROXY_LABEL} — a CPU radiance-field proxy of the paper's Nerfacto protocol (metrics.psnr), "
                 "not Nerfacto itself; the paper's published Nerfacto values are shown beside it, never ranked "
                 "against it. Compute it with 'wildbench compare --psnr' or 'wildbench metrics --psnr'.")
    lines.append("Cells show the mean over successful seeds (± standard deviation when several); "
                 "a run that failed is shown by how it failed — timeout, oom (out of memory), killed or failed, "
                 "from its status (or, for a plain failure, a time or memory limit its error names) — with its "
                 "reason, and never ranked.")
    lines.append("Ranks: the best three distinct values per sequence and metric (ties share a rank); reference "
                 "runs such as the oracle (marked '(reference)': it reads the ground truth) are shown but never "
                 "ranked or shaded; "
                 "published values from the paper take part in the ranking and are marked as published.")
    lines.append("Time ranks count only differences outside the noise: two times tie when the ranges (min..max) "
                 "of their seeds overlap, or, where either has a single seed, when they differ by at most "
                 f"{TIME_TOLERANCE:.0%} of the larger one; each value ties with the best value of the rank above "
                 "it when within that noise. The LaTeX Time Average (references left out) ties the same way "
                 f"within {TIME_TOLERANCE:.0%}.")
    return lines


def _method_descriptions(results: CompareResults) -> dict[str, str]:
    out: dict[str, str] = {}
    inputs = method_inputs(results.runs)
    references = reference_methods(results.runs)
    for method, group in results.runs.groupby("method", sort=False):
        row = group.iloc[0]
        name = row.get("method_name", method)
        config = row.get("config")
        text = f"reconstructor `{name}`"
        if isinstance(config, str) and config not in ("", "{}"):
            text += f", config {config}"
        conditions = [str(v) for v in dict.fromkeys(group["input"].dropna())] if "input" in group else []
        conditions = [c for c in conditions if c and c != "monocular"]
        if conditions:
            text += " — input " + "; ".join(
                f"{INPUT_TAGS[c][0]}: {INPUT_TAGS[c][1]}" if c in INPUT_TAGS else c for c in conditions) + \
                ", not monocular"
        if str(method) in references:
            text += " — REFERENCE (ground truth, not a method to rank)"
        out[display_label(str(method), inputs, str(method) in references)] = text
    return out


#: Published metric names of the manifest (``overall`` table) -> results-table columns, with a scale.
PUBLISHED_COLUMNS = {"registered": ("n_registered", 1.0), "models": ("n_models", 1.0), "breaks": ("n_breaks", 1.0),
                     "minutes": ("wall_s", 60.0)}


#: The paper's published numbers of those of the given sequences that it has numbers for, by sequence, as
#: :func:`wildbench.data.ingest.manifest.published_of` gives them (the application passes that function).
Published = Callable[[list[str]], Mapping[str, Mapping[str, Any]]]


def _published(sequences: list[str], published: Published | None) -> dict[str, dict[str, dict[str, float]]]:
    """``{sequence: {method: {column: value}}}`` of the paper's numbers for ``sequences`` (none without
    ``published``)."""
    found: dict[str, dict[str, dict[str, float]]] = {}
    if published is None:
        return found
    for sequence, numbers in published(sequences).items():
        per_method: dict[str, dict[str, float]] = {}
        for method, values in numbers.get("overall", {}).items():
            for key, (column, scale) in PUBLISHED_COLUMNS.items():
                if values.get(key) is not None:
                    per_method.setdefault(method, {})[column] = float(values[key]) * scale
        for method, values in numbers.get("psnr", {}).items():  # Nerfacto PSNR, shown beside the proxy
            for key in ("avg", "min", "max"):
                if values.get(key) is not None:
                    per_method.setdefault(method, {})[f"psnr_proxy_{key}"] = float(values[key])
        if per_method:
            found[sequence] = per_method
    return found


def _whole_reason(results: CompareResults, row) -> str:
    """The run's whole failure reason: ``error`` of its ``result.json`` (the table keeps the first line only)."""
    folder = results.run_dir(row)
    if folder is not None:
        try:
            error = json.loads((folder / "result.json").read_text()).get("error")
        except (OSError, ValueError, AttributeError):
            error = None
        if isinstance(error, str) and error.strip():
            return error.strip()
    error = row.get("error")
    return "" if error is None or error != error else str(error).strip()


def _failures(results: CompareResults) -> list[tuple[str, str, int, str, str, str]]:
    runs = results.runs
    out = []
    for _, row in runs[runs["status"] != "ok"].iterrows():
        run_dir = row.get("run_dir")
        run_dir = "" if run_dir is None or run_dir != run_dir else str(run_dir)
        out.append((str(row["sequence"]), str(row["method"]), int(row["seed"]), _whole_reason(results, row),
                    str(row["status"]), run_dir))
    return out


def _md_cell(text: str) -> str:
    """``text`` safe in one Markdown table cell: HTML and pipes escaped, line breaks as ``<br>``."""
    return "<br>".join(html.escape(line).replace("|", "\\|") for line in text.splitlines()) or " "


def _fence(text: str) -> str:
    """A backtick fence longer than any run of backticks in ``text`` (so the block cannot end early)."""
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    return "`" * max(3, longest + 1)


def _markdown_failures(failures: list[tuple[str, str, int, str, str, str]]) -> list[str]:
    parts = ["", "## Failed runs", "",
             "| Sequence | Method | Seed | Status | Run folder | Reason (first and last line) |", "|---|---|---|---|---|---|"]
    for s, m, k, reason, status, run_dir in failures:
        first = brief(reason) or "unknown"
        parts.append(f"| {_md_cell(s)} | {_md_cell(m)} | {k} | {_md_cell(status)} | "
                     f"{_md_cell(run_dir) if run_dir else '–'} | {_md_cell(first)} |")
    parts += ["", "### Failure reasons in full"]
    for s, m, k, reason, status, run_dir in failures:
        where = f" (`{run_dir}`)" if run_dir else ""
        fence = _fence(reason)
        parts += ["", f"#### {_md_cell(s)} × {_md_cell(m)}, seed {k}: {_md_cell(status)}{where}", "",
                  f"{fence}text", reason or "unknown", fence]
    return parts


def _html_reason(reason: str) -> str:
    """The whole reason in a ``<pre>``, folded under its first and last line when it has several."""
    lines = reason.splitlines() or ["unknown"]
    if len(lines) == 1:
        return f"<pre>{html.escape(lines[0])}</pre>"
    return (f"<details><summary>{html.escape(brief(reason))}</summary><pre>{html.escape(reason)}</pre>"
            "</details>")


def collect(results: CompareResults, plots_dir: Path | None = None, progress: Progress = null_progress, *,
            published: Published | None = None, resolve: Resolve = as_folder) -> Report:
    """The report of ``results``: tables beside the paper's numbers that ``published`` gives, and with ``plots_dir``
    the plots, their sequences found by ``resolve``."""
    runs = results.runs
    published = _published(results.sequences, published)
    failures = _failures(results)
    report = Report(title=f"wildbench compare: {results.root.name}",
                    robustness=build_tables(runs, ROBUSTNESS, results.methods, published),
                    accuracy=build_tables(runs, ACCURACY, results.methods),
                    psnr=build_tables(runs, PSNR, results.methods, published),
                    definitions=_definitions(), methods=_method_descriptions(results), failures=failures,
                    provenance=collect_provenance(results))
    if plots_dir is not None:
        from reports.plots import make_plots

        report.plots = make_plots(results, plots_dir, progress=progress, resolve=resolve)
    return report


def shows_gps(tables: list[SequenceTable]) -> bool:
    """Whether any of ``tables`` has a GPS row (some run of its sequence was scored against a GPS track)."""
    return any(column in t.cells for t in tables for column in GPS_COLUMNS)


#: What the accuracy section says of its GPS rows, when it has any.
GPS_NOTE = ("GPS rows: against the sequence's GPS track (local ENU metres), the largest model Sim(3)-aligned "
            "to it on the frames with both; # GPS frames and the track's stated accuracy are not ranked")


def _sections(report: Report):
    """``(heading, tables with cells, metric specs, note)`` of every non-empty table section, in report order;
    ``note`` (or "") says what the section's rows are measured against where the heading cannot."""
    gps = shows_gps(report.accuracy)
    for heading, tables, specs, note in (
            ("Robustness (the paper's Table II)", report.robustness, ROBUSTNESS, ""),
            ("Accuracy against ground truth" + (" and GPS" if gps else ""), report.accuracy, ACCURACY,
             GPS_NOTE + "." if gps else ""),
            ("Rendering (PSNR proxy)", report.psnr, PSNR, "")):
        shown = [t for t in tables if t.cells]
        if shown:
            yield heading, shown, specs, note


def to_markdown(report: Report, image_links: bool = True) -> str:
    parts = [f"# {report.title}", "", "## Methods", ""]
    parts += [f"- **{m}**: {d}" for m, d in report.methods.items()]
    if report.provenance_items:
        parts += ["", "## Provenance", ""]
        parts += [f"- **{html.escape(label, quote=False)}**: {html.escape(text, quote=False)}"
                  for label, text in report.provenance_items]
    for heading, shown, specs, note in _sections(report):
        parts += ["", f"## {heading}"] + (["", note] if note else [])
        for table in shown:
            frames = f" ({table.n_frames} frames)" if table.n_frames else ""
            parts += ["", f"### {table.sequence}{frames}", "", markdown_table(table, specs)]
    if report.failures:
        parts += _markdown_failures(report.failures)
    if report.plots and image_links:
        parts += ["", "## Plots"]
        parts += [f"\n![{caption}](plots/{path.name})" for caption, path in report.plots.items()]
    parts += ["", "## Definitions", ""] + [f"- {line}" for line in report.definitions]
    return "\n".join(parts) + "\n"


#: What the cell colours of the HTML tables mean, shown above the first table.
COLOUR_KEY = ("<p class='key'>Cells: <span class='r1'>best</span><span class='r2'>second</span>"
              "<span class='r3'>third</span><span class='ref'>reference, not ranked</span>"
              "<span class='failed'>failed</span> (per sequence and metric; ties share a colour)</p>")


def to_html(report: Report) -> str:
    """One self-contained HTML page: the Markdown tables rendered as HTML, images inlined as base64."""
    body = [f"<h1>{html.escape(report.title)}</h1>", "<h2>Methods</h2><ul>"]
    body += [f"<li><b>{html.escape(m)}</b>: {html.escape(d)}</li>" for m, d in report.methods.items()]
    body.append("</ul>")
    if report.provenance_items:
        body.append("<h2>Provenance</h2><ul class='provenance'>")
        body += [f"<li><b>{html.escape(label)}</b>: {html.escape(text)}</li>"
                 for label, text in report.provenance_items]
        body.append("</ul>")
    for n, (heading, shown, specs, note) in enumerate(_sections(report)):
        body.append(f"<h2>{html.escape(heading)}</h2>" + (f"<p class='note'>{html.escape(note)}</p>" if note else ""))
        if n == 0:
            body.append(COLOUR_KEY)
        for table in shown:
            frames = f" ({table.n_frames} frames)" if table.n_frames else ""
            body.append(f"<h3>{html.escape(table.sequence + frames)}</h3><table><tr><th>Metric</th>"
                        + "".join(f"<th>{html.escape(table.header(m))}</th>" for m in table.methods) + "</tr>")
            for spec in specs:
                row = table.cells.get(spec.column)
                if row is None:
                    continue
                cells = []
                for method in table.methods:
                    cell = row.get(method)
                    text = cell.text(spec) if cell else "–"
                    title = html.escape(cell.failure or "") if cell and cell.failed else ""
                    cls = f"r{cell.rank}" if cell and cell.rank else ("failed" if cell and cell.failed else "")
                    if method in table.references:
                        cls = (cls + " ref").strip()
                    cells.append(f'<td class="{cls}" title="{title}">{html.escape(text)}</td>')
                body.append(f"<tr><td>{html.escape(spec.label)}</td>{''.join(cells)}</tr>")
            body.append("</table>")
    if report.failures:
        body.append("<h2>Failed runs</h2><table><tr><th>Sequence</th><th>Method</th><th>Seed</th><th>Status</th>"
                    "<th>Run folder</th><th>Reason</th></tr>")
        body += [f"<tr><td>{html.escape(s)}</td><td>{html.escape(m)}</td><td>{k}</td><td>{html.escape(st)}</td>"
                 f"<td><code>{html.escape(d) if d else '–'}</code></td><td class='reason'>{_html_reason(r)}</td></tr>"
                 for s, m, k, r, st, d in report.failures]
        body.append("</table>")
    if report.plots:
        body.append("<h2>Plots</h2>")
        for caption, path in report.plots.items():
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(caption)}">'
                        f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    body.append("<h2>Definitions</h2><ul>" + "".join(f"<li>{html.escape(d)}</li>" for d in report.definitions)
                + "</ul>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;margin:8px 0}"
             "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
             "td:first-child,th:first-child,td.reason{text-align:left}"
             ".key span{display:inline-block;border:1px solid #ccc;padding:1px 8px;margin-right:6px}"
             ".r1{background:#8fd18f;font-weight:bold}.r2{background:#b8f0c8}.r3{background:#fff3a0}"
             ".failed{color:#999}.ref{font-style:italic;background:#f0f0f0}"
             "img{max-width:100%}pre{white-space:pre-wrap;margin:0;text-align:left}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(report.title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def _caption_notes(tables: list[SequenceTable], time: bool = False) -> str:
    """What a caption must say about its cells: italics (only when published values are shown), references,
    time ties."""
    notes = []
    if has_published(tables):
        notes.append("published numbers from the paper in italics")
    references = sorted(set().union(*(t.references for t in tables)) & set(tables[0].methods)) if tables else []
    if references:
        notes.append(", ".join(references) + (" (reference) reads the ground truth and is not ranked"
                                               if len(references) == 1 else
                                               " (references) read the ground truth and are not ranked"))
    if time:
        notes.append(f"times within noise share a colour (seed ranges overlap, or within {TIME_TOLERANCE:.0%} "
                     "with one seed); Time Average over the sequences each method succeeded on")
    return "; ".join(notes)


def to_latex(report: Report) -> str:
    robustness = [t for t in report.robustness if t.cells]
    notes = _caption_notes(robustness, time=True)
    bodies = [robustness_table(robustness, ROBUSTNESS, caption="Reconstruction results (measured"
                                                                + (f"; {notes}" if notes else "") + ").")]
    accuracy = [t for t in report.accuracy if t.cells]
    if accuracy:
        notes = "; ".join(n for n in (_caption_notes(accuracy), GPS_NOTE if shows_gps(accuracy) else "") if n)
        bodies.append(accuracy_table(accuracy, ACCURACY, caption="Accuracy against ground truth (Sim(3)-aligned; "
                                                                   "AUC and completeness: higher is better"
                                                                   + (f"; {notes}" if notes else "") + ")."))
    psnr = [t for t in report.psnr if t.cells]
    if psnr:
        notes = _caption_notes(psnr)
        bodies.append(psnr_table(psnr, PSNR, caption="Rendering results: average/min/max PSNR (CPU "
                                                      "radiance-field proxy) over segments"
                                                      + (f"; {notes}" if notes else "") + "."))
    header = ["Provenance of these tables (wildbench report):"] + [f"{label}: {text}" for label, text in
                                                                    report.provenance_items]
    return document(*bodies, header=header if report.provenance_items else None)


def write_report(compare_dir: str | Path, formats: tuple[str, ...] = FORMATS, out: str | Path | None = None,
                 plots: bool = True, progress: Progress = null_progress, *, published: Published | None = None,
                 resolve: Resolve = as_folder) -> list[Path]:
    """Write the report files; returns their paths. ``out`` is a file (one format) or a folder.

    ``progress`` is called as plots are drawn (stage ``plots``, one call per figure); ``published`` and
    ``resolve`` are those of :func:`collect`.
    """
    results = load_compare(compare_dir)
    unknown = set(formats) - set(FORMATS)
    if unknown:
        from wildbench.core.errors import InputError

        raise InputError(None, f"unknown report format(s) {', '.join(sorted(unknown))}; known: {', '.join(FORMATS)}")
    out_path = Path(out) if out is not None else results.root / "report"
    single_file = out is not None and len(formats) == 1 and out_path.suffix != ""
    folder = out_path.parent if single_file else out_path
    folder.mkdir(parents=True, exist_ok=True)
    report = collect(results, plots_dir=folder / "plots" if plots else None, progress=progress, published=published,
                     resolve=resolve)
    writers = {"md": ("report.md", to_markdown), "html": ("report.html", to_html), "latex": ("tables.tex", to_latex)}
    written = []
    for fmt in formats:
        name, writer = writers[fmt]
        target = out_path if single_file else folder / name
        atomic_write_text(target, writer(report))
        written.append(target)
    atomic_write_text(folder / "report.json", json.dumps({"provenance": report.provenance,
                                                          "definitions": report.definitions,
                                                          "failures": report.failures,
                                                          "plots": {k: str(v) for k, v in report.plots.items()}},
                                                         indent=2, default=str))
    return written
