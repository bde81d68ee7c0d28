"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.nerfstudio`."""

import sys

import wildbench.data.ingest.readers.nerfstudio

sys.modules[__name__] = wildbench.data.ingest.readers.nerfstudio
