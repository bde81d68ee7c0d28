"""Exporters that turn a run folder into other tools' input formats."""

from wildbench.data.export.nerfstudio import NS_TRAIN_COMMAND, export_nerfstudio, read_transforms

__all__ = ["NS_TRAIN_COMMAND", "export_nerfstudio", "read_transforms"]
