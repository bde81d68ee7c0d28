"""Image retrieval: seeded k-means, VLAD / bag-of-words descriptors, top-k loop candidates."""

from __future__ import annotations

import numpy as np
import pytest

from reconstructors.retrieval import BagOfWords, GlobalDescriptor, VLAD, kmeans, make_descriptor, root_sift, \
    top_k_pairs


def _places(n_places: int, dim: int = 32, seed: int = 0) -> list[np.ndarray]:
    """A 'place' is a set of local-feature prototypes; its images show noisy subsets of them."""
    rng = np.random.default_rng(seed)
    return [np.abs(rng.normal(size=(40, dim))) for _ in range(n_places)]


def _image(place: np.ndarray, rng: np.random.Generator, n: int = 120) -> np.ndarray:
    pick = rng.integers(len(place), size=n)
    return np.abs(place[pick] + rng.normal(scale=0.05, size=(n, place.shape[1]))).astype(np.float32)


def test_kmeans_is_seeded_and_finds_separated_clusters():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    x = np.concatenate([c + rng.normal(scale=0.3, size=(200, 2)) for c in centres])
    a = kmeans(x, 3, seed=5)
    b = kmeans(x, 3, seed=5)
    np.testing.assert_array_equal(a, b)
    found = a[np.argsort(a[:, 0] + 100 * a[:, 1])]
    np.testing.assert_allclose(found, centres[np.argsort(centres[:, 0] + 100 * centres[:, 1])], atol=0.1)


def test_kmeans_never_returns_more_centres_than_points():
    x = np.arange(8, dtype=np.float32).reshape(4, 2)
    assert kmeans(x, 10, seed=0).shape == (4, 2)
    with pytest.raises(ValueError):
        kmeans(np.zeros((0, 2)), 3)


def test_root_sift_is_unit_norm_and_keeps_order_of_magnitudes():
    d = np.array([[4.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    r = root_sift(d)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0)
    np.testing.assert_allclose(r[0], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(r[1], [0.5, 0.5, 0.5, 0.5])


@pytest.mark.parametrize("kind", ["vlad", "bow"])
def test_descriptor_interface(kind):
    rng = np.random.default_rng(0)
    places = _places(3)
    images = [_image(places[i % 3], rng) for i in range(9)]
    desc = make_descriptor(kind, 32, input_norm="rootsift")
    assert isinstance(desc, GlobalDescriptor)
    with pytest.raises(RuntimeError):
        desc.describe(images[0])
    desc.fit(images, seed=0)
    g = desc.describe_all(images)
    assert g.shape == (9, desc.dim)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, rtol=1e-5)
    assert not np.any(desc.describe(np.zeros((0, images[0].shape[1]))))  # no features: a zero vector
    sim = g @ g.T
    np.fill_diagonal(sim, -np.inf)
    nearest = np.argmax(sim, axis=1)
    np.testing.assert_array_equal(nearest % 3, np.arange(9) % 3)  # each image's best match shows its place
    refit = make_descriptor(kind, 32, input_norm="rootsift").fit(images, seed=0)
    np.testing.assert_array_equal(refit.describe_all(images), g)  # seeded vocabulary: same descriptors
    assert desc.info()["name"] == kind


def test_unknown_descriptor_kind():
    with pytest.raises(ValueError):
        make_descriptor("netvlad", 8)


def test_top_k_pairs_excludes_temporal_neighbours_and_finds_revisits():
    # frames 0-9 walk through places 0..9, frames 10-19 through new places, frames 20-29 revisit places 0..9
    rng = np.random.default_rng(3)
    places = _places(20, seed=4)
    route = list(range(10)) + list(range(10, 20)) + list(range(10))
    images = [_image(places[p], rng) for p in route]
    desc = VLAD(32, input_norm="rootsift").fit(images, seed=0)
    pairs = top_k_pairs(desc.describe_all(images), 1, exclude_within=5)
    assert pairs, "no loop candidates"
    assert all(j - i > 5 for i, j, _ in pairs)
    assert all(i < j for i, j, _ in pairs)
    assert len({(i, j) for i, j, _ in pairs}) == len(pairs)
    revisit = {(i, i + 20) for i in range(10)}
    found = {(i, j) for i, j, _ in pairs}
    assert revisit <= found  # every revisit is each revisiting frame's best candidate
    sims = {(i, j): s for i, j, s in pairs}
    assert min(sims[p] for p in revisit) > 0.5


def test_top_k_pairs_edge_cases():
    g = np.eye(4, dtype=np.float32)
    assert top_k_pairs(g[:1], 3) == []
    assert top_k_pairs(g, 0) == []
    assert top_k_pairs(g, 3, exclude_within=3) == []  # every other frame is a temporal neighbour
    zero = np.zeros((3, 4), np.float32)
    assert top_k_pairs(zero, 2) == []  # images without features get no pairs
    assert len(top_k_pairs(np.ones((4, 4)), 1, min_similarity=2.0)) == 0


def test_bag_of_words_idf_downweights_words_everywhere():
    rng = np.random.default_rng(0)
    common = np.abs(rng.normal(size=(1, 16)))
    images = [np.concatenate([np.repeat(common, 50, 0) + rng.normal(scale=0.01, size=(50, 16)),
                              np.abs(rng.normal(size=(20, 16))) + 3 * (i % 2)]) for i in range(6)]
    bow = BagOfWords(8, input_norm="rootsift").fit(images, seed=0)
    assert bow.idf is not None and bow.idf.min() < bow.idf.max()
