"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.generate`."""

import sys

import wildbench.data.synth.generate

sys.modules[__name__] = wildbench.data.synth.generate
