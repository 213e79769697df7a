"""Every registered algorithm and every ablation runs in the shared loop on point_maze.

Tiny configs (a few pairs, 8-step episodes, a 6-slot archive): the K-parent algorithms
run two iterations, the one-parent ones (Vanilla ES, NSR-ES) K times as many, as the
sample-fair budget gives (paper §4). Each case costs a compilation (seconds on a CPU), so
the fixed-λ ablation shares a case with one of the clusterings (the two are independent
switches), and the vmapped-seeds test reuses a single run of the parametrized test.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import edocs_jax as e
from edocs_jax import envs
from edocs_jax.api import train_seeds
from edocs_jax.selection import ALGORITHMS

TINY = dict(
    env="point_maze",
    num_generations=6,  # in all: 2 iterations of K = 3 parents, 6 of one
    generations_per_iteration=1,
    num_selected=3,
    archive_size=6,
    novelty_k=2,
    num_pairs=2,
    episode_length=8,
    hidden_sizes=(4,),
    kmeans_steps=3,
    kmeans_restarts=1,
    log_every=2,
    quiet=True,
)

CASES = [(name, {}) for name in sorted(ALGORITHMS)] + [
    ("edocs", {"clustering": "ward", "fixed_lambda": 0.5}),
    ("edocs", {"clustering": "spectral"}),
    ("edocs", {"clustering": "birch"}),
]


@functools.cache
def run(config: e.Config) -> e.TrainResult:
    return e.train(config)


def _id(case):
    name, options = case
    return name + "".join(f"-{k}={v}" for k, v in options.items())


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_runs_with_finite_metrics_of_the_right_shape(case):
    name, options = case
    config = e.Config(algo=name, **TINY, **options)
    result = run(config)
    m = result.metrics
    k = config.num_selected
    parents = ALGORITHMS[name].num_parents(config)
    iterations = 2 * k // parents
    assert m["iteration"].tolist() == list(range(1, iterations + 1))
    for key in ("best_reward", "mean_reward", "archive_size", "env_steps", "nonfinite_episodes"):
        assert m[key].shape == (iterations,), key
        assert np.all(np.isfinite(m[key])), key
    for key in ("lambdas", "selected", "offspring_rewards"):
        assert m[key].shape == (iterations, parents), key
        assert np.all(np.isfinite(m[key])), key
    assert np.all((m["lambdas"] >= 0) & (m["lambdas"] <= 1))
    assert np.all((m["selected"] >= 0) & (m["selected"] < config.archive_size))
    assert np.all(m["archive_size"] >= 1)
    assert np.all(np.diff(m["env_steps"]) > 0)
    # Sample-fair: every algorithm spends the same env steps (no early termination here).
    episode = config.episode_length
    slots = config.total_generations // config.generations_per_iteration  # policies reproduced
    per_slot = config.generations_per_iteration * 2 * config.num_pairs * episode + episode
    assert m["env_steps"][-1] == config.archive_size * episode + slots * per_slot
    assert np.isfinite(m["archive_min_goal_distance"]).all()
    if "fixed_lambda" in options:
        assert np.all(m["lambdas"] == options["fixed_lambda"])
    valid = result.archive.valid
    assert np.all(np.isfinite(result.archive.rewards[valid]))


def test_ablations_are_rejected_for_algorithms_that_ignore_them():
    with pytest.raises(ValueError, match="fixed_lambda.*does not use it"):
        e.Config(algo="nsr_es", fixed_lambda=0.5)
    with pytest.raises(ValueError, match="clustering.*does not use it"):
        e.Config(algo="qd_rl", clustering="ward")
    with pytest.raises(ValueError, match="fixed_lambda"):
        e.Config(fixed_lambda=1.5)
    with pytest.raises(ValueError, match="clustering.*kmeans"):
        e.Config(clustering="dbscan")
    e.Config(algo="edo_dos_det", fixed_lambda=0.0)


def test_grid_algorithms_explain_what_they_need():
    with pytest.raises(ValueError, match="me_es needs a grid"):
        e.train(e.Config(algo="me_es", behavior="action", insert_threshold=0.05, **TINY))
    env = envs.make("point_maze")
    env.descriptor_bounds = None  # an env without the optional attribute
    with pytest.raises(ValueError, match="cvt_es .* needs its bounds"):
        e.train(e.Config(algo="cvt_es", **TINY), env=env)


def test_vmapped_seeds_match_single_runs():
    config = e.Config(algo="nsr_es", **TINY)
    batch = train_seeds(config, (0, 5))
    single = run(config)  # seed 0, shared with the parametrized case
    assert batch.metrics["best_reward"].shape == (2, 6)
    for key in ("best_reward", "mean_reward", "env_steps", "offspring_rewards", "selected", "lambdas"):
        np.testing.assert_allclose(batch.metrics[key][0], single.metrics[key], rtol=1e-5, atol=1e-5, err_msg=key)
    np.testing.assert_allclose(batch.run(0).archive.params, single.archive.params, rtol=1e-5, atol=1e-5)
    assert not np.allclose(batch.metrics["offspring_rewards"][0], batch.metrics["offspring_rewards"][1])
