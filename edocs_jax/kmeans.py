"""Lloyd's K-means in jnp, with k-means++ seeding and masked points (paper §3.2, Eq. 3).

Selection clusters the archive's behaviours every iteration, so this runs inside the
compiled loop: fixed shapes, masked rows for the empty slots of the archive, a fixed
number of Lloyd steps, and ``n_init`` seeded restarts run side by side (vmap), keeping the
one of least inertia, as scikit-learn does.

Degenerate inputs, documented because the archive produces them:
- fewer distinct valid points than k: k-means++ then draws a point already chosen (the
  D^2 weights are all zero, so it falls back to uniform over the valid points); the
  duplicate centroids leave clusters empty.
- an empty cluster keeps its previous centroid (it is not re-seeded); its label never
  appears in ``labels``. Callers must allow for clusters without members.
- masked points get label -1 and weigh nothing in centroids or inertia.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def squared_distances(points: jax.Array, centroids: jax.Array) -> jax.Array:
    """(n, k) squared Euclidean distances, by the expansion |x|^2 - 2 x.c + |c|^2."""
    cross = points @ centroids.T
    squared = jnp.sum(points**2, -1)[:, None] - 2 * cross + jnp.sum(centroids**2, -1)[None, :]
    return jnp.maximum(squared, 0.0)


def kmeans_plusplus(key: jax.Array, points: jax.Array, k: int, mask: jax.Array) -> jax.Array:
    """k-means++ seeding: each next centroid drawn with probability ∝ D^2 (masked points 0)."""
    weights = mask.astype(points.dtype)
    first = jax.random.choice(key, points.shape[0], p=weights / jnp.sum(weights))
    centroids = jnp.zeros((k, points.shape[1]), points.dtype).at[0].set(points[first])
    nearest = jnp.sum((points - points[first]) ** 2, -1)

    def add_centroid(i, carry):
        centroids, nearest = carry
        d2 = nearest * weights
        total = jnp.sum(d2)
        # All valid points already coincide with a centroid: fall back to uniform.
        p = jnp.where(total > 0, d2 / jnp.where(total > 0, total, 1.0), weights / jnp.sum(weights))
        index = jax.random.choice(jax.random.fold_in(key, i), points.shape[0], p=p)
        centroids = centroids.at[i].set(points[index])
        nearest = jnp.minimum(nearest, jnp.sum((points - points[index]) ** 2, -1))
        return centroids, nearest

    centroids, _ = jax.lax.fori_loop(1, k, add_centroid, (centroids, nearest))
    return centroids


def lloyd(
    points: jax.Array, centroids: jax.Array, mask: jax.Array, num_steps: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``num_steps`` Lloyd steps from ``centroids``; returns (centroids, labels, inertia)."""
    weights = mask.astype(points.dtype)
    k = centroids.shape[0]

    def step(centroids, _):
        labels = jnp.argmin(squared_distances(points, centroids), axis=1)
        onehot = jax.nn.one_hot(labels, k, dtype=points.dtype) * weights[:, None]
        counts = jnp.sum(onehot, 0)
        sums = onehot.T @ points
        updated = jnp.where(counts[:, None] > 0, sums / jnp.maximum(counts, 1.0)[:, None], centroids)
        return updated, None

    centroids, _ = jax.lax.scan(step, centroids, None, length=num_steps)
    d2 = squared_distances(points, centroids)
    labels = jnp.argmin(d2, axis=1)
    inertia = jnp.sum(jnp.min(d2, axis=1) * weights)
    return centroids, jnp.where(mask, labels, -1), inertia


def kmeans(
    key: jax.Array, points: jax.Array, k: int, mask: jax.Array | None = None, *, num_steps: int = 30, n_init: int = 4
) -> tuple[jax.Array, jax.Array]:
    """Clusters the rows of ``points`` (n, d) where ``mask`` (n,) is True into ``k`` clusters.

    Returns ``(centroids (k, d), labels (n,))``; masked rows get label -1. ``n_init``
    k-means++ seedings are refined by ``num_steps`` Lloyd steps each and the one of least
    inertia (Eq. 3) is kept. At least one row must be valid.
    """
    centroids, labels, _ = kmeans_with_inertia(key, points, k, mask, num_steps=num_steps, n_init=n_init)
    return centroids, labels


def kmeans_with_inertia(
    key: jax.Array, points: jax.Array, k: int, mask: jax.Array | None = None, *, num_steps: int = 30, n_init: int = 4
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """:func:`kmeans`, also returning the inertia of the kept clustering."""
    points = jnp.asarray(points, jnp.float32)
    if mask is None:
        mask = jnp.ones(points.shape[0], bool)
    mask = jnp.asarray(mask, bool)

    def one_run(run_key):
        seeds = kmeans_plusplus(run_key, points, k, mask)
        return lloyd(points, seeds, mask, num_steps)

    centroids, labels, inertia = jax.vmap(one_run)(jax.random.split(key, n_init))
    best = jnp.argmin(inertia)
    return centroids[best], labels[best], inertia[best]
