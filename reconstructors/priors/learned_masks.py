"""``mask=learned``: a semantic segmentation model (SegFormer-style logits or Mask2Former/MaskFormer queries)
read through ``transformers`` from a local folder or a Hugging Face hub id, its classes mapped to wildbench's
through :data:`~reconstructors.priors.mask_provider.LABEL_SYNONYMS` or given explicitly."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import numpy as np

from reconstructors.priors.inference import load_local_model, preprocess
from reconstructors.priors.mask_provider import LABEL_SYNONYMS, MaskProvider, parse_classes
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Sequence

if TYPE_CHECKING:
    from reconstructors.priors.cache import PredictionCache


def model_ids_for_classes(id2label: dict[int, str], classes: Iterable[str]) -> dict[int, str]:
    """Model class ids whose label name is a synonym (:data:`LABEL_SYNONYMS`) of one of ``classes``."""
    wanted = {syn: cls for cls in classes for syn in LABEL_SYNONYMS.get(cls, (cls,))}
    return {int(i): wanted[name.strip().lower()] for i, name in id2label.items() if name.strip().lower() in wanted}



class LearnedMasks(MaskProvider):
    """``mask=learned``: a semantic segmentation model (``model=``) from a local ``transformers`` folder or a
    Hugging Face hub id (``org/name[@revision]``, resolved through the hub cache: :mod:`.models`).

    Semantic-logit models (SegFormer, UperNet, DPT, BEiT, MobileViT:
    ``AutoModelForSemanticSegmentation``) are argmaxed after bilinear
    upsampling of the logits; Mask2Former/MaskFormer models combine class and
    mask queries as their ``post_process_semantic_segmentation`` does.  Pixels
    whose class maps to a masked wildbench class are masked.  ``id2class``
    (model id -> wildbench class name) overrides the mapping from the model's
    ``id2label``.  Without a ``preprocessor_config.json`` the image is resized
    to ``input_size`` on its longer side (a multiple of 32) and ImageNet-normalised.

    ``cache`` (``on``, ``off``/None, a folder, or a :class:`~.cache.PredictionCache`) keeps the model's
    class per pixel of each frame for later runs (:mod:`.cache`); the classes masked are applied after it.
    """

    name = "learned"

    def __init__(self, sequence: Sequence, *, model: str | Path, classes: str | Iterable[str] | None = None,
                 id2class: dict[int, str] | None = None, input_size: int = 512, device: str = "cpu",
                 cache: "str | Path | PredictionCache | None" = None, **kw: Any):
        super().__init__(sequence, **kw)
        from reconstructors.priors.models import resolve_model

        self.source = resolve_model(model, "mask_model")
        self.model_path = self.source.path
        self.classes = parse_classes(classes)
        self.model, self.processor = load_local_model(self.model_path, "AutoModelForSemanticSegmentation"
                                                      if not self._is_universal(self.model_path)
                                                      else "AutoModelForUniversalSegmentation")
        self.device = device
        self.model.to(device)
        self.input_size = int(input_size)
        if id2class is not None:
            mapping = {int(k): parse_classes([v])[0] for k, v in id2class.items()}
            self.id2class = {k: v for k, v in mapping.items() if v in self.classes}
        else:
            self.id2class = model_ids_for_classes(dict(self.model.config.id2label), self.classes)
        if not self.id2class:
            raise ConfigError(f"mask=learned: no class of {self.model_path} maps to {', '.join(self.classes)}; "
                              f"give id2class (model labels: {list(self.model.config.id2label.values())[:20]})")
        self._masked_ids = np.array(sorted(self.id2class), dtype=np.int64)
        self.cache = self._make_cache(cache)

    def _make_cache(self, cache: "str | Path | PredictionCache | None") -> "PredictionCache | None":
        from reconstructors.priors.cache import PredictionCache, make_cache

        if cache is None or isinstance(cache, PredictionCache):
            return cache
        return make_cache(str(cache), self.sequence, "mask", self.cache_fields(), compress=True)

    def cache_fields(self) -> dict[str, Any]:
        """What the stored labels depend on (the cache key, :mod:`.cache`)."""
        from reconstructors.priors.models import prediction_key

        return prediction_key("model class id per pixel at image resolution", self.source, self.model_path,
                              self.processor, self.input_size, self.device)

    @staticmethod
    def _is_universal(folder: Path) -> bool:
        import json

        try:
            model_type = json.loads((folder / "config.json").read_text()).get("model_type", "")
        except (OSError, ValueError):
            return False
        return model_type in ("mask2former", "maskformer", "oneformer")

    def predict_labels(self, image: np.ndarray) -> np.ndarray:
        """Model class id per pixel (H, W) int64 of an RGB uint8 image."""
        import torch

        H, W = image.shape[:2]
        x = preprocess(image, self.processor, self.input_size, 32).to(self.device)
        with torch.inference_mode():
            out = self.model(pixel_values=x)
            if hasattr(out, "class_queries_logits"):
                cls = out.class_queries_logits.softmax(-1)[..., :-1]  # drop the no-object class
                masks = out.masks_queries_logits.sigmoid()
                logits = torch.einsum("bqc,bqhw->bchw", cls, masks)
            else:
                logits = out.logits
            logits = torch.nn.functional.interpolate(logits, size=(H, W), mode="bilinear", align_corners=False)
        return logits.argmax(1)[0].cpu().numpy().astype(np.int64)

    def labels(self, index: int, image: np.ndarray | None = None) -> np.ndarray:
        """:meth:`predict_labels` of frame ``index``, from the cache when it has it."""
        if self.cache is None:
            return self.predict_labels(self._image(index, image))
        n = len(self.model.config.id2label)
        dtype = np.uint8 if n <= 256 else np.uint16 if n <= 65536 else np.int64
        H, W = self.sequence.height, self.sequence.width
        labels = self.cache.get(index, lambda: self.predict_labels(self._image(index, image)).astype(dtype),
                                check=lambda a: a.shape == (H, W) and a.dtype == dtype)
        return labels.astype(np.int64)

    def _keep(self, index: int, image: np.ndarray | None) -> np.ndarray:
        return ~np.isin(self.labels(index, image), self._masked_ids)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "model": str(self.model_path), "classes": list(self.classes),
                "id2class": {str(k): v for k, v in self.id2class.items()}, "input_size": self.input_size,
                "model_source": self.source.record(),
                "cache": self.cache.stats if self.cache is not None else {"enabled": False}}
