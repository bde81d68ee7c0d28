"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.gps`."""

import sys

import wildbench.data.synth.gps

sys.modules[__name__] = wildbench.data.synth.gps
