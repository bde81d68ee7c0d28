"""Kept for old imports: the code lives in :mod:`wildbench.data.tiny`."""

import sys

import wildbench.data.tiny

sys.modules[__name__] = wildbench.data.tiny
