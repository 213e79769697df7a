"""The tiny point-maze runs shared by the tests over every algorithm.

Tiny configs (a few pairs, 8-step episodes, a 6-slot archive): the K-parent algorithms run two
iterations, the one-parent ones (Vanilla ES, NSR-ES) K times as many, as the sample-fair budget
gives (paper §4). Each case costs a compilation (seconds on a CPU), so the fixed-λ ablation
shares a case with one of the clusterings (the two are independent switches), and :func:`run`
caches each config's result for every test of the session's process that asks for it.
"""

from __future__ import annotations

import functools

import numpy as np

import edocs_jax as e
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


def case_id(case) -> str:
    name, options = case
    return name + "".join(f"-{k}={v}" for k, v in options.items())


IDS = [case_id(c) for c in CASES]


def check_finite_metrics(case) -> None:
    """The run of ``case`` (an algorithm and its options on :data:`TINY`): metrics of the right
    shape, finite, in range, and the sample-fair env steps."""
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
