"""LaTeX tables in the style of the paper (booktabs, ``multirow``, ``\\fs``/``\\nd``/``\\rd`` cells).

Colouring rule (the paper's Table II): per sequence and metric, the best
distinct value is ``\\fs`` (bold, dark green), the second ``\\nd``, the third
``\\rd``; ties share a colour.  Registered images: higher is better; models,
breaks and time: lower is better.  A "Time Average" row closes the table.
"""

from __future__ import annotations

import numpy as np

from reports.columns import MetricSpec
from reports.tables import Cell, SequenceTable

PREAMBLE = r"""\documentclass{article}
\usepackage[dvipsnames,table]{xcolor}
\usepackage{booktabs}
\usepackage{multirow}
\usepackage{arydshln}
\usepackage[margin=1.5cm,landscape]{geometry}
\colorlet{colorFst}{Green!40}
\colorlet{colorSnd}{SpringGreen!50}
\colorlet{colorTrd}{Yellow!40}
\newcommand{\fs}{\cellcolor{colorFst}\bf}
\newcommand{\nd}{\cellcolor{colorSnd}}
\newcommand{\rd}{\cellcolor{colorTrd}}
\begin{document}
"""
RANK_MACRO = {1: r"\fs ", 2: r"\nd ", 3: r"\rd "}
_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
            "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def escape(text: str) -> str:
    """Escape LaTeX special characters."""
    return "".join(_SPECIAL.get(ch, ch) for ch in str(text))


def _cell(cell: Cell | None, spec: MetricSpec) -> str:
    if cell is None:
        return "--"
    if cell.failed or cell.mean is None:
        return r"\textcolor{gray}{failed}" if cell.n_runs else "--"
    value = spec.fmt.format(cell.mean * spec.scale)
    spread = spec.fmt.format((cell.std or 0.0) * spec.scale)
    if cell.n_ok > 1 and float(spread) != 0.0:
        value += r"{\scriptsize$\pm$" + spread + "}"
    if cell.published:
        value = r"\textit{" + value + "}"
    return RANK_MACRO.get(cell.rank or 0, "") + value


def robustness_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str,
                     label: str = "tab:overall_res") -> str:
    """Table II of the paper: sequence, #frames, metric rows per method, and a Time Average row."""
    methods = tables[0].methods if tables else []
    lines = [r"\begin{table*}", r"\centering", rf"\caption{{{escape(caption)}}}",
             r"\begin{tabular}[t]{ll l" + "c" * len(methods) + "}", r"\toprule",
             r"\textbf{Sequence} & \textbf{\#frames} & \textbf{Metrics} & "
             + " & ".join(r"\textit{" + escape(tables[0].header(m)) + "}" for m in methods) + r" \\", r"\midrule"]
    time_means: dict[str, list[float]] = {m: [] for m in methods}
    for k, table in enumerate(tables):
        rows = [spec for spec in specs if spec.column in table.cells]
        for i, spec in enumerate(rows):
            head = (rf"\multirow{{{len(rows)}}}{{*}}{{{escape(table.sequence)}}} & "
                    rf"\multirow{{{len(rows)}}}{{*}}{{{table.n_frames if table.n_frames is not None else '--'}}}"
                    if i == 0 else " & ")
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            lines.append(f"{head} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        for m in methods:
            cell = table.cells.get("wall_s", {}).get(m)
            if cell is not None and not cell.failed and cell.mean is not None:
                time_means[m].append(cell.mean)
        lines.append(r"\hdashline" if k < len(tables) - 1 else r"\midrule")
    time_spec = next((s for s in specs if s.column == "wall_s"), None)
    if time_spec is not None:
        from reports.tables import dense_ranks

        averages = {m: float(np.mean(v)) if v else None for m, v in time_means.items()}
        references = set().union(*(t.references for t in tables)) if tables else set()
        ranks = dense_ranks({m: float(time_spec.fmt.format(a * time_spec.scale)) for m, a in averages.items()
                             if a is not None and m not in references}, "lower")
        cells = [(RANK_MACRO.get(ranks.get(m, 0), "") + time_spec.fmt.format(averages[m] * time_spec.scale))
                 if averages[m] is not None else "--" for m in methods]
        lines.append(r"\textbf{Time Average} (min) & & & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", rf"\label{{{label}}}", r"\end{table*}"]
    return "\n".join(lines)


def psnr_table(tables: list[SequenceTable], specs: tuple[MetricSpec, ...], caption: str,
               label: str = "tab:psnr") -> str:
    """The paper's PSNR table: Avg/min/max rows per sequence, one column per method."""
    tables = [t for t in tables if any(s.column in t.cells for s in specs)]
    methods = tables[0].methods if tables else []
    lines = [r"\begin{table}", r"\centering", rf"\caption{{{escape(caption)}}}",
             r"\begin{tabular}[t]{l" + "c" * (len(methods) + 1) + "}", r"\toprule",
             r"\textbf{Sequence} & & " + " & ".join(r"\textit{" + escape(tables[0].header(m)) + "}" for m in methods)
             + r" \\",
             r"\midrule"]
    for k, table in enumerate(tables):
        rows = [spec for spec in specs if spec.column in table.cells]
        for i, spec in enumerate(rows):
            head = rf"\multirow{{{len(rows)}}}{{*}}{{{escape(table.sequence)}}}" if i == 0 else ""
            cells = [_cell(table.cells[spec.column].get(m), spec) for m in methods]
            lines.append(f"{head} & {escape(spec.label)} & " + " & ".join(cells) + r" \\")
        lines.append(r"\hdashline" if k < len(tables) - 1 else r"\bottomrule")
    lines += [r"\end{tabular}", rf"\label{{{label}}}", r"\end{table}"]
    return "\n".join(lines)


def document(*bodies: str) -> str:
    """A standalone document holding the given tables (compiles with pdflatex)."""
    return PREAMBLE + "\n\n".join(bodies) + "\n\\end{document}\n"
