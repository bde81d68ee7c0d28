"""Kept for old imports: the code lives in :mod:`wildbench.app.cli`."""

import wildbench.app.cli as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
