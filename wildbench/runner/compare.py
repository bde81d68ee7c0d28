"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.compare`."""

import sys

import wildbench.app.runner.compare

sys.modules[__name__] = wildbench.app.runner.compare
