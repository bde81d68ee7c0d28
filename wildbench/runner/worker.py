"""Kept for old imports (and ``python -m``): the code lives in :mod:`wildbench.app.runner.worker`."""

import sys

import wildbench.app.runner.worker

if __name__ == "__main__":
    sys.exit(wildbench.app.runner.worker.main(sys.argv[1:]))
sys.modules[__name__] = wildbench.app.runner.worker
