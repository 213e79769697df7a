"""Quality-diversity figures of an archive, as QDax reports them: coverage and QD-score.

QDax (``qdax.utils.metrics.default_qd_metrics``) measures a MAP-Elites repertoire, a fixed
grid over the behaviour bounds holding the best policy of each cell:

- ``coverage``: the percentage of the grid's cells that hold a policy, 100·filled/cells;
- ``qd_score``: the sum over filled cells of the cell's best fitness plus an offset that
  makes every fitness positive (QDax's ``qd_offset``), so that it grows with every cell filled.

Our archives are not grids (EDO-CS's is l policies with a distance threshold, §3.1), so the
archive's valid policies are placed into the task's fixed grid (``TaskSpec.qd_grid`` over
``TaskSpec.descriptor_bounds``) and each cell keeps its best reward, as a MAP-Elites
repertoire would have kept it; QDax's offset is written here as the task's lowest episode
reward, ``TaskSpec.reward_floor`` (QDax's ``qd_offset`` = −floor):

    qd_score = Σ over filled cells (best reward in the cell − reward_floor)

A descriptor outside the bounds counts in the nearest edge cell, as QDax's nearest-centroid
cell lookup puts it. The cell of a descriptor on a cell border is the upper one (``floor``).
Every algorithm's archive is measured the same way (the grid algorithms, CVT-ES and ME-ES,
keep their grid in the archive's slots too), so the figures compare across algorithms; they
depend on the grid, which each task states beside its bounds.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# What a task's spec must give for the figures; tasks without a grid report neither.
QD_METRICS = ("coverage", "qd_score")


def grid_cells(descriptors: jax.Array, low: jax.Array, high: jax.Array, cells: tuple[int, ...]) -> jax.Array:
    """(n,) flat index (row-major over ``cells``) of each (n, d) descriptor's grid cell,
    out-of-bounds descriptors clipped into the edge cells."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    counts = jnp.asarray(cells, jnp.int32)
    position = (descriptors - low) / (high - low) * counts
    index = jnp.clip(jnp.floor(position).astype(jnp.int32), 0, counts - 1)  # (n, d)
    strides = jnp.asarray([math.prod(cells[i + 1 :]) for i in range(len(cells))], jnp.int32)
    return jnp.sum(index * strides, axis=-1)


def grid_metrics(
    descriptors: jax.Array,
    rewards: jax.Array,
    valid: jax.Array,
    bounds: tuple[tuple[float, ...], tuple[float, ...]],
    cells: tuple[int, ...],
    reward_floor: float,
) -> dict[str, jax.Array]:
    """``coverage`` (percent of cells filled) and ``qd_score`` of the valid policies (module docstring).

    A policy with a non-finite reward or behaviour is passed over (it has no cell). The cells are compared pairwise
    (l × l for an archive of l), so the cost does not grow with the number of cells.
    """
    ok = valid & jnp.isfinite(rewards) & jnp.all(jnp.isfinite(descriptors), axis=-1)
    cell = grid_cells(descriptors, bounds[0], bounds[1], cells)
    same = (cell[:, None] == cell[None, :]) & ok[:, None] & ok[None, :]  # (l, l)
    best_in_cell = jnp.max(jnp.where(same, rewards[None, :], -jnp.inf), axis=1)
    earlier = jnp.tril(same, k=-1)  # an earlier valid slot in the same cell
    first = ok & ~jnp.any(earlier, axis=1)  # one slot per filled cell
    filled = jnp.sum(first)
    return {
        "coverage": 100.0 * filled.astype(jnp.float32) / math.prod(cells),
        "qd_score": jnp.sum(jnp.where(first, best_in_cell - reward_floor, 0.0)),
    }


def reached_goal(best_goal_distance: jax.Array, goal_radius: float) -> jax.Array:
    """1.0 where the best policy's final distance to the goal is below ``goal_radius``, else 0.0
    (NaN stays NaN: an archive without a valid policy has no best policy)."""
    return jnp.where(jnp.isnan(best_goal_distance), jnp.nan, (best_goal_distance < goal_radius).astype(jnp.float32))
