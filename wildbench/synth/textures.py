"""Kept for old imports: the code lives in :mod:`wildbench.data.synth.textures`."""

import sys

import wildbench.data.synth.textures

sys.modules[__name__] = wildbench.data.synth.textures
