"""Small hand-made states for one algorithm's ``select`` and ``update`` (the loop's insertion, then
the algorithm's own update: ``loop.tell``), whose results the tests work out by hand.

The shared scene (:func:`scene`): an archive of 4 slots, 2 of them empty, and a threshold of 0.1.
An offspring at distance 0.05 from slot 0 with a higher reward replaces it; one far from
everything fills the first free slot (2); one near slot 1 with a lower reward is dropped; one
with a NaN reward is dropped. The grid scene (:func:`grid_scene`): four cells, two filled.
"""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax import Config, es
from edocs_jax.bandits import ucb as bandit_lib
from edocs_jax.containers import archive as archive_lib
from edocs_jax.policy import ObsStats
from edocs_jax.state import LoopState, Offspring, zero_steps

P = 3  # parameters of a policy


OPTIMIZER = es.make_optimizer(0.01)


THRESHOLD = 0.1


def make_ctx(num_selected: int, archive_size: int = 4, num_iterations: int = 10, **overrides):
    per_iteration = 2 * num_selected
    config = Config(
        num_selected=num_selected, archive_size=archive_size, generations_per_iteration=2,
        num_generations=per_iteration * num_iterations, insert_threshold=THRESHOLD, novelty_k=1,
        candidates_per_cluster=min(2, archive_size), **overrides,
    )
    return types.SimpleNamespace(config=config, optimizer=OPTIMIZER, descriptor_size=2, num_iterations=num_iterations)


def make_archive(rewards, descriptors, valid) -> archive_lib.Archive:
    """Slot i holds params (10i, 10i + 1, 10i + 2), order i; empty slots keep init's values."""
    n = len(rewards)
    valid = np.asarray(valid)
    archive = archive_lib.init(n, P, 2)
    params = np.where(valid[:, None], 10.0 * np.arange(n)[:, None] + np.arange(P), 0.0)
    return archive.replace(
        params=jnp.asarray(params, jnp.float32),
        rewards=jnp.where(valid, jnp.asarray(rewards, jnp.float32), -jnp.inf),
        descriptors=jnp.asarray(np.where(valid[:, None], descriptors, 0.0), jnp.float32),
        valid=jnp.asarray(valid),
        order=jnp.asarray(np.where(valid, np.cumsum(valid) - 1, 0), jnp.int32),
        next_order=jnp.asarray(int(valid.sum()), jnp.int32),
    )


def make_state(archive, algo=None, bandit=None, iteration=0) -> LoopState:
    return LoopState(
        archive=archive,
        bandit=bandit_lib.init(jnp.asarray([0.0, 0.5])) if bandit is None else bandit,
        obs_stats=ObsStats.create(2),
        behavior_states=jnp.zeros((1, 2)),
        algo=algo,
        key=jax.random.key(0),
        iteration=jnp.asarray(iteration, jnp.int32),
        env_steps=zero_steps(),
        nonfinite=jnp.zeros((), jnp.int32),
    )


def opt_states(n: int, count: int):
    """Adam states of n policies whose step count is ``count`` (0: fresh)."""
    states = jax.vmap(OPTIMIZER.init)(jnp.zeros((n, P)))
    return jax.tree.map(lambda x: jnp.full_like(x, count) if x.dtype == jnp.int32 else x + count, states)


def adam_counts(opt_state) -> np.ndarray:
    return np.asarray([leaf for leaf in jax.tree.leaves(opt_state) if leaf.dtype == jnp.int32][0])


def offspring(rewards, descriptors, first_param=100.0, count=7) -> Offspring:
    """Offspring j has params (first_param + j, ...) and an Adam state of step ``count``."""
    n = len(rewards)
    params = first_param + np.arange(n)[:, None] + np.zeros((1, P))
    return Offspring(
        params=jnp.asarray(params, jnp.float32),
        opt_state=opt_states(n, count),
        rewards=jnp.asarray(rewards, jnp.float32),
        descriptors=jnp.asarray(descriptors, jnp.float32),
        extras=jnp.zeros((n, 0)),
    )


SCENE_REWARDS = [1.0, 2.0, 0.0, 0.0]


SCENE_DESCRIPTORS = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]


SCENE_VALID = [True, True, False, False]


REPLACES_0 = (9.0, [0.05, 0.0])  # near slot 0 (reward 1), better: takes slot 0


FILLS_2 = (0.5, [5.0, 5.0])  # far from everything: the first free slot, 2


DROPPED = (1.0, [1.02, 0.0])  # near slot 1 (reward 2), worse: dropped


DIVERGED = (np.nan, [-3.0, 4.0])  # a NaN reward: never archived


def scene():
    return make_archive(SCENE_REWARDS, SCENE_DESCRIPTORS, SCENE_VALID)


def scene_offspring(*children, **options) -> Offspring:
    return offspring([c[0] for c in children], [c[1] for c in children], **options)


def assert_archive(archive, expected):
    """``expected``: per slot, None (empty) or (params[0], reward, descriptor, order)."""
    valid = np.asarray(archive.valid)
    assert valid.tolist() == [e is not None for e in expected]
    for slot, e in enumerate(expected):
        if e is None:
            continue
        first, reward, descriptor, order = e
        np.testing.assert_allclose(np.asarray(archive.params[slot]), first + np.arange(P) * (first < 100))
        assert float(archive.rewards[slot]) == pytest.approx(reward), slot
        np.testing.assert_allclose(np.asarray(archive.descriptors[slot]), descriptor, err_msg=str(slot))
        assert int(archive.order[slot]) == order, slot
    assert int(archive.next_order) == max(e[3] for e in expected if e is not None) + 1


# After inserting REPLACES_0, FILLS_2, DROPPED, DIVERGED (offspring 0..3) into the scene.
SCENE_AFTER_FOUR = [(100.0, 9.0, [0.05, 0.0], 2), (10.0, 2.0, [1.0, 0.0], 1), (101.0, 0.5, [5.0, 5.0], 3), None]


CENTROIDS = jnp.asarray([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])


def grid_scene():
    """Cells 0 and 1 filled (slots 0 and 1), cells 2 and 3 empty."""
    return make_archive([1.0, 2.0, 0, 0], [[-0.5, -0.4], [0.4, -0.5], [0, 0], [0, 0]], [True, True, False, False])


# Into cell 0, better; into the empty cell 3; into cell 1, worse; diverged.
GRID_CHILDREN = ((3.0, [-0.9, -0.1]), (-5.0, [0.2, 0.3]), (1.5, [0.9, -0.9]), (np.nan, [-0.5, 0.5]))


GRID_AFTER = [(100.0, 3.0, [-0.9, -0.1], 2), (10.0, 2.0, [0.4, -0.5], 1), None, (101.0, -5.0, [0.2, 0.3], 3)]
