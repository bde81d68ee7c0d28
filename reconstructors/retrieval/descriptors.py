"""Global image descriptors built from local (SIFT/RootSIFT) descriptors."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Literal, Sequence

import numpy as np

InputNorm = Literal["l2", "rootsift"]


def root_sift(descriptors: np.ndarray) -> np.ndarray:
    """RootSIFT (Arandjelović & Zisserman 2012) of raw SIFT descriptors: L1-normalise, then square root.

    The result has unit L2 norm.  COLMAP's default ``Normalization.L1_ROOT``
    already stores RootSIFT (scaled to uint8): use ``l2_normalize`` on those.
    """
    x = np.abs(np.asarray(descriptors, dtype=np.float32))
    x /= np.maximum(x.sum(axis=1, keepdims=True), 1e-12)
    return np.sqrt(x)


def l2_normalize(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """``x`` scaled to unit L2 norm along ``axis`` (zero rows stay zero)."""
    x = np.asarray(x, dtype=np.float32)
    return x / np.maximum(np.linalg.norm(x, axis=axis, keepdims=True), 1e-12)


def _prepare(descriptors: np.ndarray, input_norm: InputNorm) -> np.ndarray:
    d = np.asarray(descriptors)
    if d.ndim != 2:
        raise ValueError(f"local descriptors must be (N, D), got shape {d.shape}")
    return root_sift(d) if input_norm == "rootsift" else l2_normalize(d)


def _sq_dists(x: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (N, K), computed through one matrix product."""
    d = (x * x).sum(1)[:, None] - 2.0 * x @ centers.T + (centers * centers).sum(1)[None, :]
    return np.maximum(d, 0.0)


def _assign(x: np.ndarray, centers: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """Index of the nearest centre for every row of ``x`` (chunked to bound memory)."""
    out = np.empty(len(x), dtype=np.int64)
    for start in range(0, len(x), chunk):
        out[start:start + chunk] = np.argmin(_sq_dists(x[start:start + chunk], centers), axis=1)
    return out


def kmeans(x: np.ndarray, k: int, *, seed: int = 0, iterations: int = 25, tol: float = 1e-5) -> np.ndarray:
    """Seeded k-means (k-means++ initialisation, Lloyd iterations); returns the (k, D) centres.

    Empty clusters are re-seeded with the points farthest from their centre,
    so exactly ``k`` distinct centres come back whenever ``x`` has ``k``
    distinct rows.  The same ``x`` and ``seed`` give the same centres.
    """
    x = np.asarray(x, dtype=np.float32)
    n = len(x)
    if n == 0:
        raise ValueError("kmeans: no data")
    k = int(min(k, n))
    rng = np.random.default_rng(seed)
    centers = np.empty((k, x.shape[1]), dtype=np.float32)
    centers[0] = x[rng.integers(n)]
    closest = _sq_dists(x, centers[:1])[:, 0]
    for c in range(1, k):  # k-means++: sample proportional to squared distance
        total = float(closest.sum())
        idx = int(rng.choice(n, p=closest / total)) if total > 0 else int(rng.integers(n))
        centers[c] = x[idx]
        closest = np.minimum(closest, _sq_dists(x, centers[c:c + 1])[:, 0])
    previous = np.inf
    for _ in range(iterations):
        d = _sq_dists(x, centers)
        labels = np.argmin(d, axis=1)
        inertia = float(d[np.arange(n), labels].sum())
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centers)
        np.add.at(sums, labels, x)
        nonempty = counts > 0
        centers[nonempty] = sums[nonempty] / counts[nonempty, None]
        empty = np.flatnonzero(~nonempty)
        if len(empty):
            far = np.argsort(-d[np.arange(n), labels], kind="stable")[:len(empty)]
            centers[empty] = x[far]
        if len(empty) == 0 and previous - inertia <= tol * max(previous, 1e-12):
            break
        previous = inertia
    return centers


class GlobalDescriptor(ABC):
    """One vector per image from that image's local descriptors.

    ``fit`` learns from a list of per-image descriptor arrays (it may be a
    no-op for a pre-trained model); ``describe`` returns one unit-norm vector.
    Similarity between two images is the dot product of their vectors.
    """

    #: Name recorded in run details.
    name: str = "global"

    @abstractmethod
    def fit(self, local_descriptors: Sequence[np.ndarray], seed: int = 0) -> "GlobalDescriptor":
        """Learn the descriptor's parameters (e.g. a vocabulary) from per-image local descriptors."""

    @abstractmethod
    def describe(self, local_descriptors: np.ndarray) -> np.ndarray:
        """The unit-norm global descriptor of one image (a zero vector when it has no features)."""

    def describe_all(self, local_descriptors: Sequence[np.ndarray]) -> np.ndarray:
        """``(n_images, dim)`` matrix of global descriptors."""
        return np.stack([self.describe(d) for d in local_descriptors]) if len(local_descriptors) else \
            np.zeros((0, self.dim), np.float32)

    @property
    @abstractmethod
    def dim(self) -> int:
        """Length of a global descriptor."""

    def info(self) -> dict[str, Any]:
        """Settings worth recording."""
        return {"name": self.name}


class _VocabularyDescriptor(GlobalDescriptor):
    """Shared vocabulary training for VLAD and bag-of-words."""

    def __init__(self, num_words: int = 64, *, input_norm: InputNorm = "l2", max_train: int = 100_000,
                 iterations: int = 25):
        if num_words < 1:
            raise ValueError(f"num_words={num_words} must be positive")
        self.num_words = num_words
        self.input_norm: InputNorm = input_norm
        self.max_train = max_train
        self.iterations = iterations
        self.centers: np.ndarray | None = None

    def _training_set(self, local_descriptors: Sequence[np.ndarray], seed: int) -> np.ndarray:
        parts = [_prepare(d, self.input_norm) for d in local_descriptors if len(d)]
        if not parts:
            raise ValueError(f"{self.name}: no local descriptors to train a vocabulary on")
        x = np.concatenate(parts)
        if len(x) > self.max_train:
            rng = np.random.default_rng(seed)
            x = x[np.sort(rng.choice(len(x), size=self.max_train, replace=False))]
        return x

    def fit(self, local_descriptors: Sequence[np.ndarray], seed: int = 0) -> "_VocabularyDescriptor":
        x = self._training_set(local_descriptors, seed)
        self.centers = kmeans(x, self.num_words, seed=seed, iterations=self.iterations)
        self._fit_extra(x)
        return self

    def _fit_extra(self, x: np.ndarray) -> None:
        """Hook for statistics beyond the centres (idf weights)."""

    def _require_fit(self) -> np.ndarray:
        if self.centers is None:
            raise RuntimeError(f"{self.name}: call fit() before describe()")
        return self.centers

    def info(self) -> dict[str, Any]:
        return {"name": self.name, "num_words": self.num_words, "input_norm": self.input_norm,
                "max_train": self.max_train, "trained_words": None if self.centers is None else len(self.centers)}


class VLAD(_VocabularyDescriptor):
    """VLAD (Jégou et al. 2010) with intra-normalisation and signed square-root power normalisation
    (Arandjelović & Zisserman 2013), then global L2 normalisation."""

    name = "vlad"

    @property
    def dim(self) -> int:
        centers = self._require_fit()
        return int(centers.size)

    def describe(self, local_descriptors: np.ndarray) -> np.ndarray:
        centers = self._require_fit()
        k, d = centers.shape
        if len(local_descriptors) == 0:
            return np.zeros(k * d, np.float32)
        x = _prepare(local_descriptors, self.input_norm)
        labels = _assign(x, centers)
        v = np.zeros((k, d), np.float32)
        np.add.at(v, labels, x - centers[labels])
        v = np.sign(v) * np.sqrt(np.abs(v))
        v = l2_normalize(v, axis=1)  # intra-normalisation: no single burst dominates
        return l2_normalize(v.reshape(-1))


class BagOfWords(_VocabularyDescriptor):
    """Bag of visual words with tf-idf weights (Sivic & Zisserman 2003), L2-normalised."""

    name = "bow"

    def __init__(self, num_words: int = 1024, **kwargs: Any):
        super().__init__(num_words, **kwargs)
        self.idf: np.ndarray | None = None
        self._train_counts: list[np.ndarray] = []

    @property
    def dim(self) -> int:
        return int(len(self._require_fit()))

    def fit(self, local_descriptors: Sequence[np.ndarray], seed: int = 0) -> "BagOfWords":
        super().fit(local_descriptors, seed)
        centers = self._require_fit()
        k = len(centers)
        present = np.zeros(k, np.float64)
        n_images = 0
        for d in local_descriptors:
            if len(d) == 0:
                continue
            n_images += 1
            present[np.unique(_assign(_prepare(d, self.input_norm), centers))] += 1
        self.idf = np.log((n_images + 1.0) / (present + 1.0)).astype(np.float32) + 1e-6
        return self

    def describe(self, local_descriptors: np.ndarray) -> np.ndarray:
        centers = self._require_fit()
        if len(local_descriptors) == 0:
            return np.zeros(len(centers), np.float32)
        labels = _assign(_prepare(local_descriptors, self.input_norm), centers)
        tf = np.bincount(labels, minlength=len(centers)).astype(np.float32) / len(labels)
        idf = self.idf if self.idf is not None else np.ones(len(centers), np.float32)
        return l2_normalize(np.sqrt(tf * idf))


def make_descriptor(kind: str, num_words: int, *, input_norm: InputNorm = "l2") -> GlobalDescriptor:
    """A descriptor by name: ``vlad`` or ``bow``."""
    if kind == "vlad":
        return VLAD(num_words, input_norm=input_norm)
    if kind == "bow":
        return BagOfWords(num_words, input_norm=input_norm)
    raise ValueError(f"unknown global descriptor {kind!r}; known: vlad, bow")
