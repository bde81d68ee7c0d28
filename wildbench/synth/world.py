"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.world`."""

import sys

import wildbench.data.synth.world

sys.modules[__name__] = wildbench.data.synth.world
