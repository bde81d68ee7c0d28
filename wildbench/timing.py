"""Kept for old imports: the code lives in :mod:`wildbench.core.timing`."""

import sys

import wildbench.core.timing

sys.modules[__name__] = wildbench.core.timing
