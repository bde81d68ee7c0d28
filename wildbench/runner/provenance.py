"""Kept for old imports: the code lives in :mod:`wildbench.app.runner.provenance`."""

import sys

import wildbench.app.runner.provenance

sys.modules[__name__] = wildbench.app.runner.provenance
