"""The ``wildbench`` command line: thin entry points over the library.

Each command group lives in its own module with a ``register(main)``
function; add new modules to ``COMMAND_MODULES``.  Input errors
(:class:`wildbench.errors.WildbenchError`) print one ``error:`` line and
exit with code 2.
"""

from __future__ import annotations

import importlib
import sys

import click

from wildbench import __version__
from wildbench.errors import WildbenchError

COMMAND_MODULES = ("wildbench.cli.datasets_cmd", "wildbench.cli.run_cmd", "wildbench.cli.report_cmd",
                   "wildbench.cli.compare_cmd", "wildbench.cli.metrics_cmd", "wildbench.cli.export_cmd")


class _Group(click.Group):
    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except WildbenchError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="wildbench")
def main() -> None:
    """Benchmark reconstructors on long, casual, in-the-wild videos."""


for _name in COMMAND_MODULES:
    importlib.import_module(_name).register(main)
