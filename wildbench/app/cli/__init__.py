"""The ``wildbench`` command line: thin entry points over the library.

Each command group lives in its own module with a ``register(main)``
function; :data:`COMMANDS` names the module of every top-level command, which
is imported only when that command runs (or ``--help`` lists it), so that a
quick command such as ``wildbench ate`` does not load the reconstructors.
Input errors (:class:`wildbench.core.errors.WildbenchError`) print one ``error:``
line and exit with code 2.
"""

from __future__ import annotations

import importlib
import sys

import click

import wildbench
from wildbench.core.errors import WildbenchError

#: top-level command -> the module whose ``register(main)`` adds it
COMMANDS = {
    "datasets": "wildbench.app.cli.datasets_cmd",
    "run": "wildbench.app.cli.run_cmd",
    "report": "wildbench.app.cli.report_cmd",
    "regress": "wildbench.app.cli.report_cmd",
    "compare": "wildbench.app.cli.compare_cmd",
    "metrics": "wildbench.app.cli.metrics_cmd",
    "ate": "wildbench.app.cli.metrics_cmd",
    "rpe": "wildbench.app.cli.metrics_cmd",
    "export": "wildbench.app.cli.export_cmd",
    "models": "wildbench.app.cli.models_cmd",
}


class _Group(click.Group):
    """Loads a command's module on first use; turns input errors into one line and exit code 2."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.commands and name in COMMANDS:
            importlib.import_module(COMMANDS[name]).register(self)
        return self.commands.get(name)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except WildbenchError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


def _print_version(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if value and not ctx.resilient_parsing:
        click.echo(f"wildbench, version {wildbench.__version__}")
        ctx.exit()


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version and exit.")
def main() -> None:
    """Benchmark reconstructors on long, casual, in-the-wild videos."""
