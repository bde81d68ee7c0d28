"""Real data into sequence folders: the datasets manifest, video/image-folder ingestion, dataset readers."""
