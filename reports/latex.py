r"""LaTeX tables in the style of the paper (booktabs, ``\fs``/``\nd``/``\rd`` cells).

Colouring rule (the paper's Table II): per sequence and metric, the best
distinct value is ``\fs`` (bold, dark green), the second ``\nd``, the third
``\rd``; ties share a colour.  Registered images: higher is better; models,
breaks and time: lower is better; times tie within their noise
(:func:`reports.tables.noise_ranks`).  References (the oracle) are never
coloured.  A "Time Average" row closes the robustness table; it leaves out
references.

Packages: only ``xcolor`` and ``booktabs`` (TeX Live's latex-recommended
collection; Debian/Ubuntu ``texlive-latex-recommended``) and ``colortbl``,
``graphicx`` and ``geometry`` (latex-base; ``texlive-latex-base``); no
``multirow`` or ``arydshln``.  :data:`PACKAGES` lists them and
:func:`document` writes them in a comment at the top of the file.

Layout for a page: method headings break before their input tag and
``(reference)``/``(published)`` (a one-column ``tabular`` in the heading
cell); a table wider than the text is scaled down to its width (the
``wbfit`` environment of :data:`MACROS`, never scaled up); and a metric
table of many sequences is split into floats of at most :data:`MAX_ROWS`
metric rows (whole sequences; the first float keeps the label, the others
are captioned "(continued)", the Time Average closes the last).
"""

from __future__ import annotations

import re

import numpy as np

from reports.columns import TIME_TOLERANCE, MetricSpec
from reports.tables import Cell, SequenceTable, noise_ranks

#: LaTeX package -> where it comes from (TeX Live collection; Debian/Ubuntu package).
PACKAGES = {
    "xcolor": "latex-recommended (texlive-latex-recommended); options dvipsnames,table",
    "booktabs": "latex-recommended (texlive-latex-recommended)",
    "colortbl": "latex-base (texlive-latex-base); loaded by xcolor's table option",
    "graphicx": "latex-base (texlive-latex-base); \\resizebox of the wbfit environment",
    "geometry": "latex-base (texlive-latex-base); only for this standalone document",
}
MACROS = r"""\colorlet{colorFst}{Green!40}
\colorlet{colorSnd}{SpringGreen!50}
\colorlet{colorTrd}{Yellow!40}
\newcommand{\fs}{\cellcolor{colorFst}\bfseries}
\newcommand{\nd}{\cellcolor{colorSnd}}
\newcommand{\rd}{\cellcolor{colorTrd}}
\newsavebox{\wbbox}
\newenvironment{wbfit}{\begin{lrbox}{\wbbox}}{\end{lrbox}%
  \ifdim\wd\wbbox>\linewidth\resizebox{\linewidth}{!}{\usebox{\wbbox}}\else\usebox{\wbbox}\fi}"""
PREAMBLE = r"""\documentclass{article}
\usepackage[dvipsnames,table]{xcolor}
\usepackage{booktabs}
\usepackage{graphicx}
\usepackage[margin=1.5cm,landscape]{geometry}
\makeatletter
\setlength{\@fptop}{0pt}
\makeatother
""" + MACROS + "\n\\begin{document}\n"
#: Most metric rows in one float of the standalone document: a landscape page of 10 pt type holds about 36
#: with the caption and headings; longer tables continue in the next float, whole sequences at a time.
MAX_ROWS = 32
RANK_MACRO = {1: r"\fs ", 2: r"\nd ", 3: r"\rd "}
_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
            "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "°": r"$^{\circ}$",
            "±": r"$\pm$", "×": r"$\times$", "–": "--", "—": "---"}


def escape(text: str) -> str:
    """Escape LaTeX special characters (and the few non-ASCII signs reports use)."""
    return "".join(_SPECIAL.get(ch, ch) for ch in str(text))


def _cell(cell: Cell | None, spec: MetricSpec) -> str:
    if cell is None:
        return "--"
    if cell.failed or cell.mean is None:
        return r"\textcolor{gray}{" + escape(cell.failed_text) + "}" if cell.failed and cell.n_runs else "--"
    value = spec.fmt.format(cell.mean * spec.scale)
    spread = spec.fmt.format((cell.std or 0.0) * spec.scale)
    if cell.n_ok > 1 and float(spread) != 0.0:
        value += r"{\scriptsize$\pm$" + spread + "}"
    if cell.n_ok < cell.n_runs:
        value += r"{\scriptsize\textcolor{gray}{ (" + f"{cell.n_runs - cell.n_ok}/{cell.n_runs} " \
                 + escape(cell.failed_text) + ")}}"
    if cell.published:
        value = r"\textit{" + value + "}"
    return RANK_MACRO.get(cell.rank or 0, "") + value


def has_published(tables: list[SequenceTable]) -> bool:
    """Whether any cell of ``tables`` holds a published (paper) value."""
    return any(c.published and c.mean is not None for t in tables for row in t.cells.values() for c in row.values())


def heading(text: str) -> str:
    """A column heading, broken before its input tag and ``(reference)``/``(published)`` so that long labels
    (``wildslam+simulated-depth [simulated depth]``) do not widen their column."""
    parts = [escape(p) for p in re.split(r" (?=[\[(])", text) if p]
    if len(parts) <= 1:
        return escape(text)
    return r"\begin{tabular}[b]{@{}c@{}}" + r"\\{}".join(parts) + r"\end{tabular}"


def _header(tables: list[SequenceTable], methods: list[str]) -> str:
    """Method headings in plain type (italics mark published values only)."""
    return " & ".join(heading(tables[0].header(m)) for m in methods)


def _floats(blocks: list[list[str]], head: list[str], tail: list[str], caption: str, label: str,
            environment: str, rule: str) -> str:
    """``blocks`` (each sequence's rows) in floats of at most :data:`MAX_ROWS` rows, sequences kept whole;
    ``head`` opens each tabular, ``tail`` (e.g. the Time Average) closes the last, ``rule`` separates
    sequences."""
    chunks: list[list[list[str]]] = [[]]
    for block in blocks:
        if chunks[-1] and sum(map(len, chunks[-1])) + len(block) > MAX_ROWS:
            chunks.append([])
        chunks[-1].append(block)
    short = escape(caption.split(" (")[0].rstrip("."))
    out = []
    for k, chunk in enumerate(chunks):
        body = [line for i, block in enumerate(chunk) for line in ([rule] if i else []) + block]
        last = k == len(chunks) - 1
        out += [rf"\begin{{{environment}}}", r"\centering",
                rf"\caption{{{escape(caption)}}}" if k == 0 else rf"\caption{{{short} (continued).}}",
                r"\begin{wbfit}", *head, *body, *(tail if last else []), r"\bottomrule", r"\end{tabular}",
                r"\end{wbfit}", *([rf"\label{{{label}}}"] if k == 0 else []), rf"\end{{{environment}}}"]
    return "\n".join(out)


def metric_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str, label: str,
                 time_average: bool = False) -> str:
    """Sequence, #frames, metric rows per method (the paper's Table II layout); ``time_average`` closes
    it with the mean time of each method over the sequences it succeeded on (references left out)."""
    tables = [t for t in tables if any(s.column in t.cells for s in specs)]
    methods = tables[0].methods if tables else []
    n_cols = 3 + len(methods)
    head = [r"\begin{tabular}[t]{lll" + "c" * len(methods) + "}", r"\toprule",
            r"\textbf{Sequence} & \textbf{\#frames} & \textbf{Metrics} & " + _header(tables, methods) + r" \\",
            r"\midrule"]
    blocks: list[list[str]] = []
    time_means: dict[str, list[float]] = {m: [] for m in methods}
    for table in tables:
        rows = [spec for spec in specs if spec.column in table.cells]
        block = []
        for i, spec in enumerate(rows):
            frames = table.n_frames if table.n_frames is not None else "--"
            first = f"{escape(table.sequence)} & {frames}" if i == 0 else " & "
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            block.append(f"{first} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        blocks.append(block)
        for m in methods:
            cell = table.cells.get("wall_s", {}).get(m)
            if cell is not None and not cell.failed and cell.mean is not None:
                time_means[m].append(cell.mean)
    lines: list[str] = []
    time_spec = next((s for s in specs if s.column == "wall_s"), None)
    if time_average and time_spec is not None and tables:
        lines.append(r"\midrule")
        references = set().union(*(t.references for t in tables))
        averages = {m: Cell(mean=float(np.mean(v)), n_ok=1, n_runs=1) for m, v in time_means.items()
                    if v and m not in references}
        shown = {m: float(time_spec.fmt.format(c.mean * time_spec.scale)) for m, c in averages.items()}
        ranks = noise_ranks(averages, "lower", time_spec.noise_tolerance or TIME_TOLERANCE, shown)
        cells = [(RANK_MACRO.get(ranks.get(m, 0), "") + time_spec.fmt.format(averages[m].mean * time_spec.scale))
                 if m in averages else "--" for m in methods]
        lines.append(r"\textbf{Time Average} (min) & & & " + " & ".join(cells) + r" \\")
    return _floats(blocks, head, lines, caption, label, "table*", rf"\cmidrule(lr){{1-{n_cols}}}")


def robustness_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str,
                     label: str = "tab:overall_res") -> str:
    """Table II of the paper: sequence, #frames, metric rows per method, and a Time Average row."""
    return metric_table(tables, specs, caption, label, time_average=True)


def accuracy_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str,
                   label: str = "tab:accuracy") -> str:
    """Accuracy against ground truth in the same layout (ATE, RPE, scale drift, AUC ...)."""
    return metric_table(tables, specs, caption, label)


def psnr_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str,
               label: str = "tab:psnr") -> str:
    """The paper's PSNR table (Table IV): Avg/min/max rows per sequence, one column per method."""
    tables = [t for t in tables if any(s.column in t.cells for s in specs)]
    methods = tables[0].methods if tables else []
    head = [r"\begin{tabular}[t]{l" + "c" * (len(methods) + 1) + "}", r"\toprule",
            r"\textbf{Sequence} & & " + _header(tables, methods) + r" \\", r"\midrule"]
    blocks = []
    for table in tables:
        rows = [spec for spec in specs if spec.column in table.cells]
        block = []
        for i, spec in enumerate(rows):
            first = escape(table.sequence) if i == 0 else ""
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            block.append(f"{first} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        blocks.append(block)
    return _floats(blocks, head, [], caption, label, "table", rf"\cmidrule(lr){{1-{len(methods) + 2}}}")


def comment(lines: list[str]) -> str:
    """``lines`` as a LaTeX comment block (``%`` before each line, line breaks inside kept as lines)."""
    return "\n".join("% " + part if part else "%" for line in lines for part in str(line).splitlines() or [""])


def packages_comment() -> str:
    return comment(["Packages this file needs (nothing from texlive-latex-extra: no multirow, no arydshln):"]
                   + [f"  {name}: {where}" for name, where in PACKAGES.items()]
                   + ["To use a table in a paper: \\usepackage[dvipsnames,table]{xcolor} and \\usepackage{booktabs}",
                      "and \\usepackage{graphicx} in its preamble, with the \\colorlet/\\newcommand/\\newsavebox/",
                      "\\newenvironment lines below, then copy the table."])


def document(*bodies: str, header: list[str] | None = None) -> str:
    """A standalone document holding the given tables (compiles with pdflatex); ``header`` lines go in a
    comment block at the top (the report's provenance)."""
    top = packages_comment() + "\n"
    if header:
        top += "%\n" + comment(header) + "\n"
    return top + PREAMBLE + "\n\n".join(bodies) + "\n\\end{document}\n"
