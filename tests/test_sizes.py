"""What a run counts and holds, checked before anything is built: edocs_jax.sizes against
sizes counted by hand."""

from __future__ import annotations

import jax
import pytest

from edocs_jax import Config, envs, sizes
from edocs_jax.policy import count_params, make_policy


@pytest.mark.parametrize("hidden", [(), (8,), (32, 32), (5, 7, 3)])
def test_count_params_is_the_mlps_weights_and_biases_and_make_policys(hidden):
    layers = (17, *hidden, 6)
    by_hand = sum(a * b + b for a, b in zip(layers, layers[1:]))
    assert count_params(17, 6, hidden) == by_hand == make_policy(17, 6, hidden).num_params


def test_count_params_allocates_nothing_for_a_network_too_large_to_make():
    assert count_params(2, 2, (100_000, 100_000)) == 2 * 100_000 + 100_000 + 100_000**2 + 100_000 + 100_000 * 2 + 2


def test_memory_parts_by_hand():
    config = Config(num_selected=3, num_pairs=8, archive_size=20, eval_episodes=2, num_generations=60,
                    generations_per_iteration=5, novelty_k=3)
    parts = sizes.memory_parts(config, num_params=100, num_parents=3, env_state_bytes=64, num_seeds=2, num_devices=1)
    assert parts == {"archive": 2 * 20 * 100 * 4, "noise": 2 * 3 * 8 * 100 * 4, "env states": 2 * 48 * 64}
    # The warm-up's l·e = 40 episodes are narrower than the 3·2·8 = 48 perturbation rollouts; at
    # l·e = 60 they are the widest batch. Over four devices the rollouts' parts are split.
    parts = sizes.memory_parts(config.replace(archive_size=30), 100, 3, 64, 1, 4)
    assert parts == {"archive": 30 * 100 * 4, "noise": 3 * 8 * 100 * 4 // 4, "env states": 60 * 64 // 4}


def test_the_state_bytes_of_the_point_maze_are_its_arrays():
    state = jax.eval_shape(envs.make("point_maze").reset, jax.random.key(0))
    by_hand = sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree.leaves(state))
    assert sizes.state_bytes(state) == by_hand > 0


def test_a_run_over_the_device_memory_is_refused_naming_the_parts(monkeypatch):
    monkeypatch.setattr(sizes, "device_memory", lambda device: (10**6, "a test device"))
    config = Config(num_selected=3, num_pairs=8, archive_size=8, novelty_k=3, num_generations=60,
                    generations_per_iteration=5, episode_length=20, hidden_sizes=(1000, 1000))
    params = count_params(2, 2, (1000, 1000))  # 1 006 002
    with pytest.raises(sizes.RunTooLarge) as refused:
        sizes.check_run_fits(config, params, 3, env_state_bytes=100)
    message = str(refused.value)
    # archive 8·P·4 bytes, noise K·n·P·4 = 3·8·P·4, env states 48 rollouts of 100 bytes
    assert "the run would hold at least 129 MB on one device (archive 32.2 MB, noise 96.6 MB, env states " \
           "0.0048 MB" in message
    assert "1,006,002 parameters from hidden_sizes 1000 1000" in message and "more than the 1 MB of a test device" \
        in message
    sizes.check_run_fits(config, 1000, 3, env_state_bytes=100)  # 8·1000·4 + 3·8·1000·4 + 48·100 bytes fit


def test_one_iterations_env_steps_past_their_int32_count_are_refused():
    config = Config(num_pairs=25_000, episode_length=1000, num_generations=50, generations_per_iteration=10)
    steps = 5 * (10 * 2 * 25_000 + 1) * 1000  # 2 500 005 000 > 2**31 - 2**24 = 2 130 706 432
    assert sizes.iteration_steps(config, 5) == steps
    with pytest.raises(sizes.RunTooLarge, match=f"one iteration would play {steps:,} env steps"):
        sizes.check_run_fits(config, 10, 5, env_state_bytes=1)
    sizes.check_run_fits(config.replace(num_pairs=20_000), 10, 5, env_state_bytes=1)  # 2 000 005 000 steps
