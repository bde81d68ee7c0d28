"""The bottom layer: the sequence, run, trajectory and COLMAP-model formats, geometry and alignment, config
parsing, errors, progress and timing.  It imports nothing of the project outside ``wildbench.core``."""
