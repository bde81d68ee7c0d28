"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.render_cmd`."""

import sys

import wildbench.app.cli.render_cmd

sys.modules[__name__] = wildbench.app.cli.render_cmd
