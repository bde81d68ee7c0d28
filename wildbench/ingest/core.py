"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.core`."""

import sys

import wildbench.data.ingest.core

sys.modules[__name__] = wildbench.data.ingest.core
