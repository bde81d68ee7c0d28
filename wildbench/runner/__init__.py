"""Kept for old imports: the code lives in :mod:`wildbench.app.runner`."""

import wildbench.app.runner as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
