r"""LaTeX tables in the style of the paper (booktabs, ``\fs``/``\nd``/``\rd`` cells).

Colouring rule (the paper's Table II): per sequence and metric, the best
distinct value is ``\fs`` (bold, dark green), the second ``\nd``, the third
``\rd``; ties share a colour.  Registered images: higher is better; models,
breaks and time: lower is better; times tie within their noise
(:func:`reports.tables.noise_ranks`).  References (the oracle) are never
coloured.  A "Time Average" row closes the robustness table; it leaves out
references.

Packages: only ``xcolor`` and ``booktabs`` (TeX Live's latex-recommended
collection; Debian/Ubuntu ``texlive-latex-recommended``) and ``colortbl``
and ``geometry`` (latex-base; ``texlive-latex-base``); no ``multirow`` or
``arydshln``.  :data:`PACKAGES` lists them and :func:`document` writes them
in a comment at the top of the file.
"""

from __future__ import annotations

import numpy as np

from reports.columns import TIME_TOLERANCE, MetricSpec
from reports.tables import Cell, SequenceTable, noise_ranks

#: LaTeX package -> where it comes from (TeX Live collection; Debian/Ubuntu package).
PACKAGES = {
    "xcolor": "latex-recommended (texlive-latex-recommended); options dvipsnames,table",
    "booktabs": "latex-recommended (texlive-latex-recommended)",
    "colortbl": "latex-base (texlive-latex-base); loaded by xcolor's table option",
    "geometry": "latex-base (texlive-latex-base); only for this standalone document",
}
MACROS = r"""\colorlet{colorFst}{Green!40}
\colorlet{colorSnd}{SpringGreen!50}
\colorlet{colorTrd}{Yellow!40}
\newcommand{\fs}{\cellcolor{colorFst}\bfseries}
\newcommand{\nd}{\cellcolor{colorSnd}}
\newcommand{\rd}{\cellcolor{colorTrd}}"""
PREAMBLE = r"""\documentclass{article}
\usepackage[dvipsnames,table]{xcolor}
\usepackage{booktabs}
\usepackage[margin=1.5cm,landscape]{geometry}
""" + MACROS + "\n\\begin{document}\n"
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


def _header(tables: list[SequenceTable], methods: list[str]) -> str:
    """Method headings in plain type (italics mark published values only)."""
    return " & ".join(escape(tables[0].header(m)) for m in methods)


def metric_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str, label: str,
                 time_average: bool = False) -> str:
    """Sequence, #frames, metric rows per method (the paper's Table II layout); ``time_average`` closes
    it with the mean time of each method over the sequences it succeeded on (references left out)."""
    tables = [t for t in tables if any(s.column in t.cells for s in specs)]
    methods = tables[0].methods if tables else []
    n_cols = 3 + len(methods)
    lines = [r"\begin{table*}", r"\centering", rf"\caption{{{escape(caption)}}}",
             r"\begin{tabular}[t]{lll" + "c" * len(methods) + "}", r"\toprule",
             r"\textbf{Sequence} & \textbf{\#frames} & \textbf{Metrics} & " + _header(tables, methods) + r" \\",
             r"\midrule"]
    time_means: dict[str, list[float]] = {m: [] for m in methods}
    for k, table in enumerate(tables):
        rows = [spec for spec in specs if spec.column in table.cells]
        for i, spec in enumerate(rows):
            frames = table.n_frames if table.n_frames is not None else "--"
            head = f"{escape(table.sequence)} & {frames}" if i == 0 else " & "
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            lines.append(f"{head} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        for m in methods:
            cell = table.cells.get("wall_s", {}).get(m)
            if cell is not None and not cell.failed and cell.mean is not None:
                time_means[m].append(cell.mean)
        if k < len(tables) - 1:
            lines.append(rf"\cmidrule(lr){{1-{n_cols}}}")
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
    lines += [r"\bottomrule", r"\end{tabular}", rf"\label{{{label}}}", r"\end{table*}"]
    return "\n".join(lines)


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
    lines = [r"\begin{table}", r"\centering", rf"\caption{{{escape(caption)}}}",
             r"\begin{tabular}[t]{l" + "c" * (len(methods) + 1) + "}", r"\toprule",
             r"\textbf{Sequence} & & " + _header(tables, methods) + r" \\", r"\midrule"]
    for k, table in enumerate(tables):
        rows = [spec for spec in specs if spec.column in table.cells]
        for i, spec in enumerate(rows):
            head = escape(table.sequence) if i == 0 else ""
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            lines.append(f"{head} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        if k < len(tables) - 1:
            lines.append(rf"\cmidrule(lr){{1-{len(methods) + 2}}}")
    lines += [r"\bottomrule", r"\end{tabular}", rf"\label{{{label}}}", r"\end{table}"]
    return "\n".join(lines)


def comment(lines: list[str]) -> str:
    """``lines`` as a LaTeX comment block (``%`` before each line, line breaks inside kept as lines)."""
    return "\n".join("% " + part if part else "%" for line in lines for part in str(line).splitlines() or [""])


def packages_comment() -> str:
    return comment(["Packages this file needs (nothing from texlive-latex-extra: no multirow, no arydshln):"]
                   + [f"  {name}: {where}" for name, where in PACKAGES.items()]
                   + ["To use a table in a paper: \\usepackage[dvipsnames,table]{xcolor} and \\usepackage{booktabs}",
                      "in its preamble, with the \\colorlet/\\newcommand lines below, then copy the table."])


def document(*bodies: str, header: list[str] | None = None) -> str:
    """A standalone document holding the given tables (compiles with pdflatex); ``header`` lines go in a
    comment block at the top (the report's provenance)."""
    top = packages_comment() + "\n"
    if header:
        top += "%\n" + comment(header) + "\n"
    return top + PREAMBLE + "\n\n".join(bodies) + "\n\\end{document}\n"
