"""Several devices: the perturbation rollouts sharded over a device mesh.

Each ES generation rolls out a flat batch of K·2n perturbed policies
(:func:`edocs_jax.loop.reproduce`); with ``Config.devices`` > 1 that batch axis is sharded
over a one-axis :class:`jax.sharding.Mesh` (axis ``"batch"``) by
:func:`jax.lax.with_sharding_constraint`, and XLA's SPMD partitioner compiles one program
that every device runs on its slice; everything else (archive, bandit, selection, the ES
update) is replicated. Only the batch's returns, behaviors and a few sums cross devices,
never a parameter vector (``tests/run/test_sharding.py`` reads the compiled program). A run
over several processes is :mod:`edocs_jax.distributed`'s (its names are importable from here
too). ``docs/several_gpus.md`` is the user's guide: what lives where, the valid device
counts, and multi-process runs.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from edocs_jax import es
from edocs_jax.distributed import initialize_distributed

BATCH_AXIS = "batch"
"""Name of the mesh axis over which the perturbation batch is split."""


# -- the mesh ----------------------------------------------------------------------------------


def valid_device_counts(batch: int, available: int) -> list[int]:
    """The device counts a batch of ``batch`` rollouts can be split over, up to ``available``."""
    return [d for d in range(1, available + 1) if batch % d == 0]


def resolve_devices(devices: int | None, batch: int) -> int:
    """The number of devices a run uses: ``devices``, or every visible one for None.

    Raises ``ValueError`` naming ``Config.devices`` and the valid values when the count
    exceeds ``jax.device_count()``, does not divide ``batch`` (K·2n), or, in a
    multi-process run, is not the global device count.
    """
    available = jax.device_count()
    count = available if devices is None else devices
    valid = valid_device_counts(batch, available)
    shown = "None" if devices is None else repr(devices)
    if count > available:
        raise ValueError(
            f"Config.devices = {shown} is invalid: only {available} device(s) are visible "
            f"(jax.device_count()); valid values for the batch of {batch} rollouts: {valid} or None"
        )
    if jax.process_count() > 1 and count != available:
        raise ValueError(
            f"Config.devices = {shown} is invalid: a run of {jax.process_count()} processes uses every device "
            f"of every host; set devices to None or {available}"
        )
    if batch % count:
        hint = f"valid values: {valid}" + (" or None" if available in valid else "")
        raise ValueError(
            f"Config.devices = {shown} is invalid: {count} device(s) do not divide the batch of {batch} "
            f"perturbation rollouts (num_parents · 2 · num_pairs); {hint}"
        )
    return count


def make_mesh(devices: int | None, batch: int) -> Mesh | None:
    """The mesh of a run of ``Config.devices = devices`` at batch ``batch`` (K·2n).

    None when the run uses one device: the single-device program, without sharding.
    """
    initialize_distributed()
    count = resolve_devices(devices, batch)
    if count == 1:
        return None
    return Mesh(np.asarray(jax.devices()[:count]), (BATCH_AXIS,))


def num_devices(mesh: Mesh | None) -> int:
    """Devices of ``mesh`` (1 for None)."""
    return 1 if mesh is None else int(mesh.size)


# -- constraints inside the compiled loop ------------------------------------------------------


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh, the others whole."""
    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def replicated_sharding(mesh: Mesh) -> NamedSharding:
    """A whole copy on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def shard_batch(mesh: Mesh | None, tree: Any) -> Any:
    """Inside jit: split the leading axis of every leaf of ``tree`` over ``mesh`` (no-op for None)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, batch_sharding(mesh))


def replicate(mesh: Mesh | None, tree: Any) -> Any:
    """Inside jit: a whole copy of every leaf of ``tree`` on every device (no-op for None)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, replicated_sharding(mesh))


def perturbations(mesh: Mesh | None, params: jax.Array, noise: jax.Array, sigma: float) -> jax.Array:
    """Every parent's antithetic perturbations as one flat (N·2n, P) batch, in the order of
    :func:`edocs_jax.es.perturb` (parent by parent: θ + σε_1..n, then θ − σε_1..n).

    ``params`` (N, P) and ``noise`` (N, n, P) are replicated. Without a mesh this is
    ``vmap(es.perturb)`` itself. With one, the batch is built from indices: the (N·2n,)
    row indices are split over the mesh and each device gathers its own rows' parent and
    noise vector from its replicated copies, so every perturbed vector is made on the
    device that rolls it out (XLA left to itself may build them elsewhere and send them).
    The values are the same as ``es.perturb``'s: θ + σε or θ − σε, the same operations.
    """
    num_parents, num_pairs, num_params = noise.shape
    if mesh is None:
        perturbed = jax.vmap(es.perturb, in_axes=(0, 0, None))(params, noise, sigma)  # (N, 2n, P)
        return perturbed.reshape(-1, num_params)
    rows = shard_batch(mesh, jnp.arange(num_parents * 2 * num_pairs))
    parent, column = rows // (2 * num_pairs), rows % (2 * num_pairs)
    theta, epsilon = params[parent], noise[parent, column % num_pairs]
    positive = (column < num_pairs)[:, None]
    return shard_batch(mesh, jnp.where(positive, theta + sigma * epsilon, theta - sigma * epsilon))


# -- placing state on the mesh -----------------------------------------------------------------


def place(mesh: Mesh | None, tree: Any) -> Any:
    """Outside jit: ``tree`` replicated on every device of ``mesh`` (unchanged for None).

    In a multi-process run each process contributes its own copy of the values (they
    must be equal on every process), so the result is one global array per leaf.
    """
    if mesh is None:
        return tree
    sharding = replicated_sharding(mesh)
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def global_leaf(leaf: Any) -> Any:
        is_key = jax.dtypes.issubdtype(getattr(leaf, "dtype", np.float32), jax.dtypes.prng_key)
        data = np.asarray(jax.device_get(jax.random.key_data(leaf) if is_key else leaf))
        array = jax.make_array_from_callback(data.shape, sharding, lambda index: data[index])
        return jax.random.wrap_key_data(array, impl=jax.random.key_impl(leaf)) if is_key else array

    return jax.tree.map(global_leaf, tree)


__all__ = [
    "BATCH_AXIS",
    "batch_sharding",
    "make_mesh",
    "num_devices",
    "perturbations",
    "place",
    "replicate",
    "replicated_sharding",
    "resolve_devices",
    "shard_batch",
    "valid_device_counts",
]
