"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.sources`."""

import sys

import wildbench.data.synth.sources

sys.modules[__name__] = wildbench.data.synth.sources
