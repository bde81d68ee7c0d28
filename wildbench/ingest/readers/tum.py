"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.tum`."""

import sys

import wildbench.data.ingest.readers.tum

sys.modules[__name__] = wildbench.data.ingest.readers.tum
