"""QDax interop (edocs_jax.interop.qdax): our archives as QDax repertoires and back, QDax's own
coverage and QD-score of them against edocs_jax.qd's, the CQD score against a NumPy reference,
and experiments/bench/versus_qdax.py at a tiny size. Needs the qdax extra (skipped without it)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

qdax = pytest.importorskip("qdax")
pytestmark = pytest.mark.extras

from qdax.core.containers.mapelites_repertoire import (  # noqa: E402
    MapElitesRepertoire,
    compute_euclidean_centroids,
    get_cells_indices,
)
from qdax.utils.metrics import default_qd_metrics  # noqa: E402

from edocs_jax import Config, envs, qd, train  # noqa: E402
from edocs_jax.containers.archive import Archive  # noqa: E402
from edocs_jax.interop import qdax as bridge  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BOUNDS = ((-10.0, -15.0), (20.0, 15.0))
# (cells, archive slots): grids from coarse (every cell shared by several policies) to fine.
CASES = [((4, 3), 40), ((20, 20), 40), ((7, 1), 25), ((3, 4), 60)]


def random_archive(seed: int, l: int, d: int = 2, bounds=BOUNDS, extras: int = 2) -> Archive:
    """l slots: most valid, some empty, one NaN reward, descriptors partly outside the bounds."""
    rng = np.random.default_rng(seed)
    low, high = np.asarray(bounds[0]), np.asarray(bounds[1])
    span = high - low
    descriptors = rng.uniform(low - 0.1 * span, high + 0.1 * span, (l, d)).astype(np.float32)
    rewards = rng.normal(0.0, 2.0, l).astype(np.float32)
    valid = rng.random(l) < 0.8
    rewards[0] = np.nan
    valid[0] = True
    return Archive(
        params=jnp.asarray(rng.normal(size=(l, 7)).astype(np.float32)),
        rewards=jnp.asarray(rewards),
        descriptors=jnp.asarray(descriptors),
        extras=jnp.asarray(rng.normal(size=(l, extras)).astype(np.float32)),
        valid=jnp.asarray(valid),
        order=jnp.arange(l, dtype=jnp.int32),
        next_order=jnp.asarray(l, jnp.int32),
    )


def elites(archive: Archive, bounds, cells) -> dict[int, int]:
    """Each filled row-major cell's best slot (the lowest among equal rewards), by a loop."""
    best: dict[int, int] = {}
    cell = np.asarray(qd.grid_cells(archive.descriptors, bounds[0], bounds[1], cells))
    rewards = np.asarray(archive.rewards)
    for slot in range(len(rewards)):
        if not archive.valid[slot] or not np.isfinite(rewards[slot]):
            continue
        c = int(cell[slot])
        if c not in best or rewards[slot] > rewards[best[c]]:
            best[c] = slot
    return best


def test_the_grid_is_qdax_own_centroids_in_qdax_order():
    bounds = ((0.0, 0.0), (3.0, 2.0))
    centroids = bridge.grid_centroids(bounds, (3, 2))
    np.testing.assert_array_equal(np.asarray(centroids), np.asarray(compute_euclidean_centroids((3, 2), *bounds)))
    # QDax's first dimension varies fastest; ours (row-major) the last: cell (x, y) is ours 2x + y.
    np.testing.assert_array_equal(bridge.qdax_cell_order(centroids, bounds, (3, 2)), [0, 2, 4, 1, 3, 5])
    three = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    order = bridge.qdax_cell_order(bridge.grid_centroids(three, (2, 3, 4)), three, (2, 3, 4))
    assert sorted(order.tolist()) == list(range(24))
    with pytest.raises(ValueError, match="not one per cell"):
        bridge.qdax_cell_order(compute_euclidean_centroids((4, 4), *bounds), bounds, (3, 2))


@pytest.mark.parametrize("seed", range(len(CASES)))
def test_qdax_metrics_of_a_converted_random_archive_equal_ours(seed):
    cells, l = CASES[seed]
    archive = random_archive(seed, l)
    floor = -9.0
    repertoire = bridge.to_qdax_repertoire(archive, bounds=BOUNDS, cells=cells)
    theirs = default_qd_metrics(repertoire, qd_offset=-floor)
    ours = qd.grid_metrics(archive.descriptors, archive.rewards, archive.valid, BOUNDS, cells, floor)
    filled_cells = len(elites(archive, BOUNDS, cells))
    ok_policies = int(np.sum(np.asarray(archive.valid) & np.isfinite(np.asarray(archive.rewards))))
    assert filled_cells < ok_policies or float(ours["coverage"]) < 100.0  # cells shared, or cells left empty
    assert float(theirs["coverage"]) == pytest.approx(float(ours["coverage"]), rel=1e-6)
    assert float(theirs["qd_score"]) == pytest.approx(float(ours["qd_score"]), rel=1e-5)
    assert float(theirs["max_fitness"]) == float(np.nanmax(np.where(archive.valid, archive.rewards, np.nan)))
    # The empty cells are QDax's: fitness -inf, genotype and descriptor 0.
    empty = np.asarray(repertoire.fitnesses)[:, 0] == -np.inf
    assert np.all(np.asarray(repertoire.genotypes)[empty] == 0)
    assert np.all(np.asarray(repertoire.descriptors)[empty] == 0)
    # Each elite sits where QDax's own nearest-centroid lookup puts its descriptor (no descriptor
    # lies on a border here), and QDax's own insertion of the same policies builds the same repertoire.
    filled = np.flatnonzero(~empty)
    cells_by_qdax = np.asarray(get_cells_indices(repertoire.descriptors, repertoire.centroids))
    np.testing.assert_array_equal(cells_by_qdax[filled], filled)
    ok = np.asarray(archive.valid) & np.isfinite(np.asarray(archive.rewards))
    built = MapElitesRepertoire.init(
        archive.params[ok], archive.rewards[ok], archive.descriptors[ok], repertoire.centroids
    )
    np.testing.assert_array_equal(np.asarray(built.fitnesses), np.asarray(repertoire.fitnesses))
    np.testing.assert_array_equal(np.asarray(built.genotypes), np.asarray(repertoire.genotypes))
    np.testing.assert_array_equal(np.asarray(built.descriptors), np.asarray(repertoire.descriptors))


def test_an_empty_archive_is_an_empty_repertoire():
    archive = random_archive(0, 10).replace(valid=jnp.zeros(10, bool))
    repertoire = bridge.to_qdax_repertoire(archive, bounds=BOUNDS, cells=(5, 5))
    assert np.all(np.asarray(repertoire.fitnesses) == -np.inf)
    metrics = default_qd_metrics(repertoire, qd_offset=3.0)
    assert float(metrics["coverage"]) == 0.0 and float(metrics["qd_score"]) == 0.0
    back = bridge.from_qdax_repertoire(repertoire, capacity=4)
    assert not np.any(np.asarray(back.valid)) and int(back.next_order) == 0


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_the_round_trip_keeps_each_cell_elite_unchanged(seed):
    cells, l = CASES[seed]
    archive = random_archive(seed, l)
    repertoire = bridge.to_qdax_repertoire(archive, bounds=BOUNDS, cells=cells, extra_names=("a", "b"))
    assert repertoire.keys_extra_scores == ("a", "b")
    back = bridge.from_qdax_repertoire(repertoire, capacity=l)
    best = elites(archive, BOUNDS, cells)
    count = len(best)
    assert back.capacity == l and int(back.next_order) == count
    np.testing.assert_array_equal(np.asarray(back.valid), np.arange(l) < count)
    np.testing.assert_array_equal(np.asarray(back.order)[:count], np.arange(count))
    # The kept slots, in QDax's cell order: every array of each elite unchanged.
    order = bridge.qdax_cell_order(repertoire.centroids, BOUNDS, cells)
    slots = [best[int(c)] for c in order if int(c) in best]
    for name in ("params", "rewards", "descriptors", "extras"):
        kept = np.asarray(getattr(archive, name))[slots]
        np.testing.assert_array_equal(np.asarray(getattr(back, name))[:count], kept)
    assert np.all(np.asarray(back.rewards)[count:] == -np.inf) and np.all(np.asarray(back.params)[count:] == 0)
    # Back again: the same repertoire, array for array.
    again = bridge.to_qdax_repertoire(back, bounds=BOUNDS, cells=cells, extra_names=("a", "b"))
    for name in ("genotypes", "fitnesses", "descriptors", "centroids"):
        np.testing.assert_array_equal(np.asarray(getattr(again, name)), np.asarray(getattr(repertoire, name)))
    for name in ("a", "b"):
        np.testing.assert_array_equal(np.asarray(again.extra_scores[name]), np.asarray(repertoire.extra_scores[name]))
    with pytest.raises(ValueError, match="capacity"):
        bridge.from_qdax_repertoire(repertoire, capacity=count - 1)


def test_a_qdax_repertoire_with_pytree_genotypes_comes_back_as_itself():
    """A repertoire QDax built (genotypes a pytree, as a Flax policy's) -> our archive -> a repertoire."""
    rng = np.random.default_rng(5)
    n = 30
    genotypes = {"w": jnp.asarray(rng.normal(size=(n, 3, 2)), jnp.float32), "b": jnp.asarray(rng.normal(size=(n, 2)))}
    centroids = bridge.grid_centroids(BOUNDS, (6, 6))
    descriptors = jnp.asarray(rng.uniform(BOUNDS[0], BOUNDS[1], (n, 2)), jnp.float32)
    built = MapElitesRepertoire.init(genotypes, jnp.asarray(rng.normal(size=n), jnp.float32), descriptors, centroids)
    archive = bridge.from_qdax_repertoire(built)
    flat = jax.vmap(lambda row: jax.flatten_util.ravel_pytree(row)[0])(built.genotypes)
    filled = np.asarray(built.fitnesses)[:, 0] > -np.inf
    np.testing.assert_array_equal(np.asarray(archive.params)[: filled.sum()], np.asarray(flat)[filled])
    again = bridge.to_qdax_repertoire(archive, bounds=BOUNDS, cells=(6, 6))
    np.testing.assert_array_equal(np.asarray(again.fitnesses), np.asarray(built.fitnesses))
    np.testing.assert_array_equal(np.asarray(again.descriptors), np.asarray(built.descriptors))
    np.testing.assert_array_equal(np.asarray(again.genotypes), np.asarray(flat))


@pytest.fixture(scope="module")
def tiny_run():
    """EDO-CS on the point maze at a tiny budget."""
    return train(Config(env="point_maze", algo="edocs", num_generations=40, generations_per_iteration=5,
                        num_pairs=8, archive_size=12, novelty_k=3, num_selected=2, episode_length=20,
                        hidden_sizes=(8,), log_every=2, quiet=True))


def test_qdax_metrics_of_a_real_run_equal_the_runs_own(tiny_run):
    repertoire = bridge.to_qdax_repertoire(tiny_run)  # the grid and the task scores' names from the env
    spec = envs.task_spec(envs.make("point_maze"))
    assert repertoire.centroids.shape == (400, 2)
    assert repertoire.keys_extra_scores == tuple(m.name for m in spec.eval_metrics)
    theirs = bridge.qdax_metrics(repertoire, spec.reward_floor)
    assert float(theirs["coverage"]) == pytest.approx(float(tiny_run.metrics["coverage"][-1]), rel=1e-6)
    assert float(theirs["qd_score"]) == pytest.approx(float(tiny_run.metrics["qd_score"][-1]), rel=1e-5)
    assert float(theirs["max_fitness"]) == pytest.approx(float(tiny_run.metrics["best_reward"][-1]))
    assert 0 < float(theirs["coverage"]) <= 100 * 12 / 400
    back = bridge.from_qdax_repertoire(repertoire, capacity=tiny_run.config.archive_size)
    kept = elites(tiny_run.archive, spec.descriptor_bounds, spec.qd_grid)
    assert int(back.next_order) == len(kept)
    np.testing.assert_array_equal(np.sort(np.asarray(back.rewards)[: len(kept)]),
                                  np.sort(np.asarray(tiny_run.archive.rewards)[list(kept.values())]))


def test_the_scoring_function_is_the_trainers_evaluation(tiny_run):
    """One episode per genotype through our rollout (run_episodes with the keys the scoring
    function is given, split one per genotype), in the shapes QDax's repertoire takes."""
    from edocs_jax.program import build
    from edocs_jax.rollout import run_episodes

    ctx, _ = build(tiny_run.config)
    score = bridge.scoring_function(ctx, tiny_run.state.obs_stats)
    params = jnp.asarray(tiny_run.archive.params[:4])
    key = jax.random.key(3)
    fitnesses, descriptors, extra = score(params, key)
    episodes = run_episodes(ctx.env, ctx.policy, params, tiny_run.state.obs_stats, jax.random.split(key, 4),
                            ctx.config.episode_length, ctx.spec.eval_metrics)
    np.testing.assert_array_equal(np.asarray(fitnesses), np.asarray(episodes.returns))
    np.testing.assert_array_equal(np.asarray(descriptors), np.asarray(episodes.descriptors))
    assert set(extra) == {"goal_distance", "reached_goal", "past_wall", "env_steps"}
    np.testing.assert_array_equal(np.asarray(extra["env_steps"]), [20] * 4)
    centroids = bridge.grid_centroids(ctx.spec.descriptor_bounds, ctx.spec.qd_grid)
    repertoire = MapElitesRepertoire.init(params, fitnesses, descriptors, centroids)
    assert int(jnp.sum(repertoire.fitnesses > -jnp.inf)) >= 1


# -- the CQD score ---------------------------------------------------------------------------


def ribs_cqd_reference(descriptors, rewards, targets, penalties, obj_min, obj_max, dist_max):
    """The CQD score as pyribs's ``cqd_score`` computes it, written with loops over NumPy
    float64 (its objective normalisation: f / (obj_max - obj_min))."""
    scores = []
    for itr_targets in targets:
        total = 0.0
        for theta in penalties:
            for t in itr_targets:
                total += max(f / (obj_max - obj_min) - theta * np.linalg.norm(x - t) / dist_max
                             for x, f in zip(descriptors, rewards, strict=True))
        scores.append(total)
    return float(np.mean(scores))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cqd_score_against_a_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    l, n, iterations, d = (30, 12, 3, 2) if seed < 2 else (9, 20, 1, 3)
    low, high = np.full(d, -1.0), np.full(d, 2.0)
    descriptors = rng.uniform(low, high, (l, d)).astype(np.float32)
    rewards = rng.uniform(-1.0, 1.0, l).astype(np.float32)
    valid = rng.random(l) < 0.7
    rewards[1], valid[1] = np.nan, True  # a broken policy serves no target
    targets = np.asarray(qd.cqd_targets(jax.random.key(seed), (tuple(low), tuple(high)), n, iterations))
    assert targets.shape == (iterations, n, d) and np.all((targets >= low) & (targets <= high))
    dist_max = float(np.linalg.norm(high - low))
    penalties = 5
    ours = float(qd.cqd_score(jnp.asarray(descriptors), jnp.asarray(rewards), jnp.asarray(valid), targets, penalties,
                              (-1.0, 1.0), dist_max))
    keep = valid & np.isfinite(rewards)
    thetas = np.linspace(0.0, 1.0, penalties)
    ribs = ribs_cqd_reference(descriptors[keep].astype(np.float64), rewards[keep].astype(np.float64),
                              targets.astype(np.float64), thetas, -1.0, 1.0, dist_max)
    # pyribs's score is ours plus n · |θ| · f_min / (f_max - f_min) (qd.cqd_score's docstring).
    assert ours == pytest.approx(ribs - n * penalties * (-1.0) / 2.0, rel=1e-5, abs=1e-4)
    # Given as values, the penalties give the same; one set of targets as (n, d).
    same = qd.cqd_score(jnp.asarray(descriptors), jnp.asarray(rewards), jnp.asarray(valid), targets[0],
                        jnp.asarray(thetas), (-1.0, 1.0), dist_max)
    first = ribs_cqd_reference(descriptors[keep].astype(np.float64), rewards[keep].astype(np.float64),
                               targets[:1].astype(np.float64), thetas, -1.0, 1.0, dist_max)
    assert float(same) == pytest.approx(first - n * penalties * (-1.0) / 2.0, rel=1e-5, abs=1e-4)


def test_cqd_score_hand_cases():
    one = dict(descriptors=jnp.array([[0.0, 0.0]]), rewards=jnp.array([0.5]), valid=jnp.array([True]))
    # A target on the policy's behaviour, no penalty: its normalised reward, (0.5 - 0) / (1 - 0).
    assert float(qd.cqd_score(**one, target_points=jnp.zeros((1, 2)), penalties=jnp.array([0.0]),
                              reward_bounds=(0.0, 1.0), dist_max=1.0)) == pytest.approx(0.5)
    # A target 0.6 away at θ = 1: 0.5 - 0.6.
    assert float(qd.cqd_score(**one, target_points=jnp.array([[0.6, 0.0]]), penalties=jnp.array([1.0]),
                              reward_bounds=(0.0, 1.0), dist_max=1.0)) == pytest.approx(-0.1)
    # A second, nearer policy serves that target better; a worse far one changes nothing.
    two = dict(descriptors=jnp.array([[0.0, 0.0], [0.5, 0.0], [5.0, 5.0]]), rewards=jnp.array([0.5, 0.5, 0.0]),
               valid=jnp.array([True, True, True]))
    assert float(qd.cqd_score(**two, target_points=jnp.array([[0.6, 0.0]]), penalties=jnp.array([1.0]),
                              reward_bounds=(0.0, 1.0), dist_max=1.0)) == pytest.approx(0.4)
    # No valid policy: 0.
    assert float(qd.cqd_score(one["descriptors"], one["rewards"], jnp.array([False]), jnp.zeros((3, 2)), 4,
                              (0.0, 1.0), 1.0)) == 0.0


# -- experiments/bench/versus_qdax.py ----------------------------------------------------------


@pytest.mark.slow
def test_versus_qdax_runs_every_algorithm_at_the_same_env_steps(tmp_path):
    """The script at its smoke-test sizes: five algorithms, ours at one budget, QDax's within
    one of its iterations below it, QDax's metrics of each, the ratios to EDO-CS, both files."""
    done = subprocess.run(
        [sys.executable, "experiments/bench/versus_qdax.py", "--tiny", "--seeds", "0", "1", "--out", str(tmp_path)],
        cwd=ROOT, env={**os.environ, "JAX_PLATFORMS": "cpu"}, capture_output=True, text=True, timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    data = json.loads((tmp_path / "versus_qdax_point_maze.json").read_text())
    table = (tmp_path / "versus_qdax_point_maze.md").read_text()
    assert data["versions"]["qdax"] == "0.5.0" and data["command"].endswith("--out " + str(tmp_path))
    assert {"cpu", "cpu_cores", "device"} <= set(data["machine"]) and data["date"]
    entries = {entry["algo"]: entry for entry in data["algorithms"]}
    assert list(entries) == ["edocs", "me_es", "cvt_es", "qdax_map_elites", "qdax_mees"]
    budget = entries["edocs"]["env_steps"][0]
    length = data["settings"]["episode_length"]
    for name, entry in entries.items():
        assert len(entry["seeds"]) == 2 and entry["display_name"] in table
        if name.startswith("qdax"):
            assert budget - entry["episodes_per_iteration"] * length < entry["env_steps"][0] <= budget
        else:
            assert entry["env_steps"] == [budget, budget]
        for row in entry["seeds"]:
            assert 0 < row["coverage"] <= 100 and row["qd_score"] > 0 and np.isfinite(row["cqd_score"])
            assert isinstance(row["reached_goal"], bool)
    assert entries["edocs"]["wall_ratio_to_edocs"] == pytest.approx(1.0)
    assert entries["edocs"]["run_ratio_to_edocs"] == pytest.approx(1.0)


def test_a_converted_archive_plots_with_qdax_own_plot(tiny_run, tmp_path):
    """README's example: the archive in QDax's ``plot_2d_map_elites_repertoire``, one filled
    polygon per reached cell; QDax's function alone fails on NumPy 2 (``ndarray.ptp``)."""
    import matplotlib

    matplotlib.use("Agg")
    from qdax.utils import plotting

    repertoire = bridge.to_qdax_repertoire(tiny_run)
    with pytest.raises(AttributeError, match="ptp"):
        plotting.plot_2d_map_elites_repertoire(repertoire.centroids, repertoire.fitnesses, minval=-1.0, maxval=1.0)
    fig, ax = bridge.plot_repertoire(repertoire, ((-1.0, -1.0), (1.0, 1.0)), vmin=-1.0, vmax=1.0)
    reached = int(np.sum(np.asarray(repertoire.fitnesses)[:, 0] > -np.inf))
    # QDax draws every cell's outline, then one coloured polygon per reached cell, then the points.
    coloured = [patch for patch in ax.patches if patch.get_alpha() == 0.8]
    assert reached > 0 and len(ax.patches) == len(repertoire.centroids) + reached
    assert len(ax.collections[0].get_offsets()) == reached
    assert ax.get_xlim() == (-1.0, 1.0) and ax.get_ylim() == (-1.0, 1.0)
    fig.savefig(tmp_path / "archive_qdax.png")
    assert (tmp_path / "archive_qdax.png").stat().st_size > 0
    assert len(coloured) == reached
