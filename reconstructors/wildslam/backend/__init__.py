"""Backend: bundle adjustment over the patch graph (``ba``)."""
