"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.isolate`."""

import sys

import wildbench.app.runner.isolate

sys.modules[__name__] = wildbench.app.runner.isolate
