"""Kept for old imports: the code lives in :mod:`wildbench.core.progress`."""

import sys

import wildbench.core.progress

sys.modules[__name__] = wildbench.core.progress
