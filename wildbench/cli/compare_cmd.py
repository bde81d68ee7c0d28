"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.compare_cmd`."""

import sys

import wildbench.app.cli.compare_cmd

sys.modules[__name__] = wildbench.app.cli.compare_cmd
