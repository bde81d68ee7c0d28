"""Kept for old imports: the code lives in :mod:`wildbench.core.gps`."""

import sys

import wildbench.core.gps

sys.modules[__name__] = wildbench.core.gps
