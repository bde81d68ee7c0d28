"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.gps`."""

import sys

import wildbench.data.ingest.gps

sys.modules[__name__] = wildbench.data.ingest.gps
