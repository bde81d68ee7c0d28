"""Kept for old imports: the code lives in :mod:`wildbench.core.sequence`."""

import sys

import wildbench.core.sequence

sys.modules[__name__] = wildbench.core.sequence
