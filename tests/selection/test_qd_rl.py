"""QD-RL (``selection/qd_rl.py``): Pareto-based selection of (reward, novelty) (paper Figure 1),
NSGA-II's fronts and crowding against a brute force, and its select and update on a hand-made
state."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, qd_rl
from tests.selection import archives
from tests.selection.archives import figure1_archive, region_of
from tests.selection.scenes import adam_counts, assert_archive, make_archive, make_ctx, make_state, scene_offspring


def test_pareto_based_selection_concentrates_in_the_quality_region():
    archive = figure1_archive()
    ctx = archives.make_ctx(num_selected=4, archive_size=40, novelty_k=3)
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


def test_qd_rl_select_takes_the_pareto_front_and_update_inserts():
    # On a line: x = 0, 1, 1.1, 5 with rewards 0, 3, 2.9, 1; novelties (k = 1) 1, 0.1, 0.1, 3.9.
    # Slot 1 dominates slot 2 and slot 3 dominates slot 0: the front is {1, 3}. Slots 4-5 are empty.
    descriptors = [[0, 0], [1, 0], [1.1, 0], [5, 0], [50, 50], [60, 60]]
    archive = make_archive([0.0, 3.0, 2.9, 1.0, 0, 0], descriptors, [True] * 4 + [False] * 2)
    ctx = make_ctx(num_selected=2, archive_size=6)
    state = make_state(archive)
    selection = jax.jit(lambda key: qd_rl.select(ctx, state, key))(jax.random.key(0))
    assert sorted(np.asarray(selection.indices).tolist()) == [1, 3]
    assert sorted(np.asarray(selection.lambdas).tolist()) == [0.0, 1.0]
    np.testing.assert_array_equal(selection.params, np.asarray(archive.params)[np.asarray(selection.indices)])
    assert np.all(adam_counts(selection.opt_state) == 0)
    children = scene_offspring((4.0, [1.03, 0.0]), (0.0, [20.0, 0.0]))  # beats slot 1; novel, into slot 4
    after = jax.jit(lambda s: tell(ctx, ALGORITHMS['qd_rl'], s, selection, children))(state)
    assert_archive(after.archive, [(0.0, 0.0, [0, 0], 0), (100.0, 4.0, [1.03, 0], 4), (20.0, 2.9, [1.1, 0], 2),
                                   (30.0, 1.0, [5, 0], 3), (101.0, 0.0, [20, 0], 5), None])
