"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.models_cmd`."""

import sys

import wildbench.app.cli.models_cmd

sys.modules[__name__] = wildbench.app.cli.models_cmd
