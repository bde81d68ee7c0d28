"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.tartanair`."""

import sys

import wildbench.data.ingest.readers.tartanair

sys.modules[__name__] = wildbench.data.ingest.readers.tartanair
