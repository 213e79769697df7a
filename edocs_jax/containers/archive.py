"""The archive of EDO-CS (paper §3.1): a fixed-capacity, functional store of policies.

Each slot holds a policy's flat parameters, its reward, its behaviour descriptor and the
extra episode scores of the task, a ``valid`` flag and its insertion ``order``. Insertion
follows §3.1:

- a candidate whose reward or descriptor is not finite is dropped (never archived);
- the nearest archived behaviour is found (the oldest of several equally near); if it is
  farther than ``threshold`` the
  candidate is added, into a free slot or, when the archive is full, over the oldest
  policy (least ``order``);
- otherwise the two are compared and the one with the higher reward is kept; a candidate
  that wins takes the loser's slot with a new ``order`` (it is a new policy).

``insert_many`` inserts a batch in order through ``lax.scan``, so it is the same as
inserting the candidates one by one.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Archive:
    params: jax.Array  # (l, P) flat policy parameters
    rewards: jax.Array  # (l,)
    descriptors: jax.Array  # (l, d)
    extras: jax.Array  # (l, m) the task's extra episode scores (m may be 0)
    valid: jax.Array  # (l,) bool
    order: jax.Array  # (l,) int: insertion counter at the time the policy entered
    next_order: jax.Array  # () int

    @property
    def capacity(self) -> int:
        return self.rewards.shape[0]

    @property
    def size(self) -> jax.Array:
        return jnp.sum(self.valid)


def init(capacity: int, num_params: int, descriptor_size: int, num_extras: int = 0) -> Archive:
    """An empty archive of ``capacity`` slots."""
    return Archive(
        params=jnp.zeros((capacity, num_params)),
        rewards=jnp.full((capacity,), -jnp.inf),
        descriptors=jnp.zeros((capacity, descriptor_size)),
        extras=jnp.zeros((capacity, num_extras)),
        valid=jnp.zeros((capacity,), bool),
        order=jnp.zeros((capacity,), jnp.int32),
        next_order=jnp.zeros((), jnp.int32),
    )


def distances_to(archive: Archive, descriptor: jax.Array) -> jax.Array:
    """(l,) Euclidean distance from ``descriptor`` to every slot (inf for empty slots)."""
    d = jnp.linalg.norm(archive.descriptors - descriptor, axis=-1)
    return jnp.where(archive.valid, d, jnp.inf)


def insert(
    archive: Archive,
    params: jax.Array,
    reward: jax.Array,
    descriptor: jax.Array,
    extras: jax.Array,
    threshold: float,
) -> tuple[Archive, jax.Array]:
    """Inserts one candidate (module docstring); returns the archive and the slot it took (-1 if none)."""
    finite = jnp.isfinite(reward) & jnp.all(jnp.isfinite(descriptor)) & jnp.all(jnp.isfinite(params))
    d = distances_to(archive, descriptor)
    # Among equally near neighbours the oldest is the one compared (a documented choice:
    # the paper names no tie-break, and slot order would depend on past evictions).
    nearest = jnp.argmin(jnp.where(d == jnp.min(d), archive.order, jnp.iinfo(jnp.int32).max))
    is_novel = d[nearest] > threshold  # also true for an empty archive (inf > threshold)
    # A novel candidate goes into a free slot, or over the oldest policy when full.
    free = jnp.argmin(archive.valid)  # the first False, if any
    oldest = jnp.argmin(jnp.where(archive.valid, archive.order, jnp.iinfo(jnp.int32).max))
    slot_if_novel = jnp.where(jnp.all(archive.valid), oldest, free)
    beats_neighbour = reward > archive.rewards[nearest]
    accepted = finite & (is_novel | beats_neighbour)
    slot = jnp.where(is_novel, slot_if_novel, nearest)
    updated = write_slot(archive, slot, accepted, params, reward, descriptor, extras)
    return updated, jnp.where(accepted, slot, -1)


def write_slot(
    archive: Archive,
    slot: jax.Array,
    accepted: jax.Array,
    params: jax.Array,
    reward: jax.Array,
    descriptor: jax.Array,
    extras: jax.Array,
) -> Archive:
    """Puts a policy into ``slot`` with the next insertion ``order`` when ``accepted``;
    otherwise returns the archive unchanged (shared by every insertion rule)."""

    def write(field, value):
        return field.at[slot].set(jnp.where(accepted, value, field[slot]))

    return archive.replace(
        params=write(archive.params, params),
        rewards=write(archive.rewards, reward),
        descriptors=write(archive.descriptors, descriptor),
        extras=write(archive.extras, extras),
        valid=write(archive.valid, True),
        order=write(archive.order, archive.next_order),
        next_order=archive.next_order + accepted.astype(jnp.int32),
    )


def insert_many(
    archive: Archive,
    params: jax.Array,
    rewards: jax.Array,
    descriptors: jax.Array,
    extras: jax.Array,
    threshold: float,
) -> tuple[Archive, jax.Array]:
    """Inserts a batch (leading axis) in order; returns the archive and each candidate's slot."""

    def one(archive, candidate):
        return insert(archive, *candidate, threshold)

    return jax.lax.scan(one, archive, (params, rewards, descriptors, extras))


