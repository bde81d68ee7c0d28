"""Built-in reconstructors. Each is registered in the ``wildbench.reconstructors`` entry-point group."""
