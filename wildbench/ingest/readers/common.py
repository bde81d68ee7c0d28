"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.common`."""

import sys

import wildbench.data.ingest.readers.common

sys.modules[__name__] = wildbench.data.ingest.readers.common
