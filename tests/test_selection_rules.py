"""What each selection rule means, on hand-built archives (paper Figure 1, Table 1, A.2).

(That vmapped seeds match single runs is tested in ``test_algorithms.py``, which shares a
compiled single run with it.)
"""

from __future__ import annotations

import itertools
import types
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import chisquare
from sklearn.cluster import AgglomerativeClustering, Birch
from sklearn.metrics import adjusted_rand_score
from sklearn.metrics.pairwise import rbf_kernel

import edocs_jax as e
from edocs_jax import clustering, es
from edocs_jax.bandits import thompson
from edocs_jax.bandits import ucb as bandit_lib
from edocs_jax.containers import archive as archive_lib
from edocs_jax.containers import behaviour_log
from edocs_jax.selection import common, dos, dvd_es, edocs, me_es, nsr_es, qd_rl

REGIONS = np.array([[0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])  # lower right first


def make_archive(rewards, descriptors, valid=None, num_params=3):
    rewards = np.asarray(rewards, np.float32)
    descriptors = np.asarray(descriptors, np.float32)
    n = len(rewards)
    valid = np.ones(n, bool) if valid is None else np.asarray(valid)
    archive = archive_lib.init(n, num_params, descriptors.shape[1])
    return archive.replace(
        params=jnp.arange(n * num_params, dtype=jnp.float32).reshape(n, num_params),
        rewards=jnp.where(valid, rewards, -jnp.inf),
        descriptors=jnp.asarray(descriptors),
        valid=jnp.asarray(valid),
        order=jnp.arange(n, dtype=jnp.int32),
        next_order=jnp.asarray(n, jnp.int32),
    )


def make_ctx(**config):
    # A budget of whole iterations for any K (the default's is for the main job's K = 5).
    per_iteration = config.get("generations_per_iteration", 10) * config.get("num_selected", 5)
    config.setdefault("num_generations", 10 * per_iteration)
    config = e.Config(**config)
    return types.SimpleNamespace(config=config, optimizer=es.make_optimizer(0.01), descriptor_size=2)


def numpy_novelty(points, reference, k, exclude_self):
    d = np.linalg.norm(points[:, None] - reference[None], axis=-1)
    out = []
    for row in d:
        row = np.sort(row)
        if exclude_self and row[0] == 0.0:
            row = row[1:]
        out.append(row[:k].mean())
    return np.asarray(out)


# -- Figure 1: clustering-based vs Pareto-based selection ------------------------------


def figure1_archive():
    """Four regions; the lower-right one holds the quality (and spreads wider), the other
    three are tight clumps of poor policies, as in the paper's Figure 1."""
    rng = np.random.default_rng(1)
    angle, radius = rng.uniform(0, 2 * np.pi, 16), 0.3 * np.sqrt(rng.uniform(size=16))
    best = REGIONS[0] + np.stack([radius * np.cos(angle), radius * np.sin(angle)], -1)
    rewards = [1.0 - np.linalg.norm(best - REGIONS[0], axis=-1)]
    points = [best]
    for centre in REGIONS[1:]:
        points.append(centre + 0.02 * rng.normal(size=(8, 2)))
        rewards.append(0.1 + 0.1 * rng.uniform(size=8))
    return make_archive(np.concatenate(rewards), np.concatenate(points))


def region_of(descriptors):
    return np.argmin(np.linalg.norm(descriptors[:, None] - REGIONS[None], axis=-1), axis=1)


# BIRCH is left out: with scikit-learn's threshold (0.5, in descriptor units) it merges
# regions of this unit-square archive, the weakness Figure 5 reports for small archives.
@pytest.mark.parametrize("method", ["kmeans", "ward", "spectral"])
def test_clustering_based_selection_covers_all_four_regions(method):
    archive = figure1_archive()
    ctx = make_ctx(num_selected=4, archive_size=40, clustering=method)
    state = types.SimpleNamespace(archive=archive, bandit=bandit_lib.init(jnp.asarray([0.0, 0.5])))
    picks = jax.jit(lambda key: edocs.select(ctx, state, key).indices)(jax.random.key(0))
    regions = region_of(np.asarray(archive.descriptors)[np.asarray(picks)])
    assert sorted(regions.tolist()) == [0, 1, 2, 3]
    assert int(picks[0]) == int(np.argmax(archive.rewards))  # the best policy comes first


def test_pareto_based_selection_concentrates_in_the_quality_region():
    archive = figure1_archive()
    ctx = make_ctx(num_selected=4, archive_size=40, novelty_k=3)
    state = types.SimpleNamespace(archive=archive)
    selection = jax.jit(lambda key: qd_rl.select(ctx, state, key))(jax.random.key(0))
    regions = region_of(np.asarray(archive.descriptors)[np.asarray(selection.indices)])
    assert regions.tolist() == [0, 0, 0, 0]
    assert sorted(np.asarray(selection.lambdas).tolist()) == [0.0, 0.0, 1.0, 1.0]  # half on each


def numpy_fronts(objectives):
    n = len(objectives)
    ranks, remaining, front = np.full(n, -1), set(range(n)), 0
    while remaining:
        dominates = lambda j, i: np.all(objectives[j] >= objectives[i]) and np.any(objectives[j] > objectives[i])  # noqa: E731
        current = {i for i in remaining if not any(dominates(j, i) for j in remaining)}
        for i in current:
            ranks[i] = front
        remaining -= current
        front += 1
    return ranks


def numpy_crowding(objectives, ranks):
    crowding = np.zeros(len(objectives))
    span = objectives.max(0) - objectives.min(0)
    for front in set(ranks.tolist()):
        members = np.flatnonzero(ranks == front)
        for m in range(objectives.shape[1]):
            order = members[np.argsort(objectives[members, m])]
            crowding[order[0]] = crowding[order[-1]] = np.inf
            for a, b, c in zip(order[:-2], order[1:-1], order[2:]):
                crowding[b] += (objectives[c, m] - objectives[a, m]) / span[m]
    return crowding


def test_nsga2_fronts_and_crowding_match_a_brute_force():
    rng = np.random.default_rng(0)
    objectives = rng.normal(size=(30, 2)).astype(np.float32)
    valid = jnp.ones(30, bool)
    ranks = np.asarray(qd_rl.nondominated_ranks(jnp.asarray(objectives), valid))
    np.testing.assert_array_equal(ranks, numpy_fronts(objectives))
    crowding = np.asarray(qd_rl.crowding_distances(jnp.asarray(objectives), jnp.asarray(ranks), valid))
    np.testing.assert_allclose(crowding, numpy_crowding(objectives, ranks), rtol=1e-5)
    # With ties (rounded scores): Pareto dominance is no worse in every objective and better in
    # one, so (1, 3) dominates (1, 2); equal rows dominate neither.
    tied = np.round(rng.normal(size=(30, 2)), 0).astype(np.float32)
    ranks = np.asarray(qd_rl.nondominated_ranks(jnp.asarray(tied), valid))
    np.testing.assert_array_equal(ranks, numpy_fronts(tied))
    hand = jnp.asarray([[1.0, 2.0], [1.0, 3.0], [0.0, 0.0], [2.0, 1.0], [2.0, 1.0]])
    np.testing.assert_array_equal(qd_rl.nondominated_ranks(hand, jnp.ones(5, bool)), [1, 0, 2, 0, 0])


# -- NSR-ES: probability proportional to novelty --------------------------------------


def test_nsr_es_selection_frequencies_follow_novelty():
    agents = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.7], [1.0, 1.0]], np.float32)
    others = np.array([[0.1, 0.0], [0.0, 0.1], [0.2, 0.2], [0.5, 0.5]], np.float32)
    log = behaviour_log.log_add(behaviour_log.log_init(12, 2), jnp.asarray(np.concatenate([agents, others])))
    population = common.Population(jnp.zeros((4, 3)), None, jnp.zeros(4), jnp.asarray(agents))
    algo = nsr_es.NSRState(population, log, nsr_es.RunData(jnp.float32(0.5), jnp.int32(4)))
    ctx = make_ctx(novelty_k=3)
    novelty = numpy_novelty(agents, np.concatenate([agents, others]), 3, exclude_self=True)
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


# -- ME-ES: alternating best quality and best novelty ---------------------------------


def test_me_es_alternates_between_quality_and_novelty():
    rng = np.random.default_rng(3)
    descriptors = rng.uniform(-1, 1, size=(16, 2)).astype(np.float32)
    rewards = rng.normal(size=16).astype(np.float32)
    valid = np.ones(16, bool)
    valid[[2, 9]] = False
    archive = make_archive(rewards, descriptors, valid)
    log_rows = np.concatenate([descriptors[valid], rng.uniform(-1, 1, size=(5, 2)).astype(np.float32)])
    log = behaviour_log.log_add(behaviour_log.log_init(40, 2), jnp.asarray(log_rows))
    ctx = make_ctx(num_selected=3, novelty_k=4, archive_size=16)
    novelty = numpy_novelty(descriptors, log_rows, 4, exclude_self=True)
    best_quality = set(np.argsort(-np.where(valid, rewards, -np.inf))[:3].tolist())
    most_novel = set(np.argsort(-np.where(valid, novelty, -np.inf))[:3].tolist())
    assert best_quality != most_novel
    algo = me_es.MEState(jnp.zeros((16, 2)), log)
    select = jax.jit(
        lambda iteration, key: me_es.select(
            ctx, types.SimpleNamespace(archive=archive, algo=algo, iteration=iteration), key
        )
    )
    for iteration in range(4):
        selection = select(jnp.asarray(iteration), jax.random.key(iteration))
        explore = iteration % 2 == 1
        assert set(np.asarray(selection.indices).tolist()) == (most_novel if explore else best_quality)
        assert np.all(np.asarray(selection.lambdas) == (1.0 if explore else 0.0))


def test_me_es_grid_has_the_largest_regular_shape_that_fits():
    assert me_es.cells_per_dimension(20, 2) == 4
    assert me_es.cells_per_dimension(100, 2) == 10
    assert me_es.cells_per_dimension(27, 3) == 3
    centres = np.asarray(me_es.grid_centres(jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0]), 4))
    assert centres.shape == (16, 2)
    np.testing.assert_allclose(np.unique(centres[:, 0]), [-0.75, -0.25, 0.25, 0.75])


# -- DvD-ES: the determinant and its bandit -------------------------------------------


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


# -- EDO-DOS: the GA finds the optimum of a small instance ----------------------------


def brute_force(kind, rewards, descriptors, valid, k):
    q = (rewards - rewards[valid].min()) / (rewards[valid].max() - rewards[valid].min())
    b = descriptors
    distances = np.linalg.norm(b[:, None] - b[None], axis=-1)
    d_max = distances[np.ix_(valid, valid)].max()
    z = (b - b[valid].mean(0)) / (b[valid].std(0) + 1e-8)
    similarity = np.exp(-np.sum((z[:, None] - z[None]) ** 2, -1) / b.shape[1])
    best, best_value = None, -np.inf
    for subset in itertools.combinations(np.flatnonzero(valid), k):
        s = list(subset)
        quality = q[s].sum() / k
        if kind == "pair":
            diversity = distances[np.ix_(s, s)].sum() / (k * (k - 1) * d_max)
        else:
            diversity = np.linalg.det(similarity[np.ix_(s, s)])
        value = 0.5 * quality + 0.5 * diversity
        if value > best_value:
            best, best_value = s, value
    return best, best_value


@pytest.mark.parametrize("kind", ["pair", "det"])
def test_dos_genetic_algorithm_finds_the_brute_force_optimum(kind):
    rng = np.random.default_rng(7)
    rewards = rng.normal(size=11).astype(np.float32)
    descriptors = rng.uniform(-1, 1, size=(11, 2)).astype(np.float32)
    valid = np.ones(11, bool)
    valid[4] = False
    archive = make_archive(rewards, descriptors, valid)
    expected, value = brute_force(kind, rewards, descriptors, valid, 3)
    terms = dos.terms(archive)
    objective = dos.OBJECTIVES[kind]
    slots, found = jax.jit(
        lambda key: dos.genetic_subset(key, lambda mask: objective(terms, mask, 3), archive.valid, 3)
    )(jax.random.key(0))
    assert float(found) == pytest.approx(value, rel=1e-5)
    assert sorted(np.asarray(slots).tolist()) == expected


def test_dos_crossover_keeps_what_both_parents_share_and_draws_the_rest_from_either():
    a = jnp.asarray([True, True, True, False, False, False, False, False])
    b = jnp.asarray([True, False, False, True, True, False, False, False])
    valid = jnp.ones(8, bool).at[7].set(False)
    cross = jax.vmap(lambda key, a, b: dos.crossover(key, a, b, valid, 3), in_axes=(0, None, None))
    children = np.asarray(cross(jax.random.split(jax.random.key(0), 40), a, b))
    assert np.all(children.sum(1) == 3)
    assert np.all(children[:, 0])  # the member both hold, always
    assert not np.any(children[:, 5:])  # nothing neither holds (and never the invalid slot 7)
    assert set(np.flatnonzero(children[:, 1:5].sum(0))) == {0, 1, 2, 3}  # the rest from either parent
    # Parents sharing more than K: the child is K of the shared ones.
    both = jnp.asarray([True, True, True, True, False, False, False, False])
    children = np.asarray(cross(jax.random.split(jax.random.key(1), 10), both, both))
    assert np.all(children.sum(1) == 3) and not np.any(children[:, 4:])


# -- the clusterings against scikit-learn ---------------------------------------------


def test_ward_and_birch_match_scikit_learn_and_spectral_finds_blobs():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(30, 2)).astype(np.float32) * 1.5
    mask = rng.uniform(size=30) > 0.2
    ward = np.asarray(clustering.ward(points, 4, mask))
    reference = AgglomerativeClustering(n_clusters=4, linkage="ward").fit_predict(points[mask])
    assert adjusted_rand_score(ward[mask], reference) == 1.0
    assert np.all(ward[~mask] == -1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = Birch(n_clusters=4).fit(points[mask]).labels_
    birch = np.asarray(clustering.birch(points, 4, mask))
    assert adjusted_rand_score(birch[mask], reference) == 1.0
    # Spread out, so that a point's nearest subcluster is often not its first candidate.
    for seed in range(3):
        spread = np.random.default_rng(seed).uniform(-3, 3, size=(40, 2)).astype(np.float32)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reference = Birch(n_clusters=5).fit(spread).labels_
        assert adjusted_rand_score(np.asarray(clustering.birch(spread, 5)), reference) == 1.0, seed
    blobs = np.concatenate([c + 0.1 * rng.normal(size=(8, 2)) for c in REGIONS]).astype(np.float32)
    labels = np.asarray(clustering.spectral(jax.random.key(0), blobs, 4))
    assert adjusted_rand_score(labels, np.repeat(np.arange(4), 8)) == 1.0


def test_spectral_embedding_matches_scipys_normalised_laplacian():
    """The embedding against NumPy on scipy's normalised Laplacian, with masked rows and an
    isolated point (its own cluster, as in scikit-learn). Compared as E·Eᵀ, which the
    eigenvectors' signs and any rotation within a repeated eigenvalue leave unchanged."""
    from scipy.sparse.csgraph import laplacian

    rng = np.random.default_rng(3)
    isolated = [[50.0, 50.0]]
    junk = rng.normal(size=(3, 2)) * 100  # masked rows: their values must not count
    points = np.concatenate([rng.uniform(0, 2, size=(12, 2)), isolated, junk]).astype(np.float32)
    mask = np.array([True] * 13 + [False] * 3)
    k = 3
    valid = points[mask].astype(np.float64)
    affinity = np.exp(-((valid[:, None] - valid[None]) ** 2).sum(-1))
    np.fill_diagonal(affinity, 0.0)
    normalised_laplacian, sqrt_degree = laplacian(affinity, normed=True, return_diag=True)
    values, vectors = np.linalg.eigh(np.eye(len(valid)) - normalised_laplacian)
    assert values[-k] - values[-k - 1] > 0.05  # the k leading eigenvectors are well defined
    np.testing.assert_allclose(values[-2:], 1.0)  # the cloud's and the isolated point's
    reference = vectors[:, -k:] / sqrt_degree[:, None]
    embedding = np.asarray(clustering.spectral_embedding(points, k, mask))
    assert embedding.shape == (16, k)
    np.testing.assert_allclose(embedding[mask] @ embedding[mask].T, reference @ reference.T, atol=1e-5)
    assert np.all(embedding[~mask] == 0.0)
    # As many eigenvectors as valid points: they span them all, and E·Eᵀ = D⁻¹ (degree D),
    # whatever the masked rows' eigenvalues beside the valid ones' (here 1 and -1).
    pair, both = np.array([[0.0, 0.0], [0.6, 0.0], [0.1, 0.2], [5.0, 5.0]], np.float32), np.array([1, 1, 0, 0], bool)
    embedding = np.asarray(clustering.spectral_embedding(pair, 2, both))[both]
    np.testing.assert_allclose(embedding @ embedding.T, np.eye(2) / np.exp(-0.36), rtol=1e-5, atol=1e-6)


def test_cluster_runs_the_clustering_it_is_named():
    """On two rings, where the four clusterings disagree pairwise, ``cluster(name)`` gives
    that clustering's labels."""
    inner = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    outer = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    rings = np.concatenate([0.5 * np.c_[np.cos(inner), np.sin(inner)],
                            3.0 * np.c_[np.cos(outer), np.sin(outer)]]).astype(np.float32)
    key = jax.random.key(0)
    own = {"kmeans": np.asarray(clustering.kmeans(key, rings, 2, num_steps=30, n_init=4)[1]),
           "ward": np.asarray(clustering.ward(rings, 2)),
           "spectral": np.asarray(clustering.spectral(key, rings, 2)),
           "birch": np.asarray(clustering.birch(rings, 2))}
    assert set(own) == set(clustering.CLUSTERINGS)
    for a, b in itertools.combinations(own, 2):
        assert adjusted_rand_score(own[a], own[b]) < 0.5, (a, b)
    # Spectral clustering separates the rings; the others cut across them.
    assert adjusted_rand_score(own["spectral"], np.repeat([0, 1], [10, 20])) == 1.0
    for name, labels in own.items():
        np.testing.assert_array_equal(np.asarray(clustering.cluster(name, key, rings, 2)), labels, err_msg=name)
    for unknown in ("affinity", "dbscan"):  # names before and after every known one
        with pytest.raises(ValueError, match=f"unknown clustering '{unknown}'; known: kmeans, ward, spectral, birch"):
            clustering.cluster(unknown, key, rings, 2)
