"""Kept for old imports: the code lives in :mod:`wildbench.core.colmap_model`."""

import sys

import wildbench.core.colmap_model

sys.modules[__name__] = wildbench.core.colmap_model
