"""Pieces the baselines share: populations, selections from a population or the archive,
top-k over valid slots, the behaviour bounds of a grid and its insertion hook.

- :class:`Population`: K agents that persist across iterations with their own Adam
  states (NSR-ES, DvD-ES), as opposed to archive policies that get a fresh optimiser
  each time they are selected.
- :func:`population_selection`, :func:`archive_selection`: a :class:`~edocs_jax.state.Selection`
  of agents, or of archive slots with fresh Adam states.
- :func:`insert_by_cell`: the ``Algorithm.insert`` of the grid algorithms (CVT-ES, ME-ES),
  whose grid (:mod:`edocs_jax.containers.grid`) lives in the loop's archive.

The containers themselves (the novelty log, the grid) are in :mod:`edocs_jax.containers`.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from edocs_jax.containers import grid
from edocs_jax.containers.archive import Archive
from edocs_jax.state import Context, LoopState, Offspring, Selection


@flax.struct.dataclass
class Population:
    """Agents kept across iterations: parameters, Adam states, last reward and behaviour."""

    params: jax.Array  # (N, P)
    opt_state: Any  # leading axis N
    rewards: jax.Array  # (N,)
    descriptors: jax.Array  # (N, d)


def population_from(ctx: Context, warm: Offspring, size: int) -> Population:
    """The first ``size`` warm-up policies (random ones), with fresh Adam states."""
    params = warm.params[:size]
    return Population(params, jax.vmap(ctx.optimizer.init)(params), warm.rewards[:size], warm.descriptors[:size])


def take(tree: Any, rows: jax.Array) -> Any:
    """Rows ``rows`` of every leaf (leading axis)."""
    return jax.tree.map(lambda x: x[rows], tree)


def finite_offspring(offspring: Offspring) -> jax.Array:
    """(N,) whether each offspring's reward, behaviour and parameters are finite."""
    return (
        jnp.isfinite(offspring.rewards)
        & jnp.all(jnp.isfinite(offspring.descriptors), axis=-1)
        & jnp.all(jnp.isfinite(offspring.params), axis=-1)
    )


def replace_agents(population: Population, rows: jax.Array, offspring: Offspring) -> Population:
    """Agents ``rows`` become their offspring; a diverged (non-finite) offspring is dropped."""
    ok = finite_offspring(offspring)

    def put(old, new):
        mask = ok.reshape((-1,) + (1,) * (new.ndim - 1))
        return old.at[rows].set(jnp.where(mask, new, old[rows]))

    return Population(
        params=put(population.params, offspring.params),
        opt_state=jax.tree.map(put, population.opt_state, offspring.opt_state),
        rewards=put(population.rewards, offspring.rewards),
        descriptors=put(population.descriptors, offspring.descriptors),
    )


def population_selection(
    population: Population, rows: jax.Array, lambdas: jax.Array, arms: jax.Array | None = None
) -> Selection:
    """A :class:`Selection` of agents ``rows``, continuing with their own Adam states."""
    return Selection(
        params=population.params[rows],
        opt_state=take(population.opt_state, rows),
        lambdas=lambdas,
        parent_rewards=population.rewards[rows],
        indices=rows,
        arms=jnp.zeros(rows.shape, jnp.int32) if arms is None else arms,
    )


def archive_selection(
    ctx: Context,
    archive: Archive,
    slots: jax.Array,
    lambdas: jax.Array,
    arms: jax.Array | None = None,
    gain_scale: jax.Array | None = None,
) -> Selection:
    """A :class:`Selection` of archive ``slots``, each with a fresh Adam state; ``arms``
    are the bandit arms behind ``lambdas`` (zeros where no bandit is used), ``gain_scale``
    the scale of their gains (``Selection.gain_scale``)."""
    params = archive.params[slots]
    return Selection(
        params=params,
        opt_state=jax.vmap(ctx.optimizer.init)(params),
        lambdas=lambdas,
        parent_rewards=archive.rewards[slots],
        indices=slots,
        arms=jnp.zeros(slots.shape, jnp.int32) if arms is None else arms,
        gain_scale=gain_scale,
    )


# -- top-k over valid slots ------------------------------------------------------------


def top_k_valid(scores: jax.Array, valid: jax.Array, k: int) -> jax.Array:
    """(k,) indices of the k best valid ``scores``, best first. With fewer than k valid
    entries the valid ones are repeated in order (at least one must be valid)."""
    scores = jnp.where(valid & ~jnp.isnan(scores), scores, -jnp.inf)
    # Valid entries whose score is -inf must still rank above invalid ones.
    ranked = jnp.where(valid, 0.0, -1.0)
    order = jnp.lexsort((-scores, -ranked))[:k]
    count = jnp.maximum(jnp.sum(valid), 1)
    return order[jnp.arange(k) % count]


# -- grids (CVT-ES, ME-ES) -------------------------------------------------------------


def behavior_bounds(ctx: Context, algorithm: str) -> tuple[jax.Array, jax.Array]:
    """(low, high) of the behaviour space, for laying a grid over it.

    The final-state characterization reads the env's ``descriptor_bounds``; the action
    characterization lives in [-1, 1]^d (the policy's tanh outputs).
    """
    d = ctx.descriptor_size
    if ctx.config.behavior == "action":
        return -jnp.ones(d), jnp.ones(d)
    bounds = ctx.spec.descriptor_bounds
    if bounds is None:
        raise ValueError(
            f"{algorithm} lays a grid over the behaviour space and needs its bounds: the env "
            f"{ctx.config.env!r} has no descriptor_bounds attribute ((low, high) tuples, see edocs_jax.envs.base)"
        )
    low, high = (jnp.asarray(b, jnp.float32).reshape(-1) for b in bounds)
    if low.shape != (d,) or high.shape != (d,):
        raise ValueError(f"env.descriptor_bounds has bounds of shape {low.shape}, {high.shape}; expected ({d},)")
    return low, high


def insert_by_cell(ctx: Context, state: LoopState, policies: Offspring) -> Archive:
    """``Algorithm.insert`` for algorithms whose state has ``centroids``: each policy into the
    cell of its behaviour, in order (:func:`edocs_jax.containers.grid.grid_insert`)."""
    return grid.grid_insert(state.archive, state.algo.centroids, policies)
