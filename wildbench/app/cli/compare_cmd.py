"""``wildbench compare``: many sequences x many methods x seeds, isolated, resumable, in parallel or on Dask."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import click

from wildbench.app.runner.suite import MAX_SEEDS

#: Options that take several values after one flag (``--sequences a b c``).
MULTI_VALUE = ("--sequences", "--methods")
DEFAULT_OUT = Path("runs/compare")


class _MultiValueCommand(click.Command):
    """Turns ``--sequences a b --methods x y`` into repeated options before click parses them."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        out: list[str] = []
        current: str | None = None
        got = False
        for arg in args:
            if arg in MULTI_VALUE or (current is not None and arg.startswith("-")) or arg == "--":
                if current is not None and not got:
                    raise click.UsageError(f"{current} needs at least one value", ctx=ctx)
                current, got = (arg, False) if arg in MULTI_VALUE else (None, False)
                if current is None:
                    out.append(arg)
                continue
            if current is not None:
                out += [current, arg]
                got = True
            else:
                out.append(arg)
        if current is not None and not got:
            raise click.UsageError(f"{current} needs at least one value", ctx=ctx)
        return super().parse_args(ctx, out)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@click.command("compare", cls=_MultiValueCommand)
@click.option("--sequences", multiple=True, metavar="SEQ...", help="sequence folders or dataset names")
@click.option("--methods", multiple=True, metavar="METHOD...",
              help="reconstructor names (default configs), or method labels of --suite (without it, of the "
                   "embedded default suite, e.g. wildslam+simulated-depth)")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help=f"compare folder (default {DEFAULT_OUT})")
@click.option("--suite", type=click.Path(path_type=Path), default=None, help="suite TOML file")
@click.option("--seeds", type=click.IntRange(min=1, max=MAX_SEEDS), default=None,
              help="K seeds 0..K-1 per sequence and method")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="runs at a time (the local pool, or the workers of --cluster local)")
@click.option("--cluster", default=None, metavar="ADDRESS|local",
              help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster of --jobs workers")
@click.option("--timeout", type=float, default=None, help="wall-time limit of one run, seconds")
@click.option("--psnr", is_flag=True, default=None,
              help="also compute the CPU radiance-field PSNR proxy of every run (metrics.psnr)")
@click.option("--memory-limit", type=float, default=None, help="memory limit of one run, GB (GiB)")
@click.option("--overwrite", is_flag=True, help="redo every run, also those finished before")
@click.option("--retry", "retry", multiple=True, metavar="failed|timeout|oom|killed|all",
              help="run again the finished runs with these statuses (repeatable or a comma list; default none), "
                   "e.g. after raising --timeout or --memory-limit")
@click.option("--no-report", is_flag=True, help="print the table only, write no report")
def compare_command(sequences: tuple[str, ...], methods: tuple[str, ...], out: Path | None, suite: Path | None,
                    seeds: int | None, jobs: int, cluster: str | None, timeout: float | None,
                    memory_limit: float | None, overwrite: bool, retry: tuple[str, ...], no_report: bool,
                    psnr: bool | None) -> None:
    """Run every method on every sequence (K seeds each), then write the results table.

    Without --suite, --sequences and --methods, runs the embedded default
    suite. Runs finished before (same sequence, method, config, seed and
    code version) are skipped, except those whose status is named by --retry
    (failed, timeout, oom, killed or all). Writes DIR/results.{parquet,csv} (a row per
    run), DIR/aggregate.{parquet,csv} (mean/std/min/max over seeds) and the
    run folders DIR/runs/SEQUENCE/METHOD/seed-K. The tables keep the rows of
    the finished runs earlier compares left in DIR (other methods, sequences
    or seeds).

    Exit code 0 when every run has a run folder (whatever its status), 1
    when the harness could not run some, 2 for bad input (nothing runs),
    130 when interrupted.
    """
    from wildbench.app.runner import suite as suites
    from wildbench.app.runner.compare import parse_retry, run_compare
    from wildbench.app.runner.plan import make_plan

    statuses = parse_retry(retry)
    base = suites.load_suite(suite) if suite else suites.default_suite()
    if sequences:
        base.sequences, base.base_dir = list(sequences), None
    if methods:
        base.methods = suites.methods_from_names(methods, base)
    if suite is None and not sequences and not methods:
        click.echo(f"compare: the embedded default suite ({', '.join(base.sequences)} x "
                   f"{', '.join(m.label for m in base.methods)})", err=True)
    plan = make_plan(base, out or DEFAULT_OUT, timeout=timeout, memory_limit=memory_limit,
                     seeds=list(range(seeds)) if seeds else None, psnr=psnr or None)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        summary = run_compare(plan, jobs=jobs, cluster=cluster, overwrite=overwrite, retry=statuses)
    finally:
        signal.signal(signal.SIGTERM, previous)
    runs = summary.runs
    if runs is not None and not runs.empty:
        click.echo(_table_text(runs))
    for path in summary.written:
        click.echo(f"wrote {path}", err=True)
    if summary.interrupted:
        names = {t.key: t.name for t in plan.tasks}
        finished = summary.ran
        click.echo(f"interrupted: {len(finished)} run(s) finished in this compare"
                   + (f" ({'; '.join(names[k] for k in finished)})" if finished else "")
                   + f", {len(summary.skipped)} before, {len(summary.unfinished)} not finished "
                   "(rerun the same command to resume)", err=True)
        sys.exit(130)
    if not no_report:
        _report(plan.out_dir)
    if summary.errors:
        for key, text in summary.errors.items():
            click.echo(f"error: {key}: {text}", err=True)
        sys.exit(1)


def _table_text(runs) -> str:
    wanted = ["sequence", "method", "seed", "status", "n_registered", "n_models", "n_breaks", "ate_rmse", "wall_s",
              "error"]
    view = runs[[c for c in wanted if c in runs.columns]].copy()
    if "error" in view:
        view["error"] = view["error"].map(lambda e: "" if e is None or e != e else str(e)[:60])
    return view.to_string(index=False, float_format=lambda v: f"{v:.3g}")


def _report(out_dir: Path) -> None:
    """The report of the compare (``wildbench report DIR``)."""
    from wildbench.app.cli.report_cmd import write_compare_report
    from wildbench.core.progress import PrintProgress

    try:
        for path in write_compare_report(out_dir, ("md", "html", "latex"), None, plots=True,
                                         progress=PrintProgress(interval=0.0, prefix="report: ")):
            click.echo(f"wrote {path}", err=True)
    except Exception as exc:  # noqa: BLE001 - the results are written; a report problem must not hide them
        click.echo(f"warning: report not written ({type(exc).__name__}: {exc}); "
                   f"run 'wildbench report {out_dir}'", err=True)


def register(main: click.Group) -> None:
    main.add_command(compare_command)
