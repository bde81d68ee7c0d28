"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.paths`."""

import sys

import wildbench.data.synth.paths

sys.modules[__name__] = wildbench.data.synth.paths
