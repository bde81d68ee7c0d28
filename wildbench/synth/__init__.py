"""Kept for old imports: the code lives in :mod:`wildbench.data.synth`."""

import wildbench.data.synth as _moved


def __getattr__(name: str):
    return getattr(_moved, name)
