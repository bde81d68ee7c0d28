"""``python -m wildbench ...``: the same command line as the ``wildbench`` script."""

from wildbench.app.cli import main

if __name__ == "__main__":
    main()
