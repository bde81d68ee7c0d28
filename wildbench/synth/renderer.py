"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.renderer`."""

import sys

import wildbench.data.synth.renderer

sys.modules[__name__] = wildbench.data.synth.renderer
