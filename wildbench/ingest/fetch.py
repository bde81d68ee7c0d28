"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.fetch`."""

import sys

import wildbench.data.ingest.fetch

sys.modules[__name__] = wildbench.data.ingest.fetch
