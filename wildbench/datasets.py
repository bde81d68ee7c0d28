"""Kept for old imports: the code lives in :mod:`wildbench.data.datasets`."""

import sys

import wildbench.data.datasets

sys.modules[__name__] = wildbench.data.datasets
