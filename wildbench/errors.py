"""Kept for old imports: the code lives in :mod:`wildbench.core.errors`."""

import sys

import wildbench.core.errors

sys.modules[__name__] = wildbench.core.errors
