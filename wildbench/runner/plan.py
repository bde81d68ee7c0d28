"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.plan`."""

import sys

import wildbench.app.runner.plan

sys.modules[__name__] = wildbench.app.runner.plan
