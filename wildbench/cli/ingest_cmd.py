"""Kept for old imports: the code lives in :mod:`wildbench.app.cli.ingest_cmd`."""

import sys

import wildbench.app.cli.ingest_cmd

sys.modules[__name__] = wildbench.app.cli.ingest_cmd
