"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.run_cmd`."""

import sys

import wildbench.app.cli.run_cmd

sys.modules[__name__] = wildbench.app.cli.run_cmd
