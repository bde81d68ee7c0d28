"""Kept for old imports: the code lives in :mod:`wildbench.data.ingest.readers.kitti`."""

import sys

import wildbench.data.ingest.readers.kitti

sys.modules[__name__] = wildbench.data.ingest.readers.kitti
