"""CVT-ES: CVT-MAP-Elites (Vassiliades et al. 2018) with ES as the variation (paper Table 1).

A (K + K) algorithm over a MAP-Elites container:

- the container: a centroidal Voronoi tessellation of the behaviour space into l cells
  (l = ``archive_size``, so every archive-based algorithm keeps as many policies). As in
  CVT-MAP-Elites the centroids are computed once, before the run, by K-means (our jnp
  :func:`edocs_jax.clustering.kmeans`) on points drawn uniformly from the behaviour space's
  bounds (the env's ``descriptor_bounds``; [-1, 1]^d for the action characterization);
  the original uses many more samples than cells, here ``CVT_SAMPLES_PER_CELL`` per cell.
  Each cell holds its best policy (an elite) in the slot of the loop's archive of the same
  index, so the loop's metrics report the grid.
- selection: K filled cells drawn uniformly at random with replacement (CVT-MAP-Elites'
  ``random_selection``; a cell may be drawn twice).
- reproduction: T' ES generations of each selected elite, fresh Adam, on quality and
  diversity (Table 1): (1 − λ)·rank(R) + λ·rank(Div) with λ = 0.5 and Div Eq. (1)'s novelty
  against the grid's elites. (CVT-MAP-Elites' own variation is a GA mutation, which the
  paper replaces by the ES optimizer for every algorithm, §4.)
- update: each offspring goes to the cell of its behaviour and replaces the elite there
  if the cell is empty or the elite's reward is lower (inserted in order; its ``insert``,
  which the loop calls, and nothing else).

The warm-up's l random policies are inserted into the grid the same way.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from edocs_jax.clustering import kmeans
from edocs_jax.selection import common
from edocs_jax.selection.base import Algorithm
from edocs_jax.state import Context, LoopState, Offspring, Selection

CVT_SAMPLES_PER_CELL = 100
DIVERSITY_WEIGHT = 0.5  # λ of Eq. (2) for every offspring


@flax.struct.dataclass
class CVTState:
    centroids: jax.Array  # (l, d) the cells' centroids


def cvt_centroids(key: jax.Array, low: jax.Array, high: jax.Array, cells: int, kmeans_steps: int) -> jax.Array:
    """(cells, d) centroids of a CVT of the box [low, high], by K-means on uniform samples."""
    sample_key, kmeans_key = jax.random.split(key)
    samples = jax.random.uniform(sample_key, (CVT_SAMPLES_PER_CELL * cells, low.shape[0]), minval=low, maxval=high)
    centroids, _ = kmeans(kmeans_key, samples, cells, num_steps=kmeans_steps, n_init=1)
    return centroids


def init(ctx: Context, state: LoopState, warm: Offspring, key: jax.Array, data: None) -> CVTState:
    low, high = common.behavior_bounds(ctx, "cvt_es")
    return CVTState(cvt_centroids(key, low, high, ctx.config.archive_size, ctx.config.kmeans_steps))


def select(ctx: Context, state: LoopState, key: jax.Array) -> Selection:
    archive = state.archive
    k = ctx.config.num_selected
    filled = archive.valid.astype(jnp.float32)
    slots = jax.random.choice(key, filled.shape[0], (k,), replace=True, p=filled / jnp.sum(filled))
    return common.archive_selection(ctx, archive, slots, jnp.full((k,), DIVERSITY_WEIGHT))


CVT_ES = Algorithm(name="cvt_es", display_name="CVT-ES", init=init, select=select, insert=common.insert_by_cell)
