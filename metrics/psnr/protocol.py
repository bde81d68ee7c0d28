"""Kept for old imports: the code lives in :mod:`wildbench.core.psnr_protocol`."""

import sys

import wildbench.core.psnr_protocol

sys.modules[__name__] = wildbench.core.psnr_protocol
