"""Kept for old imports: the code lives in :mod:`wildbench.core.labels`."""

import sys

import wildbench.core.labels

sys.modules[__name__] = wildbench.core.labels
