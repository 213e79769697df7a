"""The clusterings (``edocs_jax.clustering``): K-means against scikit-learn's (a test-only
oracle), with and without a mask; Ward and BIRCH against scikit-learn's, spectral clustering and
its embedding against scipy's normalised Laplacian, and ``cluster`` by name."""

import itertools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.cluster import AgglomerativeClustering, Birch, KMeans
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

from edocs_jax import clustering
from edocs_jax.clustering import kmeans, kmeans_with_inertia
from tests.selection.archives import REGIONS


def sklearn_inertia(points: np.ndarray, k: int, seed: int) -> float:
    return KMeans(n_clusters=k, n_init=10, random_state=seed).fit(points).inertia_


def inertia_of(points: np.ndarray, centroids: np.ndarray, labels: np.ndarray) -> float:
    return float(np.sum((points - centroids[labels]) ** 2))


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("k", [2, 5, 8])
def test_inertia_within_one_percent_of_sklearn_on_blobs(seed, k):
    points, _ = make_blobs(n_samples=200, centers=k, n_features=2, cluster_std=1.0, random_state=seed)
    centroids, labels = kmeans(jax.random.key(seed), jnp.asarray(points), k)
    ours = inertia_of(points, np.asarray(centroids), np.asarray(labels))
    assert ours <= 1.01 * sklearn_inertia(points, k, seed)


@pytest.mark.parametrize("seed", range(4))
def test_reported_inertia_and_labels_are_consistent(seed):
    points, _ = make_blobs(n_samples=100, centers=4, n_features=3, random_state=seed)
    centroids, labels, inertia = kmeans_with_inertia(jax.random.key(seed), jnp.asarray(points), 4)
    centroids, labels = np.asarray(centroids), np.asarray(labels)
    # Each label is the nearest centroid, and inertia is Eq. (3) of these labels.
    d2 = ((points[:, None, :] - centroids[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(labels, d2.argmin(1))
    np.testing.assert_allclose(float(inertia), inertia_of(points, centroids, labels), rtol=1e-4)


@pytest.mark.parametrize("seed", range(4))
def test_masked_points_are_ignored(seed):
    rng = np.random.default_rng(seed)
    points, _ = make_blobs(n_samples=120, centers=3, n_features=2, random_state=seed)
    mask = rng.random(120) < 0.6
    # Masked rows are moved far away: if they counted, they would drag a centroid.
    poisoned = np.where(mask[:, None], points, 1e4)
    centroids, labels = kmeans(jax.random.key(seed), jnp.asarray(poisoned), 3, jnp.asarray(mask))
    centroids, labels = np.asarray(centroids), np.asarray(labels)
    assert np.all(labels[~mask] == -1)
    assert np.all(labels[mask] >= 0)
    ours = inertia_of(points[mask], centroids, labels[mask])
    assert ours <= 1.01 * sklearn_inertia(points[mask], 3, seed)


def test_fewer_distinct_points_than_clusters():
    # Three distinct behaviours, five clusters: no NaN, every point on a centroid,
    # and only clusters that have members show up in the labels.
    points = jnp.asarray([[0.0, 0.0]] * 4 + [[1.0, 0.0]] * 3 + [[0.0, 1.0]] * 3)
    centroids, labels, inertia = kmeans_with_inertia(jax.random.key(0), points, 5)
    assert np.all(np.isfinite(np.asarray(centroids)))
    assert float(inertia) == pytest.approx(0.0, abs=1e-6)
    assert len(np.unique(np.asarray(labels))) == 3


def test_single_valid_point():
    points = jnp.asarray([[0.3, 0.4], [9.0, 9.0], [7.0, 7.0]])
    mask = jnp.asarray([True, False, False])
    centroids, labels = kmeans(jax.random.key(1), points, 2, mask)
    labels = np.asarray(labels)
    # The one valid point belongs to a real cluster (0 or 1) and the masked ones to none.
    assert labels[0] in (0, 1)
    assert labels[1:].tolist() == [-1, -1]
    np.testing.assert_allclose(np.asarray(centroids)[labels[0]], [0.3, 0.4], atol=1e-6)
    assert np.all(np.isfinite(np.asarray(centroids)))  # the empty cluster's centroid too


def test_jitted_kmeans_ends_at_a_fixed_point_of_lloyds_steps():
    """Compiled: each label is its point's nearest centroid, and each non-empty cluster's
    centroid is the mean of its members (NumPy)."""
    points = np.asarray(jax.random.normal(jax.random.key(3), (50, 2)))
    centroids, labels = jax.jit(lambda key: kmeans(key, jnp.asarray(points), 4, num_steps=100))(jax.random.key(7))
    centroids, labels = np.asarray(centroids), np.asarray(labels)
    d2 = ((points[:, None, :] - centroids[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(labels, d2.argmin(1))
    assert len(np.unique(labels)) == 4
    for cluster in np.unique(labels):
        np.testing.assert_allclose(centroids[cluster], points[labels == cluster].mean(0), atol=1e-5)


@pytest.mark.parametrize("seed", range(3))
def test_the_reported_inertia_counts_only_the_valid_points(seed):
    rng = np.random.default_rng(seed)
    points, _ = make_blobs(n_samples=60, centers=3, n_features=2, random_state=seed)
    mask = rng.random(60) < 0.5
    poisoned = np.where(mask[:, None], points, 1e4)
    centroids, labels, inertia = kmeans_with_inertia(jax.random.key(seed), jnp.asarray(poisoned), 3, jnp.asarray(mask))
    centroids, labels = np.asarray(centroids), np.asarray(labels)
    np.testing.assert_allclose(float(inertia), inertia_of(points[mask], centroids, labels[mask]), rtol=1e-4)


def test_kmeans_plusplus_seeds_only_on_valid_points():
    """Tight valid points (their D² is tiny) among many masked ones: a masked point may never
    be drawn as a centroid, whatever its distance."""
    from edocs_jax.clustering import kmeans_plusplus

    rng = np.random.default_rng(0)
    valid = 1e-2 * rng.normal(size=(6, 2))
    masked = rng.normal(size=(40, 2))
    points = jnp.asarray(np.concatenate([valid, masked]), jnp.float32)
    mask = jnp.asarray(np.arange(46) < 6)
    for seed in range(5):
        centroids = np.asarray(kmeans_plusplus(jax.random.key(seed), points, 4, mask))
        nearest = np.abs(centroids[:, None, :] - np.asarray(points)[None]).sum(-1).argmin(1)
        assert np.all(nearest < 6), (seed, nearest)
        np.testing.assert_array_equal(centroids, np.asarray(points)[nearest])


def test_ward_and_birch_match_scikit_learn_and_spectral_finds_blobs():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(30, 2)).astype(np.float32) * 1.5
    mask = rng.uniform(size=30) > 0.2
    ward = np.asarray(clustering.ward(points, 4, mask))
    reference = AgglomerativeClustering(n_clusters=4, linkage="ward").fit_predict(points[mask])
    assert adjusted_rand_score(ward[mask], reference) == 1.0
    assert np.all(ward[~mask] == -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = Birch(n_clusters=4).fit(points[mask]).labels_
    birch = np.asarray(clustering.birch(points, 4, mask))
    assert adjusted_rand_score(birch[mask], reference) == 1.0
    # Spread out, so that a point's nearest subcluster is often not its first candidate.
    for seed in range(3):
        spread = np.random.default_rng(seed).uniform(-3, 3, size=(40, 2)).astype(np.float32)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reference = Birch(n_clusters=5).fit(spread).labels_
        assert adjusted_rand_score(np.asarray(clustering.birch(spread, 5)), reference) == 1.0, seed
    blobs = np.concatenate([c + 0.1 * rng.normal(size=(8, 2)) for c in REGIONS]).astype(np.float32)
    labels = np.asarray(clustering.spectral(jax.random.key(0), blobs, 4))
    assert adjusted_rand_score(labels, np.repeat(np.arange(4), 8)) == 1.0


def test_spectral_embedding_matches_scipys_normalised_laplacian():
    """The embedding against NumPy on scipy's normalised Laplacian, with masked rows and an
    isolated point (its own cluster, as in scikit-learn). Compared as E·Eᵀ, which the
    eigenvectors' signs and any rotation within a repeated eigenvalue leave unchanged."""
    from scipy.sparse.csgraph import laplacian

    rng = np.random.default_rng(3)
    isolated = [[50.0, 50.0]]
    junk = rng.normal(size=(3, 2)) * 100  # masked rows: their values must not count
    points = np.concatenate([rng.uniform(0, 2, size=(12, 2)), isolated, junk]).astype(np.float32)
    mask = np.array([True] * 13 + [False] * 3)
    k = 3
    valid = points[mask].astype(np.float64)
    affinity = np.exp(-((valid[:, None] - valid[None]) ** 2).sum(-1))
    np.fill_diagonal(affinity, 0.0)
    normalised_laplacian, sqrt_degree = laplacian(affinity, normed=True, return_diag=True)
    values, vectors = np.linalg.eigh(np.eye(len(valid)) - normalised_laplacian)
    assert values[-k] - values[-k - 1] > 0.05  # the k leading eigenvectors are well defined
    np.testing.assert_allclose(values[-2:], 1.0)  # the cloud's and the isolated point's
    reference = vectors[:, -k:] / sqrt_degree[:, None]
    embedding = np.asarray(clustering.spectral_embedding(points, k, mask))
    assert embedding.shape == (16, k)
    np.testing.assert_allclose(embedding[mask] @ embedding[mask].T, reference @ reference.T, atol=1e-5)
    assert np.all(embedding[~mask] == 0.0)
    # As many eigenvectors as valid points: they span them all, and E·Eᵀ = D⁻¹ (degree D),
    # whatever the masked rows' eigenvalues beside the valid ones' (here 1 and -1).
    pair, both = np.array([[0.0, 0.0], [0.6, 0.0], [0.1, 0.2], [5.0, 5.0]], np.float32), np.array([1, 1, 0, 0], bool)
    embedding = np.asarray(clustering.spectral_embedding(pair, 2, both))[both]
    np.testing.assert_allclose(embedding @ embedding.T, np.eye(2) / np.exp(-0.36), rtol=1e-5, atol=1e-6)


def test_cluster_runs_the_clustering_it_is_named():
    """On two rings, where the four clusterings disagree pairwise, ``cluster(name)`` gives
    that clustering's labels."""
    inner = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    outer = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    rings = np.concatenate([0.5 * np.c_[np.cos(inner), np.sin(inner)],
                            3.0 * np.c_[np.cos(outer), np.sin(outer)]]).astype(np.float32)
    key = jax.random.key(0)
    own = {"kmeans": np.asarray(clustering.kmeans(key, rings, 2, num_steps=30, n_init=4)[1]),
           "ward": np.asarray(clustering.ward(rings, 2)),
           "spectral": np.asarray(clustering.spectral(key, rings, 2)),
           "birch": np.asarray(clustering.birch(rings, 2))}
    assert set(own) == set(clustering.CLUSTERINGS)
    for a, b in itertools.combinations(own, 2):
        assert adjusted_rand_score(own[a], own[b]) < 0.5, (a, b)
    # Spectral clustering separates the rings; the others cut across them.
    assert adjusted_rand_score(own["spectral"], np.repeat([0, 1], [10, 20])) == 1.0
    for name, labels in own.items():
        np.testing.assert_array_equal(np.asarray(clustering.cluster(name, key, rings, 2)), labels, err_msg=name)
    for unknown in ("affinity", "dbscan"):  # names before and after every known one
        with pytest.raises(ValueError, match=f"unknown clustering '{unknown}'; known: kmeans, ward, spectral, birch"):
            clustering.cluster(unknown, key, rings, 2)
