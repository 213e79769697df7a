"""NSR-ES (``selection/nsr_es.py``): an agent drawn with probability proportional to its novelty,
and the update of the agents, the novelty archive A and the loop's archive."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import chisquare

from edocs_jax.containers import behavior_log
from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, common, nsr_es
from tests.selection import archives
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


def test_nsr_es_selection_frequencies_follow_novelty():
    agents = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.7], [1.0, 1.0]], np.float32)
    others = np.array([[0.1, 0.0], [0.0, 0.1], [0.2, 0.2], [0.5, 0.5]], np.float32)
    log = behavior_log.log_add(behavior_log.log_init(12, 2), jnp.asarray(np.concatenate([agents, others])))
    population = common.Population(jnp.zeros((4, 3)), None, jnp.zeros(4), jnp.asarray(agents))
    algo = nsr_es.NSRState(population, log, nsr_es.RunData(jnp.float32(0.5), jnp.int32(4)))
    ctx = archives.make_ctx(novelty_k=3)
    novelty = archives.numpy_novelty(agents, np.concatenate([agents, others]), 3, exclude_self=True)
    expected = novelty / novelty.sum()
    np.testing.assert_allclose(nsr_es.selection_probabilities(ctx, algo), expected, rtol=1e-5)

    draws = 4000
    state = types.SimpleNamespace(algo=algo)
    keys = jax.random.split(jax.random.key(0), draws)
    chosen = jax.jit(jax.vmap(lambda key: nsr_es.select(ctx, state, key).indices[0]))(keys)
    counts = np.bincount(np.asarray(chosen), minlength=4)
    expected = expected.astype(np.float64)
    assert chisquare(counts, expected / expected.sum() * draws).pvalue > 1e-3

    # With two agents in play (run data), only they are drawn, in proportion to their novelty.
    two = algo.replace(run=nsr_es.RunData(jnp.float32(0.5), jnp.int32(2)))
    np.testing.assert_allclose(nsr_es.selection_probabilities(ctx, two), [*novelty[:2] / novelty[:2].sum(), 0, 0],
                               rtol=1e-5)
    one = algo.replace(run=nsr_es.RunData(jnp.float32(0.0), jnp.int32(1)))
    np.testing.assert_array_equal(nsr_es.selection_probabilities(ctx, one), [1, 0, 0, 0])


def nsr_state(novelty_weight=0.5, agents=3):
    # Agents 0 and 1 share a behaviour, so with k = 1 their novelty (own entry skipped) is
    # 0 and agent 2 is drawn with probability 1.
    descriptors = jnp.asarray([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0]])
    population = common.Population(jnp.arange(9.0).reshape(3, P), opt_states(3, 2), jnp.asarray([1.0, 2.0, 3.0]),
                                   descriptors)
    log = behavior_log.log_add(behavior_log.log_init(6, 2), descriptors)
    return nsr_es.NSRState(population, log, nsr_es.RunData(jnp.float32(novelty_weight), jnp.int32(agents)))


def test_nsr_es_select_draws_the_novel_agent_with_its_own_adam_state():
    ctx = make_ctx(num_selected=3)
    state = make_state(scene(), algo=nsr_state())
    select = jax.jit(lambda key: nsr_es.select(ctx, state, key))
    for seed in range(3):
        selection = select(jax.random.key(seed))
        assert selection.indices.tolist() == [2]
        np.testing.assert_array_equal(selection.params, [[6.0, 7.0, 8.0]])
        assert adam_counts(selection.opt_state).tolist() == [2]
        np.testing.assert_array_equal(selection.lambdas, [0.5])
        np.testing.assert_array_equal(selection.parent_rewards, [3.0])


def test_nsr_es_as_vanilla_es_selects_agent_0_on_reward_alone():
    # Vanilla ES's run data (w = 0, one agent in play): agent 0, though agent 2 is the novel one.
    ctx = make_ctx(num_selected=3)
    vanilla, nsr = (nsr_es.run_data(ctx.config.replace(algo=a)) for a in ("vanilla_es", "nsr_es"))
    assert (float(vanilla.novelty_weight), int(vanilla.agents)) == (0.0, 1)
    assert (float(nsr.novelty_weight), int(nsr.agents)) == (0.5, 3)
    state = make_state(scene(), algo=nsr_state(novelty_weight=0.0, agents=1))
    select = jax.jit(lambda key: nsr_es.select(ctx, state, key))
    for seed in range(3):
        selection = select(jax.random.key(seed))
        assert selection.indices.tolist() == [0]
        np.testing.assert_array_equal(selection.params, [[0.0, 1.0, 2.0]])
        np.testing.assert_array_equal(selection.lambdas, [0.0])


def test_nsr_es_update_replaces_the_parent_and_logs_the_offspring_behavior():
    ctx = make_ctx(num_selected=3)
    state = make_state(scene(), algo=nsr_state())
    selection = common.population_selection(state.algo.population, jnp.asarray([1]), jnp.full((1,), 0.5))
    update = jax.jit(lambda s, child: tell(ctx, ALGORITHMS['nsr_es'], s, selection, child))
    after = update(state, scene_offspring(FILLS_2))
    population = after.algo.population
    np.testing.assert_array_equal(population.params, [[0, 1, 2], [100, 100, 100], [6, 7, 8]])
    assert adam_counts(population.opt_state).tolist() == [2, 7, 2]
    np.testing.assert_array_equal(population.rewards, [1.0, 0.5, 3.0])
    np.testing.assert_array_equal(population.descriptors, [[0, 0], [5, 5], [3, 4]])
    log = after.algo.novelty_archive
    assert int(log.count) == 4
    np.testing.assert_array_equal(log.descriptors[:4], [[0, 0], [0, 0], [3, 4], [5, 5]])
    assert log.valid.tolist() == [True] * 4 + [False] * 2
    assert_archive(after.archive, [(0.0, 1.0, [0, 0], 0), (10.0, 2.0, [1, 0], 1), (100.0, 0.5, [5, 5], 2), None])
    # A diverged offspring (NaN reward, finite behaviour) changes nothing, A included.
    after = update(state, scene_offspring(DIVERGED))
    np.testing.assert_array_equal(after.algo.population.params, state.algo.population.params)
    np.testing.assert_array_equal(after.algo.population.descriptors, state.algo.population.descriptors)
    assert int(after.algo.novelty_archive.count) == 3
    assert_archive(after.archive, [(0.0, 1.0, [0, 0], 0), (10.0, 2.0, [1, 0], 1), None, None])
