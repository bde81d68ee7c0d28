"""Reports of a compare: tables, plots, paper-style LaTeX, single-file HTML, and the regression gate."""
