"""``wildbench run METHOD SEQUENCE --out RUN_DIR``: one reconstructor on one sequence."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from reconstructors.base import parse_set_options
from wildbench import registry
from wildbench.datasets import resolve_sequence
from wildbench.errors import InputError
from wildbench.execute import execute
from wildbench.progress import PrintProgress
from wildbench.sequence import Sequence


@click.command("run")
@click.argument("method")
@click.argument("sequence")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="run folder to write")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="config override (repeatable)")
@click.option("--seed", default=0, show_default=True, help="random seed")
@click.option("--keep-work", is_flag=True, help="keep the scratch folder (databases, features)")
def run_command(method: str, sequence: str, out: Path, overrides: tuple[str, ...], seed: int, keep_work: bool) -> None:
    """Run METHOD on SEQUENCE (a sequence folder or dataset name) and write a run folder.

    Exit code 0 when the run succeeded, 1 when the method failed or timed out
    (the run folder says why), 2 for bad input.
    """
    reconstructor = registry.build(method, parse_set_options(overrides))
    seq = Sequence.load(resolve_sequence(sequence), check="decode")
    if out.exists() and not (out / "result.json").is_file() and any(out.iterdir()):
        raise InputError(out, "exists and is not a run folder; refusing to replace it")
    result = execute(reconstructor, seq, out, seed=seed, progress=PrintProgress(prefix=f"[{method}] "),
                     keep_work=keep_work)
    registered = result.n_registered
    click.echo(f"{method} on {seq.name}: {result.status}, {len(result.models)} model(s), "
               f"{registered}/{len(seq)} registered, {result.wall_s:.1f} s -> {out}")
    if result.status != "ok":
        click.echo(f"reason: {(result.error or '').splitlines()[0] if result.error else 'unknown'}", err=True)
        sys.exit(1)


def register(main: click.Group) -> None:
    main.add_command(run_command)
