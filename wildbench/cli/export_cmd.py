"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.export_cmd`."""

import sys

import wildbench.app.cli.export_cmd

sys.modules[__name__] = wildbench.app.cli.export_cmd
