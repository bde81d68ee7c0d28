"""Kept for old imports: the code lives in :mod:`wildbench.core.fsutil`."""

import sys

import wildbench.core.fsutil

sys.modules[__name__] = wildbench.core.fsutil
