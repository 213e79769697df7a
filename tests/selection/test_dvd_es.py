"""DvD-ES (``selection/dvd_es.py``): the determinant of its population's kernel, the normalised
population gradient, its Thompson bandit and its phases, and its select and update on a
hand-made population."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.metrics.pairwise import rbf_kernel

import edocs_jax as e
from edocs_jax.bandits import thompson
from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, common, dvd_es
from tests.selection.contract import THOMPSON_PHASES, probed
from tests.selection.scenes import (
    DIVERGED,
    FILLS_2,
    REPLACES_0,
    P,
    adam_counts,
    assert_archive,
    make_ctx,
    make_state,
    opt_states,
    scene,
    scene_offspring,
)
from tests.tiny import CASES


def test_dvd_determinant_matches_numpy():
    rng = np.random.default_rng(0)
    embeddings = rng.normal(size=(5, 3)).astype(np.float32) * [1.0, 3.0, 0.2]
    z = (embeddings - embeddings.mean(0)) / (embeddings.std(0) + 1e-8)
    expected = np.linalg.det(rbf_kernel(np.clip(z, -2, 2)))  # scikit-learn's gamma = 1/d
    assert float(dvd_es.population_determinant(jnp.asarray(embeddings))) == pytest.approx(expected, rel=1e-4)
    # The hook: perturbation j of every agent shares the det over the K agents' j-th behaviours.
    descriptors = rng.normal(size=(5, 6, 3)).astype(np.float32)
    dets = np.asarray(dvd_es.diversity(None, None, None, jnp.asarray(descriptors)))
    assert dets.shape == (5, 6)
    for j in range(6):
        z = descriptors[:, j] - descriptors[:, j].mean(0)
        z = np.clip(z / (descriptors[:, j].std(0) + 1e-8), -2, 2)
        np.testing.assert_allclose(dets[:, j], np.linalg.det(rbf_kernel(z)), rtol=1e-4, atol=1e-6)


def numpy_dvd_normalized(grads):
    """DvD-ES's step direction: the concatenated population gradient g over ‖g‖ / P + 1e-8."""
    flat = np.concatenate(list(grads)).astype(np.float64)
    return (flat / (np.linalg.norm(flat) / grads.shape[1] + 1e-8)).reshape(grads.shape)


def test_dvd_gradient_normalisation_matches_numpy_and_is_the_populations():
    rng = np.random.default_rng(3)
    grads = (rng.normal(size=(4, 7)) * [[1.0], [10.0], [0.1], [3.0]]).astype(np.float32)
    out = np.asarray(dvd_es.normalize_gradients(None, jnp.asarray(grads)))
    np.testing.assert_allclose(out, numpy_dvd_normalized(grads), rtol=1e-5)
    assert np.linalg.norm(out) == pytest.approx(7.0, rel=1e-5)
    # One norm for the population: the agents keep their relative step sizes.
    norms = np.linalg.norm(out, axis=1)
    np.testing.assert_allclose(norms / norms[0], np.linalg.norm(grads, axis=1) / np.linalg.norm(grads[0]), rtol=1e-5)
    # A population whose gradient has all but vanished (‖g‖ / P of the order of the original's
    # guard ε = 1e-8): ε bounds the step, and an all-zero gradient stays zero.
    tiny = np.full((2, 4), 4e-8 / np.sqrt(8.0), np.float32)  # ‖g‖ / P = 1e-8 = ε
    np.testing.assert_allclose(np.asarray(dvd_es.normalize_gradients(None, jnp.asarray(tiny))),
                               numpy_dvd_normalized(tiny), rtol=1e-4)
    zero = np.asarray(dvd_es.normalize_gradients(None, jnp.zeros((2, 4))))
    assert np.all(zero == 0.0)


def test_dvd_es_reproduction_steps_along_the_normalised_population_gradient():
    """One generation under plain SGD (lr 1): θ' − θ is the step direction, so DvD-ES's
    equals the normalised one of the same generation without the normalisation."""
    import dataclasses

    import optax

    from edocs_jax.loop import reproduce, warm_up
    from edocs_jax.program import build

    config = e.Config(
        algo="dvd_es", num_selected=3, archive_size=6, novelty_k=2, num_pairs=4, generations_per_iteration=1,
        num_generations=3, episode_length=8, hidden_sizes=(4,), normalize_observations=False, quiet=True,
    )
    ctx, algorithm = build(config)
    ctx = dataclasses.replace(ctx, optimizer=optax.sgd(1.0))
    state = warm_up(ctx, algorithm, jax.random.key(0))
    selection = algorithm.select(ctx, state, jax.random.key(1))
    selection = selection.replace(opt_state=jax.vmap(ctx.optimizer.init)(selection.params))
    theta = np.asarray(selection.params, np.float64)

    def step(algorithm):
        params = reproduce(ctx, algorithm, state, selection, jax.random.key(2))[0]
        return np.asarray(params, np.float64) - theta

    raw = step(algorithm._replace(scale_gradients=None))
    assert np.linalg.norm(raw) > 0
    np.testing.assert_allclose(step(algorithm), numpy_dvd_normalized(raw), rtol=1e-3, atol=1e-5)


def test_dvd_bandit_rewards_an_arm_that_beats_the_recent_best():
    bandit = thompson.init(jnp.asarray([0.0, 0.5]), jnp.asarray(1.0))
    bandit = thompson.update(bandit, jnp.asarray(1), jnp.asarray(2.0))  # improved: 1
    bandit = thompson.update(bandit, jnp.asarray(0), jnp.asarray(1.5))  # below 2.0: 0
    a, b = thompson.posteriors(bandit)
    np.testing.assert_allclose(a, [1.0, 2.0])
    np.testing.assert_allclose(b, [2.0, 1.0])
    assert int(thompson.draw(thompson.init(jnp.asarray([0.0, 0.5]), 0.0), jax.random.key(0))) == 0


def test_the_thompson_bandit_changes_phase_at_the_documented_draws():
    """DvD-ES: the first draw takes the first arm, the next five are uniform whatever the
    posteriors say, then Thompson sampling (here, posteriors all but certain of arm 1)."""
    case = next(c for c in CASES if c[0] == "dvd_es")
    config, ctx, _, state, _, _ = probed(case)
    state = jax.tree.map(jnp.asarray, state)
    bandit = state.algo.bandit
    window = bandit.window_arms.shape[0]
    sure = bandit.replace(window_arms=jnp.ones((window,), jnp.int32), window_feedback=jnp.ones((window,)),
                          window_count=jnp.asarray(window, jnp.int32))
    algorithm = ALGORITHMS["dvd_es"]

    @jax.jit
    def arm_one_share(draws):
        s = state.replace(algo=state.algo.replace(bandit=sure.replace(draws=draws)))
        arms = jax.vmap(lambda key: algorithm.select(ctx, s, key).arms[0])(jax.random.split(jax.random.key(2), 400))
        return jnp.mean(arms == 1)

    draw = 0
    for phase, length in THOMPSON_PHASES:
        for d in ([draw, draw + length - 1] if length else [draw, draw + 10]):
            share = float(arm_one_share(jnp.asarray(d, jnp.int32)))
            if phase == "first_arm":
                assert share == 0.0, (phase, d)
            elif phase == "uniform":
                assert 0.4 < share < 0.6, (phase, d, share)
            else:
                assert share > 0.95, (phase, d, share)
        draw += length or 0


def dvd_state(draws=0, window=None):
    population = common.Population(jnp.arange(9.0).reshape(3, P), opt_states(3, 2), jnp.asarray([1.0, 2.0, 3.0]),
                                   jnp.asarray([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    bandit = thompson.init(jnp.asarray([0.0, 0.5]), jnp.asarray(2.0))
    bandit = bandit.replace(draws=jnp.asarray(draws, jnp.int32))
    if window is not None:
        arms, feedback = window
        n = len(arms)
        bandit = bandit.replace(window_arms=bandit.window_arms.at[:n].set(jnp.asarray(arms)),
                                window_feedback=bandit.window_feedback.at[:n].set(jnp.asarray(feedback)),
                                window_count=jnp.asarray(n, jnp.int32))
    return make_state(scene(), algo=dvd_es.DvDState(population, bandit))


def test_dvd_es_select_takes_every_agent_with_its_adam_state_and_one_arm():
    ctx = make_ctx(num_selected=3)
    selection = jax.jit(lambda s: dvd_es.select(ctx, s, jax.random.key(0)))(dvd_state())
    assert selection.indices.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(selection.params, np.arange(9.0).reshape(3, P))
    assert adam_counts(selection.opt_state).tolist() == [2, 2, 2]
    assert selection.arms.tolist() == [0, 0, 0]  # the first iteration takes the first arm
    np.testing.assert_array_equal(selection.lambdas, [0.0, 0.0, 0.0])
    # Past the random iterations, 40 successes of arm 1 and 10 failures of arm 0: Thompson
    # draws arm 1 (Beta(41, 1) against Beta(1, 11)).
    window = ([1] * 40 + [0] * 10, [1.0] * 40 + [0.0] * 10)
    state = dvd_state(draws=thompson.RANDOM_ITERATIONS + 1, window=window)
    select = jax.jit(lambda s, key: dvd_es.select(ctx, s, key))
    for seed in range(3):
        selection = select(state, jax.random.key(seed))
        assert selection.arms.tolist() == [1, 1, 1]
        np.testing.assert_array_equal(selection.lambdas, [0.5, 0.5, 0.5])


def test_dvd_es_update_replaces_every_agent_and_rewards_the_arm_by_the_new_mean():
    ctx = make_ctx(num_selected=3)
    state = dvd_state()
    population = state.algo.population
    selection = common.population_selection(population, jnp.arange(3), jnp.full((3,), 0.5), jnp.ones(3, jnp.int32))
    # Agent 2's offspring diverged: it keeps its parent, so the new mean is (9 + 0.5 + 3) / 3.
    children = scene_offspring(REPLACES_0, FILLS_2, DIVERGED)
    after = jax.jit(lambda s: tell(ctx, ALGORITHMS['dvd_es'], s, selection, children))(state)
    new = after.algo.population
    np.testing.assert_array_equal(new.params, [[100] * P, [101] * P, [6, 7, 8]])
    assert adam_counts(new.opt_state).tolist() == [7, 7, 2]
    np.testing.assert_array_equal(new.rewards, [9.0, 0.5, 3.0])
    np.testing.assert_allclose(new.descriptors, [[0.05, 0.0], [5.0, 5.0], [2.0, 2.0]])
    bandit = after.algo.bandit
    # 12.5 / 3 beats the initial mean 2: feedback 1 for arm 1, the one used.
    assert int(bandit.window_count) == 1 and int(bandit.draws) == 1
    assert int(bandit.window_arms[0]) == 1 and float(bandit.window_feedback[0]) == 1.0
    np.testing.assert_allclose(bandit.recent_rewards, [-np.inf, -np.inf, -np.inf, 2.0, 12.5 / 3], rtol=1e-6)
    assert_archive(after.archive, [(100.0, 9.0, [0.05, 0], 2), (10.0, 2.0, [1, 0], 1), (101.0, 0.5, [5, 5], 3), None])
    # A worse population: feedback 0.
    worse = scene_offspring((-1.0, [0.0, 0.0]), (-2.0, [1.0, 0.0]), (-3.0, [2.0, 2.0]))
    bandit = jax.jit(lambda s: tell(ctx, ALGORITHMS['dvd_es'], s, selection, worse))(state).algo.bandit
    assert float(bandit.window_feedback[0]) == 0.0 and int(bandit.window_arms[0]) == 1
