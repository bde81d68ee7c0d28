"""Kept for old imports: the code lives in :mod:`wildbench.app.execute`."""

import sys

import wildbench.app.execute

sys.modules[__name__] = wildbench.app.execute
