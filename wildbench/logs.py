"""Kept for old imports: the code lives in :mod:`wildbench.core.logs`."""

import sys

import wildbench.core.logs

sys.modules[__name__] = wildbench.core.logs
