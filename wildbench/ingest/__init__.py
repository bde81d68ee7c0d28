"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest`."""

import wildbench.data.ingest as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
