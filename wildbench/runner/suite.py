"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.suite`."""

import sys

import wildbench.app.runner.suite

sys.modules[__name__] = wildbench.app.runner.suite
