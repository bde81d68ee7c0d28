"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers`."""

import wildbench.data.ingest.readers as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
