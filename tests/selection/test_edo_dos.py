"""EDO-DOS (``selection/dos.py``): the genetic algorithm's subset against a brute force of Eqs.
(8) and (9), its crossover, and its selection on archives with empty slots."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax.selection import dos
from tests.selection import archives
from tests.selection.scenes import adam_counts, make_archive, make_ctx, make_state


def brute_force_optimum(kind, rewards, descriptors, valid, k):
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
    archive = archives.make_archive(rewards, descriptors, valid)
    expected, value = brute_force_optimum(kind, rewards, descriptors, valid, 3)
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


def brute_force_subset(kind, rewards, descriptors, valid, k):
    """The best K-subset of the valid slots under Eq. (8) or (9), normalised as in dos.py."""
    q = (rewards - rewards[valid].min()) / (rewards[valid].max() - rewards[valid].min())
    distances = np.linalg.norm(descriptors[:, None] - descriptors[None], axis=-1)
    d_max = distances[np.ix_(valid, valid)].max()
    b = descriptors[valid]
    z = (descriptors - b.mean(0)) / (b.std(0) + 1e-8)
    similarity = np.exp(-np.sum((z[:, None] - z[None]) ** 2, -1) / descriptors.shape[1])

    def value(s):
        s = list(s)
        if kind == "pair":
            diversity = distances[np.ix_(s, s)].sum() / (k * (k - 1) * d_max)
        else:
            diversity = np.linalg.det(similarity[np.ix_(s, s)])
        return 0.5 * q[s].sum() / k + 0.5 * diversity

    return sorted(max(itertools.combinations(np.flatnonzero(valid), k), key=value))


def test_dos_select_takes_the_best_subset_of_valid_slots_or_the_best_policies_when_too_few():
    # The three best policies sit together, so the best subset (0, 4, 5 by brute force) is
    # not the three best rewards. Slots 6 and 7 are empty.
    rewards = np.array([3.0, 2.9, 2.8, 0.0, 0.5, 1.0, 0.0, 0.0])
    descriptors = np.array([[0, 0], [0.05, 0], [0, 0.05], [1, 1], [-1, 1], [1, -1], [9, 9], [9, 9]], np.float32)
    valid = np.arange(8) < 6
    ctx = make_ctx(num_selected=3, archive_size=8)
    state = make_state(make_archive(rewards, descriptors, valid))
    assert brute_force_subset("pair", rewards, descriptors, valid, 3) == [0, 4, 5]
    det = jax.jit(lambda key: dos.DET.select(ctx, state, key))(jax.random.key(0))
    assert sorted(np.asarray(det.indices).tolist()) == brute_force_subset("det", rewards, descriptors, valid, 3)
    selection = jax.jit(lambda key: dos.PAIR.select(ctx, state, key))(jax.random.key(0))
    assert sorted(np.asarray(selection.indices).tolist()) == [0, 4, 5]
    np.testing.assert_array_equal(selection.lambdas, [0.0, 0.5, 0.0])  # a fresh bandit: 0, 1, 0
    assert np.all(adam_counts(selection.opt_state) == 0)
    # Two valid slots for K = 3: the best policies, best first, repeated.
    state = make_state(make_archive(rewards, descriptors, np.arange(8) < 2))
    for algorithm in (dos.PAIR, dos.DET):
        selection = jax.jit(lambda key, a=algorithm: a.select(ctx, state, key))(jax.random.key(0))
        best, second = np.argsort(-rewards[:2])
        assert np.asarray(selection.indices).tolist() == [best, second, best]
