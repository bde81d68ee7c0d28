"""Kept for old imports: the code lives in :mod:`wildbench.data.export.nerfstudio`."""

import sys

import wildbench.data.export.nerfstudio

sys.modules[__name__] = wildbench.data.export.nerfstudio
