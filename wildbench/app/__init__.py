"""The application: the command line, the compare runner, the execution of a reconstructor into a run folder
and the reconstructor registry.  The only layer that may import every other."""
