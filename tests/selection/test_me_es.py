"""ME-ES (``selection/me_es.py``): alternating best quality and best novelty, its grid, and its
update by cell with every finite offspring logged."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.containers import behavior_log
from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, common, me_es
from tests.selection import archives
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


def test_me_es_alternates_between_quality_and_novelty():
    rng = np.random.default_rng(3)
    descriptors = rng.uniform(-1, 1, size=(16, 2)).astype(np.float32)
    rewards = rng.normal(size=16).astype(np.float32)
    valid = np.ones(16, bool)
    valid[[2, 9]] = False
    archive = archives.make_archive(rewards, descriptors, valid)
    log_rows = np.concatenate([descriptors[valid], rng.uniform(-1, 1, size=(5, 2)).astype(np.float32)])
    log = behavior_log.log_add(behavior_log.log_init(40, 2), jnp.asarray(log_rows))
    ctx = archives.make_ctx(num_selected=3, novelty_k=4, archive_size=16)
    novelty = archives.numpy_novelty(descriptors, log_rows, 4, exclude_self=True)
    best_quality = set(np.argsort(-np.where(valid, rewards, -np.inf))[:3].tolist())
    most_novel = set(np.argsort(-np.where(valid, novelty, -np.inf))[:3].tolist())
    assert best_quality != most_novel
    algo = me_es.MEState(jnp.zeros((16, 2)), log)
    select = jax.jit(
        lambda iteration, key: me_es.select(
            ctx, types.SimpleNamespace(archive=archive, algo=algo, iteration=iteration), key
        )
    )
    for iteration in range(4):
        selection = select(jnp.asarray(iteration), jax.random.key(iteration))
        explore = iteration % 2 == 1
        assert set(np.asarray(selection.indices).tolist()) == (most_novel if explore else best_quality)
        assert np.all(np.asarray(selection.lambdas) == (1.0 if explore else 0.0))


def test_me_es_grid_has_the_largest_regular_shape_that_fits():
    assert me_es.cells_per_dimension(20, 2) == 4
    assert me_es.cells_per_dimension(100, 2) == 10
    assert me_es.cells_per_dimension(27, 3) == 3
    centres = np.asarray(me_es.grid_centres(jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0]), 4))
    assert centres.shape == (16, 2)
    np.testing.assert_allclose(np.unique(centres[:, 0]), [-0.75, -0.25, 0.25, 0.75])


def me_state(iteration=0, extra_log_rows=()):
    rows = jnp.concatenate([grid_scene().descriptors[:2], jnp.asarray(extra_log_rows, jnp.float32).reshape(-1, 2)])
    log = behavior_log.log_add(behavior_log.log_init(8, 2), rows)
    return make_state(grid_scene(), algo=me_es.MEState(CENTROIDS, log), iteration=iteration)


def test_me_es_update_inserts_by_cell_and_logs_every_finite_offspring():
    ctx = make_ctx(num_selected=4)
    state = me_state()
    selection = common.archive_selection(ctx, state.archive, jnp.asarray([0, 1, 0, 1]), jnp.zeros(4))
    after = jax.jit(lambda s: tell(ctx, ALGORITHMS['me_es'], s, selection, scene_offspring(*GRID_CHILDREN)))(state)
    assert_archive(after.archive, GRID_AFTER)
    log = after.algo.novelty_archive
    # The dropped offspring's behaviour is logged too (it was seen); the diverged one is not.
    assert int(log.count) == 2 + 3
    np.testing.assert_allclose(log.descriptors[:5], [[-0.5, -0.4], [0.4, -0.5], [-0.9, -0.1], [0.2, 0.3], [0.9, -0.9]])
    np.testing.assert_array_equal(after.algo.centroids, CENTROIDS)


def test_me_es_select_never_takes_an_empty_cell_and_alternates_lambda():
    """Two filled cells for K = 2 (slot 1 the better), and the novelty archive also holding a
    behaviour 0.05 from one of them: that one's novelty (k = 1, own entry skipped) is 0.05,
    the other's about 0.9, so exploring takes the other first."""
    ctx = make_ctx(num_selected=2)
    select = jax.jit(lambda s: me_es.select(ctx, s, jax.random.key(0)))
    for near, most_novel_first in (([0.4, -0.45], [0, 1]), ([-0.5, -0.45], [1, 0])):
        for iteration, lam in ((0, 0.0), (1, 1.0), (2, 0.0)):
            state = me_state(iteration, extra_log_rows=[near])
            selection = select(state)
            expected = [1, 0] if lam == 0.0 else most_novel_first
            assert np.asarray(selection.indices).tolist() == expected, (near, iteration)
            np.testing.assert_array_equal(selection.lambdas, [lam, lam])
            np.testing.assert_array_equal(selection.params, np.asarray(state.archive.params)[expected])
            assert np.all(adam_counts(selection.opt_state) == 0)
