"""The benchmark runner behind ``wildbench compare``: producing results, kept apart from comparing them.

A compare folder (``FORMAT`` ``wildbench-compare/1``)::

    compare.json                  the suite as run, versions, git commit, every run's key and folder
    results.parquet, results.csv  one row per finished run (see :mod:`wildbench.runner.results`)
    aggregate.parquet, .csv       per (sequence, method label): mean/std/min/max over seeds
    runs/<sequence>/<label>/seed-<k>/   run folders (``wildbench-run/1``; ``details.compare`` holds the key)
    logs/<sequence>/<label>/seed-<k>.log   output of the run's worker process
    .rows/<key>.json              cached table rows
    .state/<key>/                 task.json and progress.json of runs in progress
    .lock                         held by the compare running on the folder

Modules: :mod:`~wildbench.runner.suite` (TOML suites), :mod:`~wildbench.runner.plan`
(validation, run keys), :mod:`~wildbench.runner.isolate` and
:mod:`~wildbench.runner.worker` (one run in its own process under limits),
:mod:`~wildbench.runner.compare` (pool or Dask, resume, Ctrl-C),
:mod:`~wildbench.runner.results` (tables) and :mod:`~wildbench.runner.view`
(live progress).

Import the submodules themselves (``from wildbench.runner.compare import run_compare``): this package
stays light, because every worker process imports it.
"""
