"""Hand-built archives for what each selection rule means (paper Figure 1, Table 1, A.2): an
archive of given rewards and behaviours, a context of a config, Eq. (1)'s novelty by NumPy, and
Figure 1's four regions."""

from __future__ import annotations

import types

import jax.numpy as jnp
import numpy as np

import edocs_jax as e
from edocs_jax import es
from edocs_jax.containers import archive as archive_lib

REGIONS = np.array([[0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])  # lower right first


def make_archive(rewards, descriptors, valid=None, num_params=3):
    rewards = np.asarray(rewards, np.float32)
    descriptors = np.asarray(descriptors, np.float32)
    n = len(rewards)
    valid = np.ones(n, bool) if valid is None else np.asarray(valid)
    archive = archive_lib.init(n, num_params, descriptors.shape[1])
    return archive.replace(
        params=jnp.arange(n * num_params, dtype=jnp.float32).reshape(n, num_params),
        rewards=jnp.where(valid, rewards, -jnp.inf),
        descriptors=jnp.asarray(descriptors),
        valid=jnp.asarray(valid),
        order=jnp.arange(n, dtype=jnp.int32),
        next_order=jnp.asarray(n, jnp.int32),
    )


def make_ctx(**config):
    # A budget of whole iterations for any K (the default's is for the main job's K = 5).
    per_iteration = config.get("generations_per_iteration", 10) * config.get("num_selected", 5)
    config.setdefault("num_generations", 10 * per_iteration)
    config = e.Config(**config)
    return types.SimpleNamespace(config=config, optimizer=es.make_optimizer(0.01), descriptor_size=2)


def numpy_novelty(points, reference, k, exclude_self):
    d = np.linalg.norm(points[:, None] - reference[None], axis=-1)
    out = []
    for row in d:
        row = np.sort(row)
        if exclude_self and row[0] == 0.0:
            row = row[1:]
        out.append(row[:k].mean())
    return np.asarray(out)


def figure1_archive():
    """Four regions; the lower-right one holds the quality (and spreads wider), the other
    three are tight clumps of poor policies, as in the paper's Figure 1."""
    rng = np.random.default_rng(1)
    angle, radius = rng.uniform(0, 2 * np.pi, 16), 0.3 * np.sqrt(rng.uniform(size=16))
    best = REGIONS[0] + np.stack([radius * np.cos(angle), radius * np.sin(angle)], -1)
    rewards = [1.0 - np.linalg.norm(best - REGIONS[0], axis=-1)]
    points = [best]
    for centre in REGIONS[1:]:
        points.append(centre + 0.02 * rng.normal(size=(8, 2)))
        rewards.append(0.1 + 0.1 * rng.uniform(size=8))
    return make_archive(np.concatenate(rewards), np.concatenate(points))


def region_of(descriptors):
    return np.argmin(np.linalg.norm(descriptors[:, None] - REGIONS[None], axis=-1), axis=1)
