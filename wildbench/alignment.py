"""Kept for old imports: the code lives in :mod:`wildbench.core.alignment`."""

import sys

import wildbench.core.alignment

sys.modules[__name__] = wildbench.core.alignment
