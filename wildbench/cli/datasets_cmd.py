"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.datasets_cmd`."""

import sys

import wildbench.app.cli.datasets_cmd

sys.modules[__name__] = wildbench.app.cli.datasets_cmd
