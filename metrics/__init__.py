"""Metrics: pure numpy/scipy functions that turn run folders into numbers.

Modules (import them directly; this package imports nothing heavy):

* :mod:`metrics.align` — Umeyama SE(3)/Sim(3) alignment, as evo's ``-a`` / ``-as``.
* :mod:`metrics.robustness` — the paper's measures: registered images, models, breaks, rotation jumps.
* :mod:`metrics.accuracy` — ATE, RPE, scale drift, focal error, completeness, penalised ATE, pose AUC.
* :mod:`metrics.unregistered` — a reason kind per frame outside the largest model, counted per kind.
* :mod:`metrics.io` — readers/writers (TUM, KITTI, EuRoC, COLMAP) and timestamp association.
* :mod:`metrics.evaluate` — :func:`~metrics.evaluate.evaluate_run` and the flat column names; the records it
  fills (:class:`~metrics.records.RunMetrics`) and its settings in :mod:`metrics.records`.
"""
