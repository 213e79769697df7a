"""The loop (``edocs_jax.loop``) around every algorithm: the warm-up (Algorithm 1, lines 1-5),
the action characterization's states, the count of non-finite episodes, when the diversity is
computed, and one instrumented iteration whose rollouts are recorded: evaluation episodes and
the observation normaliser's order."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import edocs_jax as e
from edocs_jax import Config, envs, loop
from edocs_jax.loop import draw_behavior_states, warm_up
from edocs_jax.program import build
from edocs_jax.selection import common
from tests.tiny import TINY


@pytest.fixture(scope="module")
def warm_ups():
    """The warm-up of one seed under a threshold so small that every random policy is novel,
    and one so large that none is: the same l = 6 policies, evaluated alike."""
    from edocs_jax.program import build

    def run(threshold):
        config = Config(num_selected=2, archive_size=6, generations_per_iteration=2, num_generations=8,
                        episode_length=10, hidden_sizes=(4,), novelty_k=2, insert_threshold=threshold, quiet=True)
        ctx, algorithm = build(config)
        return jax.jit(lambda key: warm_up(ctx, algorithm, key))(jax.random.key(3))

    return run(1e-9), run(1e9)


def test_the_warm_up_adds_its_l_policies_by_the_archives_insertion_rule(warm_ups):
    every, one = warm_ups
    # All novel: policy j in slot j, order j.
    assert np.asarray(every.archive.valid).all()
    np.testing.assert_array_equal(every.archive.order, np.arange(6))
    rewards = np.asarray(every.archive.rewards)
    assert len(np.unique(np.asarray(every.archive.descriptors), axis=0)) == 6
    # None novel: each policy is compared with the one archived and kept if better, so the
    # archive holds one policy, the best of the l, and each new best took a new order.
    assert np.asarray(one.archive.valid).tolist() == [True] + [False] * 5
    best = int(np.argmax(rewards))
    assert float(one.archive.rewards[0]) == rewards[best]
    np.testing.assert_array_equal(one.archive.params[0], every.archive.params[best])
    records = sum(rewards[j] > rewards[:j].max(initial=-np.inf) for j in range(6))
    assert int(one.archive.next_order) == records


def test_the_action_characterizations_states_are_drawn_without_replacement_while_samples_last():
    samples = jnp.arange(25 * 3, dtype=jnp.float32).reshape(25, 3)
    for seed in range(3):
        states = np.asarray(draw_behavior_states(jax.random.key(seed), samples, 20))
        rows = states[:, 0] // 3
        assert states.shape == (20, 3) and np.all(states == np.asarray(samples)[rows.astype(int)])
        assert len(set(rows.tolist())) == 20  # no sample twice
    # Fewer samples than states: each sample may count more than once.
    states = np.asarray(draw_behavior_states(jax.random.key(0), samples[:4], 20))
    assert states.shape == (20, 3) and set((states[:, 0] // 3).astype(int).tolist()) <= {0, 1, 2, 3}


class EveryEpisodeGoesWrong:
    """point_maze whose reward is NaN at the first step of every episode."""

    def __init__(self):
        from edocs_jax import envs

        self.inner = envs.make("point_maze")

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, state, action):
        nxt = self.inner.step(state, action)
        return nxt.replace(reward=jnp.where(state.obs[0] == state.obs[0], jnp.nan, nxt.reward))


def test_the_state_counts_every_non_finite_episode_of_the_warm_up_and_of_each_iteration():
    """Every episode goes wrong, so the count is the episodes run, counted by hand: the warm-up's
    l = 6, then per iteration K = 2 parents × T' = 2 generations × 2n = 8 perturbations, and
    K evaluation episodes: 34. Started from an earlier count of 5, the counts add up."""
    from edocs_jax.loop import iteration
    from edocs_jax.program import build

    config = Config(num_selected=2, archive_size=6, generations_per_iteration=2, num_generations=8, num_pairs=4,
                    episode_length=10, hidden_sizes=(4,), novelty_k=2, quiet=True)
    ctx, algorithm = build(config, EveryEpisodeGoesWrong())
    state = jax.jit(lambda key: warm_up(ctx, algorithm, key))(jax.random.key(0))
    assert int(state.nonfinite) == 6
    step = jax.jit(lambda s: iteration(ctx, algorithm, s)[0])
    state = step(state.replace(nonfinite=jnp.asarray(5, jnp.int32)))
    assert int(state.nonfinite) == 5 + 34
    assert int(step(state).nonfinite) == 5 + 2 * 34


def test_the_diversity_is_computed_only_in_generations_where_some_parent_weighs_it():
    """Div of Eq. (2) weighs nothing where every parent's λ is 0 (Vanilla ES, a λ = 0 run, ME-ES's
    exploit iterations): T' = 3 generations call it 3 times when one parent has λ > 0, never
    when none has. (That the fitness is the same either way: es.shape is finite, 0·finite = 0.)"""
    from edocs_jax.loop import novelty_diversity, reproduce
    from edocs_jax.program import build

    config = Config(num_selected=2, archive_size=6, generations_per_iteration=3, num_generations=12, num_pairs=4,
                    episode_length=10, hidden_sizes=(4,), novelty_k=2, quiet=True)
    ctx, algorithm = build(config)
    state = jax.jit(lambda key: warm_up(ctx, algorithm, key))(jax.random.key(0))
    calls = []

    def counted(ctx, state, selection, descriptors):
        jax.debug.callback(lambda: calls.append(1))
        return novelty_diversity(ctx, state, selection, descriptors)

    counting = algorithm._replace(diversity=counted)

    @jax.jit
    def run(lambdas):
        selection = common.archive_selection(ctx, state.archive, jnp.asarray([0, 1]), lambdas)
        return reproduce(ctx, counting, state, selection, jax.random.key(1))

    jax.block_until_ready(run(jnp.asarray([0.0, 0.0])))
    jax.effects_barrier()
    assert calls == []
    jax.block_until_ready(run(jnp.asarray([0.0, 0.5])))
    jax.effects_barrier()
    assert len(calls) == 3


def fields(stats) -> dict[str, np.ndarray]:
    return {"count": np.asarray(stats.count), "mean": np.asarray(stats.mean), "sq_dev": np.asarray(stats.sq_dev)}


def numpy_stats(calls) -> tuple[float, np.ndarray, np.ndarray]:
    """(count, mean, sum of squared deviations) of the fresh statistics' pseudo-observation
    (0, unit variance) and every observation of ``calls``, from plain sums in float64."""
    count, total, squares = 1.0, np.zeros_like(calls[0]["mean"], np.float64), np.ones_like(calls[0]["mean"], np.float64)
    for call in calls:
        mean, c = call["mean"].astype(np.float64), float(call["obs_count"])
        s1, s2 = call["obs_dev_sum"].astype(np.float64), call["obs_dev_sq_sum"].astype(np.float64)
        count += c
        total += s1 + c * mean
        squares += s2 + 2 * mean * s1 + c * mean**2
    mean = total / count
    return count, mean, squares - count * mean**2


@pytest.fixture(scope="module")
def recorded_iteration():
    """DvD-ES (its offspring become population rows 0..K-1) with 3 evaluation episodes on a
    point maze whose starts spread widely, every rollout recorded: the warm-up, one iteration."""
    config = e.Config(algo="dvd_es", **{**TINY, "eval_episodes": 3, "generations_per_iteration": 2,
                                        "num_generations": 12, "num_selected": 2})
    env = envs.make("point_maze")
    env.start_noise = 0.5  # a policy's episodes differ, so a mean differs from any one of them
    ctx, algorithm = build(config, env=env)
    calls = []
    real = loop.run_episodes

    def recorded(env, policy, params, stats, keys, *rest):
        episodes = real(env, policy, params, stats, keys, *rest)
        fields = dict(count=stats.count, mean=stats.mean, sq_dev=stats.sq_dev, params=params,
                      returns=episodes.returns, descriptors=episodes.descriptors, obs_dev_sum=episodes.obs_dev_sum,
                      obs_dev_sq_sum=episodes.obs_dev_sq_sum, obs_count=episodes.obs_count)
        jax.debug.callback(lambda f: calls.append(jax.tree.map(np.asarray, f)), fields, ordered=True)
        return episodes

    patch = pytest.MonkeyPatch()
    patch.setattr(loop, "run_episodes", recorded)
    try:
        warm = jax.jit(lambda key: loop.warm_up(ctx, algorithm, key))(jax.random.key(4))
        after, metrics = jax.jit(lambda s: loop.iteration(ctx, algorithm, s))(warm)
        jax.effects_barrier()
    finally:
        patch.undo()
    return config, jax.device_get(warm), jax.device_get(after), jax.device_get(metrics), calls


def test_a_policys_score_is_the_mean_of_its_own_evaluation_episodes(recorded_iteration):
    config, warm, after, metrics, calls = recorded_iteration
    e_ = config.eval_episodes
    assert len(calls) == 1 + config.generations_per_iteration + 1  # warm-up, T' generations, evaluation
    for call, population, rewards in ((calls[0], warm.algo.population, warm.algo.population.rewards),
                                      (calls[-1], after.algo.population, metrics["offspring_rewards"])):
        for i, params in enumerate(np.asarray(population.params)):
            own = np.flatnonzero((call["params"] == params).all(1))
            assert len(own) == e_, i
            assert np.ptp(call["returns"][own]) > 0  # the episodes differ
            assert float(rewards[i]) == pytest.approx(call["returns"][own].mean(), rel=1e-5)
            np.testing.assert_allclose(population.descriptors[i], call["descriptors"][own].mean(0), rtol=1e-5)


def test_the_observation_normaliser_is_updated_after_each_generations_rollouts_and_before_evaluation(
    recorded_iteration,
):
    """The warm-up's episodes run on fresh statistics and are merged; generation g's rollouts
    run on the statistics of every rollout before it; the offspring are evaluated on the
    statistics of all T' generations, and the evaluation's observations are not merged."""
    config, warm, after, _, calls = recorded_iteration
    generations = config.generations_per_iteration

    def assert_stats(stats, previous, what):
        count, mean, sq_dev = numpy_stats(previous)
        assert float(stats["count"]) == pytest.approx(count), what
        np.testing.assert_allclose(stats["mean"], mean, rtol=1e-4, atol=1e-6, err_msg=what)
        np.testing.assert_allclose(stats["sq_dev"], sq_dev, rtol=1e-3, atol=1e-4, err_msg=what)

    assert float(calls[0]["count"]) == 1.0 and not calls[0]["mean"].any()  # fresh
    assert_stats(fields(warm.obs_stats), calls[:1], "after the warm-up")
    for g in range(generations):
        assert_stats(calls[1 + g], calls[: 1 + g], f"generation {g}'s rollouts")
    assert_stats(calls[-1], calls[: 1 + generations], "the evaluation")
    assert_stats(fields(after.obs_stats), calls[: 1 + generations], "the state after the iteration")
