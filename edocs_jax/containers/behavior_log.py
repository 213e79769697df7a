"""The novelty log of NSR-ES (Conti et al. 2018) and ME-ES (Colas et al. 2020): the
behaviour of *every* policy they update, in order. Its capacity is static (the run's number
of iterations is known before it starts), so it never has to drop one."""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class BehaviorLog:
    """Every behaviour added so far, in order (a novelty archive of fixed capacity)."""

    descriptors: jax.Array  # (C, d)
    count: jax.Array  # () int: rows written

    @property
    def valid(self) -> jax.Array:
        capacity = self.descriptors.shape[0]
        return jnp.arange(capacity) < jnp.minimum(self.count, capacity)


def log_init(capacity: int, descriptor_size: int) -> BehaviorLog:
    return BehaviorLog(jnp.zeros((capacity, descriptor_size)), jnp.zeros((), jnp.int32))


def log_add(log: BehaviorLog, descriptors: jax.Array, keep: jax.Array | None = None) -> BehaviorLog:
    """Appends the rows of ``descriptors`` where ``keep`` (default: finite rows).

    Past capacity the oldest rows are overwritten (a ring), which the algorithms here
    never reach: they size the log for the whole run.
    """
    if keep is None:
        keep = jnp.all(jnp.isfinite(descriptors), axis=-1)
    capacity = log.descriptors.shape[0]

    def add(log, row):
        descriptor, ok = row
        slot = log.count % capacity
        stored = log.descriptors.at[slot].set(jnp.where(ok, descriptor, log.descriptors[slot]))
        return BehaviorLog(stored, log.count + ok.astype(jnp.int32)), None

    log, _ = jax.lax.scan(add, log, (descriptors, keep))
    return log


__all__ = ["BehaviorLog", "log_add", "log_init"]
