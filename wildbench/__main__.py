"""``python -m wildbench ...``: the same command line as the ``wildbench`` script."""

from wildbench.cli import main

if __name__ == "__main__":
    main()
