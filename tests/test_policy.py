"""Observation statistics and the policy network, against float64 NumPy references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax.envs import make
from edocs_jax.policy import OBS_CLIP, ObsStats, make_policy
from edocs_jax.rollout import run_episodes


def merge_batches(stats: ObsStats, batches: np.ndarray) -> ObsStats:
    """Merges each (m, d) batch as the rollout hands it over: sums of deviations from the frozen mean."""

    @jax.jit
    def merge(stats, batch):
        deviation = batch - stats.mean
        return stats.merge(deviation.sum(0), (deviation**2).sum(0), jnp.asarray(batch.shape[0], jnp.float32))

    for batch in batches:
        stats = merge(stats, jnp.asarray(batch, jnp.float32))
    return stats


def reference(batches: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std in float64 of all observations plus ObsStats.create's pseudo-observation."""
    data = batches.reshape(-1, d).astype(np.float64)
    count = data.shape[0] + 1
    mean = data.sum(0) / count
    # the pseudo-observation is 0 with a squared deviation of 1 about its own mean 0
    sq_dev = ((data - mean) ** 2).sum(0) + mean**2 + 1.0
    return mean, np.sqrt(sq_dev / count)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_merged_statistics_match_float64_over_many_batches(seed):
    rng = np.random.default_rng(seed)
    d = 5
    # Components whose mean dwarfs their spread (a torso height, a joint angle near its
    # limit), alongside unit-scale ones; batches drift so that the mean moves.
    centre = np.array([100.0, -3.0, 0.0, 0.55, 20.0])
    spread = np.array([0.01, 0.5, 1.0, 0.003, 2.0])
    batches = centre + spread * rng.standard_normal((200, 64, d)) + np.linspace(0, 1, 200)[:, None, None] * spread
    stats = merge_batches(ObsStats.create(d), batches)
    mean, std = reference(batches, d)
    assert float(stats.count) == batches.shape[0] * batches.shape[1] + 1
    np.testing.assert_allclose(np.asarray(stats.mean), mean, rtol=1e-6, atol=1e-6)
    got_mean, got_std = stats.mean_std(std_floor=0.0)
    np.testing.assert_allclose(np.asarray(got_std), std, rtol=1e-3)
    np.testing.assert_allclose(np.asarray(got_mean), mean, rtol=1e-6, atol=1e-6)
    # The raw-sum formula these statistics replace cannot resolve this spread in float32.
    flat = jnp.asarray(batches.reshape(-1, d), jnp.float32)
    naive_var = jnp.sum(flat**2, 0) / flat.shape[0] - (jnp.sum(flat, 0) / flat.shape[0]) ** 2
    naive_std = np.sqrt(np.maximum(np.asarray(naive_var), 0.0))
    assert abs(naive_std[0] - std[0]) / std[0] > 0.1


def test_std_floor_and_first_statistics():
    stats = ObsStats.create(3)
    mean, std = stats.mean_std()
    np.testing.assert_array_equal(mean, np.zeros(3))
    np.testing.assert_array_equal(std, np.ones(3))  # the pseudo-observation's unit variance
    constant = np.full((1, 1000, 3), 7.0)
    mean, std = merge_batches(stats, constant).mean_std(std_floor=0.05)
    np.testing.assert_allclose(mean, 7.0 * 1000 / 1001, rtol=1e-6)
    assert np.all(np.asarray(std) >= 0.05)


def test_rollout_statistics_equal_those_of_the_visited_observations():
    """run_episodes' sums, merged, give the mean and std of every live observation it saw."""
    env = make("point_maze")
    obs_size = int(jax.eval_shape(env.reset, jax.random.key(0)).obs.shape[-1])
    policy = make_policy(obs_size, env.action_size, (8,))
    params = jax.vmap(policy.init_flat)(jax.random.split(jax.random.key(0), 6))
    start = ObsStats.create(obs_size).merge(jnp.full(obs_size, 3.0), jnp.full(obs_size, 20.0), jnp.asarray(4.0))
    keys = jax.random.split(jax.random.key(1), 6)
    length = 30
    episodes = jax.jit(lambda p, k: run_episodes(env, policy, p, start, k, length))(params, keys)

    def visited(flat, key):  # the observations each step acts on, as run_episodes sees them
        reset_key, _ = jax.random.split(key)
        state = env.reset(reset_key)

        def step(carry, _):
            state, alive = carry
            nxt = env.step(state, policy.act(flat, state.obs, start))
            return (nxt, alive & (nxt.done == 0)), (state.obs, alive)

        return jax.lax.scan(step, (state, jnp.ones((), bool)), None, length=length)[1]

    obs, alive = jax.device_get(jax.jit(jax.vmap(visited))(params, keys))
    live = np.asarray(obs, np.float64)[np.asarray(alive)]
    assert float(episodes.obs_count) == live.shape[0]
    merged = start.merge(episodes.obs_dev_sum, episodes.obs_dev_sq_sum, episodes.obs_count)
    # reference: the 4 earlier observations enter only through their count, mean and spread
    n0, m0, s0 = 5.0, np.asarray(start.mean, np.float64), np.asarray(start.sq_dev, np.float64)
    count = n0 + live.shape[0]
    mean = (n0 * m0 + live.sum(0)) / count
    sq_dev = s0 + n0 * (m0 - mean) ** 2 + ((live - mean) ** 2).sum(0)
    np.testing.assert_allclose(np.asarray(merged.mean), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(merged.sq_dev), sq_dev, rtol=1e-4, atol=1e-5)


def test_policy_normalises_and_clips_observations():
    policy = make_policy(2, 1, ())
    flat = policy.init_flat(jax.random.key(0))
    stats = ObsStats(jnp.asarray(10.0), jnp.array([1.0, -2.0]), jnp.array([40.0, 0.1]))
    obs = jnp.array([3.0, 100.0])
    mean, std = stats.mean_std()
    np.testing.assert_allclose(std, [2.0, 0.1], rtol=1e-6)
    # No hidden layers: the network is tanh(W x + b) of the normalised, clipped x.
    normalised = np.clip((np.array([3.0, 100.0]) - [1.0, -2.0]) / [2.0, 0.1], -OBS_CLIP, OBS_CLIP)
    assert normalised[1] == OBS_CLIP
    kernel, bias = np.asarray(flat[1:3]).reshape(2, 1), np.asarray(flat[:1])
    np.testing.assert_allclose(policy.act(flat, obs, stats), np.tanh(normalised @ kernel + bias), rtol=1e-5)
