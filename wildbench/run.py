"""Kept for old imports: the code lives in :mod:`wildbench.core.run`."""

import sys

import wildbench.core.run

sys.modules[__name__] = wildbench.core.run
