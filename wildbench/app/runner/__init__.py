"""The benchmark runner behind ``wildbench compare``: producing results, kept apart from comparing them.

A compare folder (``FORMAT`` ``wildbench-compare/1``)::

    compare.json                  the suite as run, versions, git commit, every run's key and folder
    results.parquet, results.csv  one row per finished run (see :mod:`wildbench.app.runner.results`)
    aggregate.parquet, .csv       per (sequence, method label): mean/std/min/max over seeds
    runs/<sequence>/<label>/seed-<k>/   run folders (``wildbench-run/1``; ``details.compare`` holds the key)
    logs/<sequence>/<label>/seed-<k>.log   output of the run's worker process
    .rows/<key>.json              cached table rows
    .state/<key>/                 task.json and progress.json of runs in progress
    .lock                         held by the compare running on the folder

Modules: :mod:`~wildbench.app.runner.suite` (TOML suites), :mod:`~wildbench.app.runner.plan`
(validation, run keys), :mod:`~wildbench.app.runner.isolate` and
:mod:`~wildbench.app.runner.worker` (one run in its own process under limits),
:mod:`~wildbench.app.runner.compare` (pool or Dask, resume, Ctrl-C),
:mod:`~wildbench.app.runner.results` (tables) and :mod:`~wildbench.app.runner.view`
(live progress).

Import the submodules themselves (``from wildbench.app.runner.compare import run_compare``): this package
stays light, because every worker process imports it.
"""
