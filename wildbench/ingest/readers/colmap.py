"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.colmap`."""

import sys

import wildbench.data.ingest.readers.colmap

sys.modules[__name__] = wildbench.data.ingest.readers.colmap
