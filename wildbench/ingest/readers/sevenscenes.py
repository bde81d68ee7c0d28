"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.sevenscenes`."""

import sys

import wildbench.data.ingest.readers.sevenscenes

sys.modules[__name__] = wildbench.data.ingest.readers.sevenscenes
