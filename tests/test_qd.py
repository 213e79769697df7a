"""Coverage, QD-score and reached_goal (edocs_jax.qd) against NumPy, and the metrics a run reports:
the QD figures every iteration, and EDO-CS's cluster labels over the archive its selection saw."""

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax import Config, envs, qd
from edocs_jax.envs.base import check_contract

BOUNDS = ((-1.0, -1.0), (1.0, 1.0))


def numpy_grid_metrics(descriptors, rewards, valid, bounds, cells, floor):
    """QDax's repertoire figures, written out: every valid policy goes to the cell of a
    row-major grid that holds it (clipped into the edge cells), each cell keeps its best."""
    low, high = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    best = {}
    for x, r, ok in zip(np.asarray(descriptors, float), np.asarray(rewards, float), valid, strict=True):
        if not ok or not np.isfinite(r) or not np.all(np.isfinite(x)):
            continue
        cell = tuple(min(max(int(np.floor((x[i] - low[i]) / (high[i] - low[i]) * cells[i])), 0), cells[i] - 1)
                     for i in range(len(cells)))
        best[cell] = max(best.get(cell, -np.inf), r)
    return 100.0 * len(best) / np.prod(cells), sum(r - floor for r in best.values())


def test_hand_cases():
    # A 2 x 2 grid over [-1, 1]^2: two policies share the lower-left cell (the better, 3, counts),
    # one is alone upper-right, one is invalid, one lies outside the bounds (the lower-right
    # edge cell holds it).
    descriptors = jnp.array([[-0.5, -0.5], [-0.9, -0.1], [0.5, 0.5], [0.5, -0.5], [7.0, -3.0]])
    rewards = jnp.array([1.0, 3.0, 2.0, 100.0, -1.0])
    valid = jnp.array([True, True, True, False, True])
    out = qd.grid_metrics(descriptors, rewards, valid, BOUNDS, (2, 2), -2.0)
    assert float(out["coverage"]) == pytest.approx(75.0)  # 3 of 4 cells
    assert float(out["qd_score"]) == pytest.approx((3 + 2) + (2 + 2) + (-1 + 2))
    # The cells, row-major: (x cell, y cell) -> 2·x + y.
    cells = qd.grid_cells(descriptors, BOUNDS[0], BOUNDS[1], (2, 2))
    np.testing.assert_array_equal(np.asarray(cells), [0, 0, 3, 2, 2])
    # An empty archive covers nothing and scores nothing; a NaN reward or an infinite
    # behaviour has no cell.
    empty = qd.grid_metrics(descriptors, rewards, jnp.zeros(5, bool), BOUNDS, (2, 2), -2.0)
    assert float(empty["coverage"]) == 0.0 and float(empty["qd_score"]) == 0.0
    broken = qd.grid_metrics(
        jnp.array([[0.5, 0.5], [jnp.inf, 0.0]]), jnp.array([jnp.nan, 1.0]), jnp.array([True, True]), BOUNDS, (2, 2), 0.0
    )
    assert float(broken["coverage"]) == 0.0 and float(broken["qd_score"]) == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_archives_against_numpy(seed):
    rng = np.random.default_rng(seed)
    cells = ((20, 20), (7, 3), (160, 1))[seed]
    bounds = ((-10.0, -15.0), (20.0, 15.0))
    n = 40
    # Clustered behaviours, so that cells hold several policies; some outside the bounds.
    centres = rng.uniform(-14, 24, size=(6, 2))
    descriptors = centres[rng.integers(0, 6, n)] + rng.normal(0, 1.5, size=(n, 2))
    rewards = rng.normal(-5000, 2000, n)
    rewards[rng.integers(0, n, 3)] = np.nan
    valid = rng.uniform(size=n) < 0.8
    floor = -13_300.0
    coverage, score = numpy_grid_metrics(descriptors, rewards, valid, bounds, cells, floor)
    out = jax.jit(qd.grid_metrics, static_argnums=(3, 4, 5))(
        jnp.asarray(descriptors, jnp.float32), jnp.asarray(rewards, jnp.float32), jnp.asarray(valid), bounds, cells,
        floor,
    )
    assert float(out["coverage"]) == pytest.approx(coverage, rel=1e-6)
    assert float(out["qd_score"]) == pytest.approx(score, rel=1e-5)
    assert 0 < coverage < 100


def test_reached_goal():
    out = qd.reached_goal(jnp.array([0.2, 0.99, 1.0, 7.0, jnp.nan]), 1.0)
    np.testing.assert_array_equal(np.asarray(out), [1.0, 1.0, 0.0, 0.0, np.nan])


def test_the_tasks_state_their_grid_floor_and_goal():
    spec = envs.task_spec(envs.make("point_maze"))
    assert (spec.qd_grid, spec.reward_floor, spec.goal_radius) == ((20, 20), -1.0, 0.25)
    spec = envs.task_spec(envs.make("four_peaks"))
    assert (spec.qd_grid, spec.reward_floor, spec.goal_radius) == ((20, 20), 0.0, None)
    # AntWall's facts are class attributes: read without building the MJX model.
    from edocs_jax.envs.antwall import AntWall

    assert (AntWall.qd_grid, AntWall.reward_floor, AntWall.goal_radius) == ((60, 60), -13_300.0, 1.0)


class Pointlike:
    """point_maze with task attributes replaced, for the contract's checks."""

    def __init__(self, **attributes):
        self.inner = envs.make("point_maze")
        self.__dict__.update(attributes)

    def __getattr__(self, name):
        return getattr(self.inner, name)


@pytest.mark.parametrize(
    "attributes, message",
    [
        ({"qd_grid": (20,)}, "expected 2 cell counts"),
        ({"qd_grid": (20, 0)}, "expected 2 cell counts"),
        ({"reward_floor": None}, "set both"),
        ({"reward_floor": float("nan")}, "finite number"),
        ({"goal_radius": -1.0}, "finite distance > 0"),
        ({"eval_metrics": ()}, "needs an eval metric named 'goal_distance'"),
    ],
)
def test_bad_task_attributes_are_one_clear_line(attributes, message):
    with pytest.raises(ValueError, match=message):
        check_contract(Pointlike(**attributes))


TINY = dict(env="point_maze", num_generations=60, generations_per_iteration=5, num_pairs=8, archive_size=8,
            novelty_k=3, num_selected=3, episode_length=20, hidden_sizes=(8,), log_every=2, quiet=True)


@pytest.fixture(scope="module")
def edocs_steps():
    """EDO-CS on the point maze, iteration by iteration from the warm-up: (archive before,
    metrics row, archive after) of each of 4 iterations."""
    from edocs_jax.loop import iteration, warm_up
    from edocs_jax.program import build

    ctx, algorithm = build(Config(**TINY))
    step = jax.jit(lambda s: iteration(ctx, algorithm, s))
    state = jax.jit(lambda key: warm_up(ctx, algorithm, key))(jax.random.key(0))
    steps = []
    for _ in range(4):
        before = jax.device_get(state.archive)
        state, row = step(state)
        steps.append((before, jax.device_get(row), jax.device_get(state.archive)))
    return steps


def test_every_iteration_reports_the_qd_figures_of_its_archive(edocs_steps):
    """Each row's figures, against NumPy on the archive after that iteration's update."""
    for _, row, archive in edocs_steps:
        coverage, score = numpy_grid_metrics(
            archive.descriptors, archive.rewards, archive.valid, BOUNDS, (20, 20), -1.0
        )
        assert float(row["coverage"]) == pytest.approx(coverage) and float(row["qd_score"]) == pytest.approx(score)
        best = np.argmax(np.where(archive.valid, archive.rewards, -np.inf))
        assert float(row["reached_goal"]) == float(archive.extras[best, 0] < 0.25)  # extras[:, 0]: goal_distance


def numpy_lloyd_fixpoint(descriptors, labels):
    """Whether every labelled point is nearest to the mean of its own cluster (a converged K-means)."""
    points, labels = np.asarray(descriptors, float), np.asarray(labels)
    used = sorted(set(labels[labels >= 0].tolist()))
    means = np.stack([points[labels == c].mean(0) for c in used])
    nearest = np.asarray(used)[np.argmin(((points[:, None] - means[None]) ** 2).sum(-1), 1)]
    return bool(np.all(nearest[labels >= 0] == labels[labels >= 0]))


def test_edocs_reports_the_clusters_its_selection_used(edocs_steps):
    """``cluster_labels`` labels the archive before the iteration's update (-1 on its empty
    slots), is a converged K-means of those behaviours, and the parents came from it: the
    best policy first, then one from each of other clusters. An algorithm that does not
    cluster reports none."""
    from edocs_jax.loop import warm_up
    from edocs_jax.program import build

    for before, row, _ in edocs_steps:
        labels, selected = np.asarray(row["cluster_labels"]), np.asarray(row["selected"])
        assert labels.shape == (TINY["archive_size"],)
        np.testing.assert_array_equal(labels < 0, ~before.valid)
        assert numpy_lloyd_fixpoint(before.descriptors[before.valid], labels[before.valid])
        best = np.argmax(np.where(before.valid, before.rewards, -np.inf))
        assert selected[0] == best
        others = [labels[i] for i in selected[1:] if labels[i] != labels[best]]
        assert len(set(others)) == len(others)  # one parent per other cluster
    ctx, algorithm = build(Config(**{**TINY, "algo": "cvt_es"}))
    state = jax.eval_shape(lambda key: warm_up(ctx, algorithm, key), jax.random.key(0))
    assert jax.eval_shape(lambda s: algorithm.select(ctx, s, jax.random.key(1)), state).labels is None


def test_grid_cells_are_row_major():
    cells = (3, 4, 2)
    low, high = (0.0, 0.0, 0.0), (3.0, 4.0, 2.0)
    points = np.array(list(itertools.product(range(3), range(4), range(2))), float) + 0.5
    np.testing.assert_array_equal(np.asarray(qd.grid_cells(jnp.asarray(points), low, high, cells)), np.arange(24))


@pytest.mark.slow  # CI runs it (.ci/run)
def test_figure_4_snapshots_hold_the_clusters_the_run_itself_used(tmp_path):
    """experiments/paper/running.py labels each EDO-CS snapshot with the clusters that the next
    iteration's selection gave exactly that archive, across a stop and a resume; the last
    snapshot, after which no selection ran, has none."""
    import sys
    import time
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from experiments import paper

    overrides = dict(num_generations=24, generations_per_iteration=2, num_selected=2, archive_size=6, novelty_k=2,
                     num_pairs=3, episode_length=10, hidden_sizes=(4,))
    entry, seeds = paper.Entry("point_maze", "edocs", figure="test"), (3, 4)
    assert not paper.run_entry(entry, time.monotonic(), seeds, tmp_path, overrides)  # stops after a chunk
    assert paper.run_entry(entry, time.monotonic() + 3600, seeds, tmp_path, overrides)
    snapshots = json.loads(paper.result_path(entry, tmp_path).read_text())["snapshots"]
    assert [s["iteration"] for s in snapshots] == [1, 2, 3, 4, 5, 6] and "labels" not in snapshots[-1]
    for snapshot in snapshots[:-1]:
        labels = np.asarray(snapshot["labels"])
        valid, descriptors = np.asarray(snapshot["valid"], bool), np.asarray(snapshot["descriptors"], float)
        assert labels.shape == valid.shape == (2, 6)
        for seed in range(2):
            np.testing.assert_array_equal(labels[seed] < 0, ~valid[seed])
            kept = valid[seed]
            assert numpy_lloyd_fixpoint(descriptors[seed][kept], labels[seed][kept]), snapshot["iteration"]


def test_the_grid_figures_are_of_the_final_state_behavior_only():
    """The grid divides the final positions' bounds: a run of the action characterization on a
    task with a grid reports no coverage or QD-score (its goal still counts)."""
    from edocs_jax.containers.archive import init
    from edocs_jax.loop import quality_diversity

    spec = envs.task_spec(envs.make("point_maze"))
    archive = init(4, 3, 40, len(spec.eval_metrics))
    assert set(quality_diversity(spec, archive, "action")) == {"reached_goal"}
    assert set(quality_diversity(spec, init(4, 3, 2, len(spec.eval_metrics)), "final_state")) == {
        "coverage", "qd_score", "reached_goal"}
