"""``wildbench datasets ...``: list (and, from other modules, render/ingest) sequences."""

from __future__ import annotations

import click

from wildbench.data.datasets import cache_dir, list_datasets


@click.group("datasets")
def datasets() -> None:
    """Sequences: embedded, synthetic presets, cached and real-video manifest entries."""


@datasets.command("list")
def list_command() -> None:
    """Show every dataset name that 'run' and 'compare' accept."""
    rows = list_datasets()
    width = max((len(name) for _, name, _ in rows), default=4)
    for kind, name, text in rows:
        click.echo(f"{name:<{width}}  [{kind}]  {text}")
    click.echo(f"(cache: {cache_dir()})")


#: Subcommands added by other modules (render, ingest, fetch ...): module names with ``register(datasets)``.
SUBCOMMAND_MODULES: tuple[str, ...] = ("wildbench.app.cli.ingest_cmd", "wildbench.app.cli.render_cmd")


def register(main: click.Group) -> None:
    import importlib

    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(datasets)
    main.add_command(datasets)
