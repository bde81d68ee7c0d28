"""Kept for old imports: the code lives in :mod:`wildbench.core.config`."""

import sys

import wildbench.core.config

sys.modules[__name__] = wildbench.core.config
