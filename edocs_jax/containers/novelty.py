"""Novelty (Eq. (1)): the mean distance from a behaviour to its k nearest behaviours of a
reference, the archive's (EDO-CS, QD-RL) or a novelty log's (NSR-ES, ME-ES).

:func:`novelty` scores points against any reference rows with a validity mask;
:func:`novelty_against` makes an algorithm's ``diversity`` (the Div of its reproduction
objective) from where its reference lives in the loop state, the one place an algorithm
says what its perturbations' novelty is measured against.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from edocs_jax.clustering import squared_distances


def nearest_distances(points: jax.Array, reference: jax.Array, reference_valid: jax.Array, k: int) -> jax.Array:
    """(n, k) Euclidean distances from each point to its k nearest valid reference rows,
    ascending, inf where there are fewer than k.

    The candidates are found on the (n, R) matrix of squared distances by expansion,
    which stays small for long references (a novelty archive of every behaviour seen);
    the k distances are then recomputed from differences, so that a point's own entry is
    at exactly 0.
    """
    approx = jnp.where(reference_valid[None, :], squared_distances(points, reference), jnp.inf)
    kk = min(k, reference.shape[0])
    _, candidates = jax.lax.top_k(-approx, kk)  # (n, kk)
    exact = jnp.linalg.norm(points[:, None, :] - reference[candidates], axis=-1)
    exact = jnp.sort(jnp.where(reference_valid[candidates], exact, jnp.inf), axis=-1)
    return jnp.pad(exact, ((0, 0), (0, k - kk)), constant_values=jnp.inf)


def novelty(
    points: jax.Array, reference: jax.Array, reference_valid: jax.Array, k: int, exclude_self: bool = False
) -> jax.Array:
    """Eq. (1): (n,) mean distance from each point to its k nearest valid reference rows.

    When fewer than ``k`` rows are valid, the mean runs over the valid ones; with none it is 0.
    ``exclude_self``: the points are themselves in ``reference`` (a policy scored among the
    archive or novelty log that holds it, as NSR-ES, ME-ES and QD-RL score theirs), so one
    exact match, the point's own entry, is skipped and the k nearest others are averaged.
    """
    if not exclude_self:
        return _mean_finite(nearest_distances(points, reference, reference_valid, k))
    nearest = nearest_distances(points, reference, reference_valid, k + 1)
    own = nearest[:, :1] == 0.0
    return _mean_finite(jnp.where(own, nearest[:, 1:], nearest[:, :k]))


def _mean_finite(distances: jax.Array) -> jax.Array:
    """Mean of each row's finite entries (0 for a row with none)."""
    finite = jnp.isfinite(distances)
    count = jnp.sum(finite, -1)
    total = jnp.sum(jnp.where(finite, distances, 0.0), -1)
    return jnp.where(count > 0, total / jnp.maximum(count, 1), 0.0)


def novelty_against(reference: Callable[[Any], Any]) -> Callable[..., jax.Array]:
    """An algorithm's ``diversity``: Eq. (1)'s novelty of every perturbation, (N, 2n, d)
    descriptors -> (N, 2n), against ``reference(state)`` (anything with ``descriptors`` and
    ``valid``: the archive, a :class:`~edocs_jax.containers.behavior_log.BehaviorLog`), with
    the configured k (``Config.novelty_k``)."""

    def diversity(ctx: Any, state: Any, selection: Any, descriptors: jax.Array) -> jax.Array:
        rows = reference(state)
        flat = descriptors.reshape(-1, descriptors.shape[-1])
        return novelty(flat, rows.descriptors, rows.valid, ctx.config.novelty_k).reshape(descriptors.shape[:2])

    return diversity


__all__ = ["nearest_distances", "novelty", "novelty_against"]
