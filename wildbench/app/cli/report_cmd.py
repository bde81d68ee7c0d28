"""``wildbench report DIR`` and ``wildbench regress DIR --baseline FILE``."""

from __future__ import annotations

import sys
from pathlib import Path

import click


def write_compare_report(compare_dir: Path, formats: tuple[str, ...], out: Path | None, plots: bool,
                         progress) -> list[Path]:
    """:func:`reports.build.write_report` beside the datasets manifest's published numbers, the runs' sequences
    found by the dataset registry (dataset names too)."""
    from reports.build import write_report
    from wildbench.data.datasets import resolve_sequence
    from wildbench.data.ingest.manifest import published_of

    return write_report(compare_dir, formats, out, plots=plots, progress=progress, published=published_of,
                        resolve=resolve_sequence)


@click.command("report")
@click.argument("compare_dir", type=click.Path(path_type=Path))
@click.option("--format", "formats", default="md,html,latex", show_default=True,
              help="comma-separated: md, html, latex")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="output folder (default DIR/report), or a file when one format is asked for")
@click.option("--no-plots", is_flag=True, help="skip the matplotlib plots")
def report_command(compare_dir: Path, formats: str, out: Path | None, no_plots: bool) -> None:
    """Write tables, plots and LaTeX for a compare folder."""
    from wildbench.core.progress import PrintProgress

    written = write_compare_report(compare_dir, tuple(f.strip() for f in formats.split(",") if f.strip()), out,
                                   plots=not no_plots, progress=PrintProgress(interval=0.0, prefix="report: "))
    for path in written:
        click.echo(f"wrote {path}")


@click.command("regress")
@click.argument("compare_dir", type=click.Path(path_type=Path))
@click.option("--baseline", type=click.Path(path_type=Path), required=True, help="baseline JSON file")
@click.option("--tolerance", "tolerances", multiple=True, metavar="METRIC=VALUE",
              help="tolerance override, e.g. n_breaks=1 or ate_rmse=0.2 (relative); repeatable")
@click.option("--update", is_flag=True, help="write (or rewrite) the baseline from DIR instead of checking")
@click.option("--merge", is_flag=True, help=(
    "with --update: keep each value the worse of the existing baseline's and DIR's (one baseline for machines "
    "whose floating point differs)"))
@click.option("--all", "show_all", is_flag=True, help="also list unchanged metrics")
def regress_command(compare_dir: Path, baseline: Path, tolerances: tuple[str, ...], update: bool,
                    merge: bool, show_all: bool) -> None:
    """Fail (exit 1) when a method got worse than the stored baseline beyond tolerance."""
    from wildbench.core.config import parse_set_options
    from reports.load import load_compare
    from reports.regress import compare_to_baseline, format_findings, gate_metrics, read_baseline, write_baseline
    from wildbench.core.errors import ConfigError

    if merge and not update:
        raise ConfigError("--merge goes with --update")
    results = load_compare(compare_dir)
    if update:
        how = "merged into" if merge and baseline.exists() else "wrote"
        write_baseline(baseline, results.runs, merge=merge)
        click.echo(f"{how} baseline {baseline} ({results.runs.groupby(['sequence', 'method']).ngroups} entries)")
        return
    try:
        overrides = {k: float(v) for k, v in parse_set_options(list(tolerances)).items()}
    except ValueError as exc:
        raise ConfigError(f"--tolerance: {exc}") from None
    findings = compare_to_baseline(results.runs, read_baseline(baseline), gate_metrics(overrides))
    click.echo(format_findings(findings, only_changes=not show_all) or "no differences")
    worse = [f for f in findings if f.verdict == "worse"]
    verdict = f"regression gate: {len(worse)} worse, " + ", ".join(
        f"{sum(f.verdict == v for f in findings)} {v}" for v in ("better", "equivalent", "inconclusive"))
    click.echo(verdict)
    if worse:
        sys.exit(1)


def register(main: click.Group) -> None:
    main.add_command(report_command)
    main.add_command(regress_command)
