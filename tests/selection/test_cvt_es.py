"""CVT-ES (``selection/cvt_es.py``): selection among filled cells only and insertion by cell."""

from __future__ import annotations

import jax
import numpy as np

from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, cvt_es
from tests.selection.scenes import (
    CENTROIDS,
    GRID_AFTER,
    GRID_CHILDREN,
    adam_counts,
    assert_archive,
    grid_scene,
    make_ctx,
    make_state,
    scene_offspring,
)


def test_cvt_es_selects_filled_cells_only_and_inserts_by_cell():
    ctx = make_ctx(num_selected=3)
    state = make_state(grid_scene(), algo=cvt_es.CVTState(CENTROIDS))
    select = jax.jit(jax.vmap(lambda key: cvt_es.select(ctx, state, key)))
    selections = select(jax.random.split(jax.random.key(0), 100))
    assert set(np.asarray(selections.indices).ravel().tolist()) == {0, 1}  # both filled cells, no empty one
    one = jax.tree.map(lambda x: x[0], selections)
    np.testing.assert_array_equal(one.params, np.asarray(state.archive.params)[np.asarray(one.indices)])
    np.testing.assert_array_equal(one.lambdas, [0.5, 0.5, 0.5])
    assert np.all(adam_counts(one.opt_state) == 0)
    selection = one
    after = jax.jit(lambda s: tell(ctx, ALGORITHMS['cvt_es'], s, selection, scene_offspring(*GRID_CHILDREN)))(state)
    assert_archive(after.archive, GRID_AFTER)
    np.testing.assert_array_equal(after.algo.centroids, CENTROIDS)
