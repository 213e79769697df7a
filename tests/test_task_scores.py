"""The task's scores two ways (envs.base.EpisodeMetric): the extreme over the whole archive
(``archive_<r>_<score>``) and the score of the highest-reward policy (``best_policy_<score>``),
on an archive where the two disagree; and the older checkpoints' names."""

import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax import checkpoint, envs
from edocs_jax.containers import archive as archive_lib
from edocs_jax.envs.base import EpisodeMetric
from edocs_jax.loop import task_scores

POINT_MAZE_SCORES = envs.task_spec(envs.make("point_maze")).eval_metrics  # goal_distance, reached_goal, past_wall


def archive_of(rewards, extras, valid):
    n = len(rewards)
    return archive_lib.Archive(
        params=jnp.zeros((n, 1)),
        rewards=jnp.asarray(rewards, jnp.float32),
        descriptors=jnp.zeros((n, 2)),
        extras=jnp.asarray(extras, jnp.float32),
        valid=jnp.asarray(valid),
        order=jnp.arange(n, dtype=jnp.int32),
        next_order=jnp.asarray(n, jnp.int32),
    )


def test_the_best_policy_and_the_archive_extreme_are_told_apart():
    # slot 0: high reward, far from the goal, in front of the wall;
    # slot 1: low reward, close, past the wall; slot 2: empty (its numbers must not count);
    # slot 3: a NaN reward (passed over for the best policy, as best_reward passes it over).
    rewards = [5.0, 1.0, 100.0, np.nan]
    extras = [[9.0, 0.0, 0.0], [0.5, 1.0, 1.0], [0.0, 1.0, 1.0], [7.0, 0.0, 0.0]]
    scores = task_scores(archive_of(rewards, extras, [True, True, False, True]), POINT_MAZE_SCORES)
    assert {k: float(v) for k, v in scores.items()} == {
        "archive_min_goal_distance": 0.5,
        "archive_any_reached_goal": 1.0,
        "archive_any_past_wall": 1.0,
        "best_policy_goal_distance": 9.0,
        "best_policy_reached_goal": 0.0,
        "best_policy_past_wall": 0.0,
    }


def test_a_max_score_and_ties_go_to_the_lowest_slot():
    metrics = (EpisodeMetric("fwd", "fwd", archive="max"), EpisodeMetric("bwd", "bwd", archive="max"))
    scores = task_scores(archive_of([2.0, 3.0, 3.0], [[1.0, 8.0], [4.0, 2.0], [6.0, 0.0]], [True] * 3), metrics)
    assert float(scores["archive_max_fwd"]) == 6.0 and float(scores["archive_max_bwd"]) == 8.0
    assert float(scores["best_policy_fwd"]) == 4.0 and float(scores["best_policy_bwd"]) == 2.0


def test_a_score_with_an_unknown_reduction_is_refused():
    with pytest.raises(ValueError, match="archive='mean' is invalid; use 'max', 'min' or 'any'"):
        EpisodeMetric("x", "x", archive="mean")
    with pytest.raises(ValueError, match="episode='last' is invalid"):
        EpisodeMetric("x", "x", episode="last")


def test_older_checkpoint_names_map_to_the_archive_extremes():
    wanted = {"best_reward", "archive_min_goal_distance", "best_policy_goal_distance", "archive_any_past_wall",
              "best_policy_past_wall"}
    old = {"best_reward", "best_goal_distance", "best_past_wall"}
    sources, unrecorded = checkpoint.metric_sources(wanted, old)
    assert sources == {"best_reward": "best_reward", "archive_min_goal_distance": "best_goal_distance",
                       "archive_any_past_wall": "best_past_wall"}
    assert unrecorded == {"best_policy_goal_distance", "best_policy_past_wall"}
    # A checkpoint of today's names reads each under its own; a metric it lacks is left out.
    assert checkpoint.metric_sources(wanted, wanted) == ({k: k for k in wanted}, set())
    assert checkpoint.metric_sources({"best_reward", "archive_max_fwd"}, {"best_reward"}) == (
        {"best_reward": "best_reward"}, set())
    # The bundled tasks' old names (for reading old histories without the env) agree.
    for spec_env in ("point_maze", "antwall", "halfcheetah_fwdbwd"):
        for metric in envs.task_spec(envs.make(spec_env)).eval_metrics:
            assert checkpoint.LEGACY_ARCHIVE_NAMES[metric.legacy_name] == metric.archive_name
