"""``wildbench run METHOD SEQUENCE --out RUN_DIR``: one reconstructor on one sequence."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from wildbench.app import registry
from wildbench.app.execute import execute
from wildbench.app.runner.worker import become_subreaper, descendants, kill_descendants
from wildbench.core.config import config_values, describe_keys, parse_set_options
from wildbench.core.errors import InputError
from wildbench.core.fsutil import check_writable
from wildbench.core.logs import brief
from wildbench.core.progress import PrintProgress
from wildbench.core.run import RunFolder
from wildbench.core.sequence import Sequence
from wildbench.data.datasets import resolve_sequence


@click.command("run")
@click.argument("method")
@click.argument("sequence", required=False)
@click.option("--out", "out", type=click.Path(path_type=Path), help="run folder to write (required)")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="config override (repeatable)")
@click.option("--seed", default=0, show_default=True, help="random seed")
@click.option("--keep-work", is_flag=True, help="keep the scratch folder (databases, features)")
@click.option("--overwrite", is_flag=True, help="replace an existing run folder of another method")
@click.option("--describe", is_flag=True, help="list METHOD's config keys (nested sections dotted), their defaults "
              "and help, with the --set values applied, and exit")
def run_command(method: str, sequence: str | None, out: Path | None, overrides: tuple[str, ...], seed: int,
                keep_work: bool, overwrite: bool, describe: bool) -> None:
    """Run METHOD on SEQUENCE (a sequence folder or dataset name) and write a run folder.

    An existing run folder of the same method is replaced; one of another
    method only with --overwrite.  Exit code 0 when the run succeeded, 1 when
    the method failed or timed out (the run folder says why), 2 for bad input.
    """
    if describe:
        click.echo(describe_config(registry.build(method, parse_set_options(overrides)).config))
        return
    if sequence is None or out is None:
        raise click.UsageError("SEQUENCE and --out are required (or --describe)")
    if seed < 0:
        raise InputError(None, f"--seed {seed}: expected a non-negative integer")
    reconstructor = registry.build(method, parse_set_options(overrides))
    seq = Sequence.load(resolve_sequence(sequence), check="decode")
    check_out(out, reconstructor.name, overwrite)
    become_subreaper()  # programs the method starts that daemonise stay reachable ...
    before = descendants()
    try:
        result = execute(reconstructor, seq, out, seed=seed, progress=PrintProgress(prefix=f"[{method}] "),
                         keep_work=keep_work)
    except OSError as exc:  # the method's own errors are in the run folder: this is the folder itself
        raise InputError(out, f"--out cannot be written ({exc.strerror or exc}: {exc.filename})") from None
    finally:
        left = kill_descendants(keep=before)  # ... and end with the run
        if left:
            click.echo(f"ended {len(left)} process(es) the run left behind", err=True)
    registered = result.n_registered
    click.echo(f"{method} on {seq.name}: {result.status}, {len(result.models)} model(s), "
               f"{registered}/{len(seq)} registered, {result.wall_s:.1f} s -> {out}")
    if result.status != "ok":
        click.echo(f"reason: {brief(result.error) or 'unknown'} (the whole reason: {out / 'result.json'})", err=True)
        sys.exit(1)


def describe_config(config: object) -> str:
    """One line per key, ``key = value`` (and its default when it differs), then its help, indented."""
    import textwrap

    values = config_values(config)
    lines = []
    for key, default, text in describe_keys(type(config)):
        lines.append(f"{key} = {values[key]!r}" + (f"  (default {default!r})" if values[key] != default else ""))
        lines += textwrap.wrap(text, 100, initial_indent="    ", subsequent_indent="    ")
    return "\n".join(lines)


def check_out(out: Path, method: str, overwrite: bool) -> None:
    """Raise :class:`InputError` unless ``out`` can be written as ``method``'s run folder."""
    check_writable(out, replace=True)
    if not out.is_dir():
        return
    if not (out / "result.json").is_file():
        if any(out.iterdir()):
            raise InputError(out, "exists and is not a run folder; refusing to replace it")
        return
    try:
        previous = RunFolder(out).result.method
    except InputError:
        previous = None
    if previous != method and not overwrite:
        raise InputError(out / "result.json", f"method: the folder holds a run of {previous or 'an unknown method'!r}, "
                         f"not {method!r}; refusing to replace it (--overwrite to replace it, or choose another --out)")


def register(main: click.Group) -> None:
    main.add_command(run_command)
