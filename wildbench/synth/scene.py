"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.scene`."""

import sys

import wildbench.data.synth.scene

sys.modules[__name__] = wildbench.data.synth.scene
