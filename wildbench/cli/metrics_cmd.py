"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.metrics_cmd`."""

import sys

import wildbench.app.cli.metrics_cmd

sys.modules[__name__] = wildbench.app.cli.metrics_cmd
