"""Vanilla ES (``selection/vanilla_es.py``): the one parent becomes its offspring, with its own
Adam state."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, common, vanilla_es
from tests.selection.scenes import (
    DIVERGED,
    FILLS_2,
    P,
    adam_counts,
    assert_archive,
    make_ctx,
    make_state,
    opt_states,
    scene,
    scene_offspring,
)


def test_vanilla_es_select_and_update_carry_the_parent_and_its_adam_state():
    ctx = make_ctx(num_selected=2)
    population = common.Population(jnp.asarray([[1.0, 2.0, 3.0]]), opt_states(1, 4), jnp.asarray([0.25]),
                                   jnp.asarray([[7.0, 8.0]]))
    state = make_state(scene(), algo=population)
    selection = vanilla_es.select(ctx, state, jax.random.key(0))
    np.testing.assert_array_equal(selection.params, [[1.0, 2.0, 3.0]])
    assert adam_counts(selection.opt_state).tolist() == [4]  # its own Adam state, not a fresh one
    np.testing.assert_array_equal(selection.lambdas, [0.0])
    np.testing.assert_array_equal(selection.parent_rewards, [0.25])
    update = jax.jit(lambda s, sel, child: tell(ctx, ALGORITHMS['vanilla_es'], s, sel, child))
    after = update(state, selection, scene_offspring(FILLS_2))
    np.testing.assert_array_equal(after.algo.params, [[100.0] * P])
    assert adam_counts(after.algo.opt_state).tolist() == [7]
    np.testing.assert_array_equal(after.algo.rewards, [0.5])
    np.testing.assert_array_equal(after.algo.descriptors, [[5.0, 5.0]])
    assert_archive(after.archive, [(0.0, 1.0, [0, 0], 0), (10.0, 2.0, [1, 0], 1), (100.0, 0.5, [5, 5], 2), None])
    # A diverged offspring leaves the parent and the archive as they were.
    after = update(state, selection, scene_offspring(DIVERGED))
    np.testing.assert_array_equal(after.algo.params, [[1.0, 2.0, 3.0]])
    assert adam_counts(after.algo.opt_state).tolist() == [4]
    np.testing.assert_array_equal(after.algo.rewards, [0.25])
    np.testing.assert_array_equal(after.algo.descriptors, [[7.0, 8.0]])
    assert_archive(after.archive, [(0.0, 1.0, [0, 0], 0), (10.0, 2.0, [1, 0], 1), None, None])
