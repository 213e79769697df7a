"""ME-ES (Colas et al. 2020; paper Table 1): a MAP-Elites grid, alternating quality and novelty.

A (K + K) algorithm, "ME-ES explore-exploit" with the original's round-robin alternation:

- the container: a regular grid over the behaviour space's bounds (the env's
  ``descriptor_bounds``; [-1, 1]^d for the action characterization) with m cells per
  dimension, m the largest integer with m^d ≤ l (``archive_size``), so it keeps at most as
  many policies as the archive-based algorithms. Cell i's elite sits in slot i of the
  loop's archive. ME-ES needs a low-dimensional behaviour space: where m < 2 it raises a
  ``ValueError`` (the paper leaves ME-ES out of the action-characterized tasks, §4.3).
- a novelty archive of every behaviour seen (warm-up policies and every offspring), as in
  ME-ES's code; a policy's novelty is Eq. (1)'s mean distance to its k nearest entries
  there, the paper's common definition of Div. The original averages *squared*
  distances, which need not rank policies alike: distances {0, 3.9} to the k = 2 nearest
  give a mean 1.95 below {2, 2}'s 2, but a mean square 7.6 above its 4. So the cells an
  explore iteration picks, and the novelty the perturbations are shaped on, may differ
  from the original's where the nearest distances are uneven.
- selection alternates (round robin, the first iteration exploiting): an *exploit*
  iteration takes the K filled cells of best reward and reproduces them on reward alone
  (λ = 0); an *explore* iteration takes the K filled cells of highest novelty and
  reproduces them on novelty alone (λ = 1). This is the paper's K-parent reading (Table 1,
  "biased selection"); the original samples one cell per step from a bias over the 5
  most novel cells (explore) or the best cell / best recent cells (exploit), a pool of the
  same size as K = 5.
- reproduction: T' ES generations from the selected elite with a fresh Adam state (the
  original also starts a new optimiser at each selection); novelty of the perturbations
  is measured against the novelty archive.
- update: each offspring goes to its cell, replacing the elite if the cell is empty or
  the elite's reward is lower (its ``insert``, which the loop calls first); every
  offspring's behaviour joins the novelty archive.
"""

from __future__ import annotations

import itertools

import flax.struct
import jax
import jax.numpy as jnp

from edocs_jax.containers import behavior_log
from edocs_jax.containers import novelty as novelty_lib
from edocs_jax.selection import common
from edocs_jax.selection.base import Algorithm, Updated
from edocs_jax.state import Context, LoopState, Offspring, Selection


@flax.struct.dataclass
class MEState:
    centroids: jax.Array  # (m^d, d) the grid's cell centres
    novelty_archive: behavior_log.BehaviorLog


def cells_per_dimension(capacity: int, dimensions: int) -> int:
    """The largest m with m ** dimensions <= capacity."""
    m = max(int(round(capacity ** (1.0 / dimensions))), 1)
    while m**dimensions > capacity:
        m -= 1
    while (m + 1) ** dimensions <= capacity:
        m += 1
    return m


def grid_centres(low: jax.Array, high: jax.Array, m: int) -> jax.Array:
    """(m^d, d) centres of the regular grid of m cells per dimension over [low, high]."""
    d = low.shape[0]
    fractions = (jnp.arange(m) + 0.5) / m
    index = jnp.asarray(list(itertools.product(range(m), repeat=d)), jnp.int32)  # (m^d, d)
    return low + fractions[index] * (high - low)


def init(ctx: Context, state: LoopState, warm: Offspring, key: jax.Array, data: None) -> MEState:
    config = ctx.config
    d = ctx.descriptor_size
    m = cells_per_dimension(config.archive_size, d)
    if m < 2:
        raise ValueError(
            f"me_es needs a grid of at least 2 cells per behaviour dimension, but archive_size = "
            f"{config.archive_size} allows {m} for {d} dimensions (the {config.behavior!r} characterization); "
            f"ME-ES suits low-dimensional behaviours (the paper leaves it out of the action-based tasks, §4.3)"
        )
    low, high = common.behavior_bounds(ctx, "me_es")
    log = behavior_log.log_init(config.archive_size + config.num_selected * ctx.num_iterations, d)
    return MEState(grid_centres(low, high, m), behavior_log.log_add(log, warm.descriptors))


def is_explore(state: LoopState) -> jax.Array:
    """Round robin: even iterations exploit, odd ones explore."""
    return state.iteration % 2 == 1


def select(ctx: Context, state: LoopState, key: jax.Array) -> Selection:
    archive, algo = state.archive, state.algo
    k = ctx.config.num_selected
    log = algo.novelty_archive
    novelty = novelty_lib.novelty(
        archive.descriptors, log.descriptors, log.valid, ctx.config.novelty_k, exclude_self=True
    )
    explore = is_explore(state)
    scores = jnp.where(explore, novelty, archive.rewards)
    slots = common.top_k_valid(scores, archive.valid, k)
    return common.archive_selection(ctx, archive, slots, jnp.full((k,), explore.astype(jnp.float32)))


# Novelty of every perturbation against the novelty log, (K, 2n, d) -> (K, 2n).
diversity = novelty_lib.novelty_against(lambda state: state.algo.novelty_archive)


def update(ctx: Context, state: LoopState, selection: Selection, offspring: Offspring) -> Updated:
    """Every finite offspring's behaviour into the novelty log (the loop has put them in their cells)."""
    algo = state.algo
    log = behavior_log.log_add(algo.novelty_archive, offspring.descriptors, common.finite_offspring(offspring))
    return Updated(algo.replace(novelty_archive=log), state.bandit)


ME_ES = Algorithm(name="me_es", display_name="ME-ES", init=init, select=select, update=update, diversity=diversity,
                  insert=common.insert_by_cell)
