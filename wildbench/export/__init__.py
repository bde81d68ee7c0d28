"""Kept for old imports: the code lives in :mod:`wildbench.data.export`."""

import wildbench.data.export as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
