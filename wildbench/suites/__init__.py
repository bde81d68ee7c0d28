"""Kept for old imports: the code lives in :mod:`wildbench.data.suites`."""

import sys

import wildbench.data.suites

sys.modules[__name__] = wildbench.data.suites
