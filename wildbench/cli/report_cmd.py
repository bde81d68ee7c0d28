"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.report_cmd`."""

import sys

import wildbench.app.cli.report_cmd

sys.modules[__name__] = wildbench.app.cli.report_cmd
