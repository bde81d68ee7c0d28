"""Kept for old imports: the code lives in :mod:`wildbench.core.geometry`."""

import sys

import wildbench.core.geometry

sys.modules[__name__] = wildbench.core.geometry
