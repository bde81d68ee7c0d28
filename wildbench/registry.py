"""Kept for old imports: the code lives in :mod:`wildbench.app.registry`."""

import sys

import wildbench.app.registry

sys.modules[__name__] = wildbench.app.registry
