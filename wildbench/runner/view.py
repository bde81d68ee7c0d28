"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.view`."""

import sys

import wildbench.app.runner.view

sys.modules[__name__] = wildbench.app.runner.view
