"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.euroc`."""

import sys

import wildbench.data.ingest.readers.euroc

sys.modules[__name__] = wildbench.data.ingest.readers.euroc
