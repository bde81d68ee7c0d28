"""The paper's baselines through pycolmap: ``colmap`` (incremental) and ``glomap`` (global).

Shared extraction and matching live in :mod:`reconstructors.colmap.common` (which pairs: :mod:`.pairs`; the
captured log: :mod:`.log`); the mappers in :mod:`reconstructors.colmap.incremental` and
:mod:`reconstructors.colmap.glomap`.
"""
