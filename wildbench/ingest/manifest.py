"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.manifest`."""

import sys

import wildbench.data.ingest.manifest

sys.modules[__name__] = wildbench.data.ingest.manifest
