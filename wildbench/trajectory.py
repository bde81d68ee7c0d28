"""Kept for old imports: the code lives in :mod:`wildbench.core.trajectory`."""

import sys

import wildbench.core.trajectory

sys.modules[__name__] = wildbench.core.trajectory
