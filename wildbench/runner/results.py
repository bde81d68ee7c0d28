"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.results`."""

import sys

import wildbench.app.runner.results

sys.modules[__name__] = wildbench.app.runner.results
