"""Where sequences come from: ingestion of videos and datasets, the synthetic world, the embedded tiny room,
the dataset names, the nerfstudio export and the embedded suites.  It imports only ``wildbench.core``."""
