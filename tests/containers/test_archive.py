"""The archive's insertion rule against a plain-Python reference, and Eq. (1) novelty
against a NumPy brute force."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from edocs_jax.containers import archive as archive_lib
from edocs_jax.containers import novelty as novelty_lib


class ReferenceArchive:
    """§3.1's insertion, written as plainly as possible."""

    def __init__(self, capacity, threshold):
        self.capacity, self.threshold = capacity, threshold
        self.entries = []  # dicts with id, reward, descriptor, order
        self.counter = 0

    def insert(self, ident, reward, descriptor):
        """Returns whether the candidate was archived."""
        if not (np.isfinite(reward) and np.all(np.isfinite(descriptor))):
            return False
        if self.entries:
            dists = [np.linalg.norm(np.asarray(e["descriptor"]) - descriptor) for e in self.entries]
            # The oldest of equally near neighbours is compared, as in edocs_jax.containers.archive.
            nearest = min(range(len(dists)), key=lambda i: (dists[i], self.entries[i]["order"]))
            if dists[nearest] <= self.threshold:
                if reward > self.entries[nearest]["reward"]:
                    self.entries[nearest] = dict(id=ident, reward=reward, descriptor=descriptor, order=self.counter)
                    self.counter += 1
                    return True
                return False
        if len(self.entries) == self.capacity:
            oldest = min(range(len(self.entries)), key=lambda i: self.entries[i]["order"])
            self.entries.pop(oldest)
        self.entries.append(dict(id=ident, reward=reward, descriptor=descriptor, order=self.counter))
        self.counter += 1
        return True

    def contents(self):
        return sorted((e["id"], e["order"]) for e in self.entries)


MAX_CANDIDATES = 25

# Compiled once per capacity; candidates are padded to MAX_CANDIDATES with NaN rewards,
# which the rule drops, so every example reuses the same program.
insert_many = jax.jit(archive_lib.insert_many, static_argnums=5)
insert_one = jax.jit(archive_lib.insert, static_argnums=5)


def padded(rewards, descriptors):
    n = len(rewards)
    rewards = np.concatenate([rewards, np.full(MAX_CANDIDATES - n, np.nan, np.float32)])
    descriptors = np.concatenate([descriptors, np.zeros((MAX_CANDIDATES - n, 2), np.float32)])
    return rewards, descriptors


def contents(archive):
    valid = np.asarray(archive.valid)
    ids = np.asarray(archive.params)[valid, 0].astype(int)
    return sorted(zip(ids.tolist(), np.asarray(archive.order)[valid].tolist()))


candidate = st.tuples(
    # XLA flushes subnormal floats to zero, NumPy does not: keep them out of the comparison.
    st.floats(-10, 10, allow_nan=False, allow_subnormal=False, width=32) | st.just(float("nan")),
    st.tuples(st.integers(0, 6), st.integers(0, 6)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(candidate, min_size=1, max_size=MAX_CANDIDATES), st.integers(1, 4), st.sampled_from([0.0, 0.5, 1.5]))
@example(  # two equally near neighbours: the oldest is compared
    [(0.0, (0, 0)), (0.0, (0, 2)), (0.0, (0, 4)), (0.0, (3, 0)), (0.0, (0, 0)), (0.0, (2, 1)), (-1.0, (1, 2)),
     (0.0, (1, 1))],
    2,
    0.5,
)
def test_insertion_matches_reference(candidates, capacity, threshold):
    # Descriptors on a coarse grid so that ties and near neighbours are common.
    reference = ReferenceArchive(capacity, threshold)
    rewards = np.asarray([c[0] for c in candidates], np.float32)
    descriptors = np.asarray([c[1] for c in candidates], np.float32) * 0.5
    for i in range(len(candidates)):
        reference.insert(i, rewards[i], descriptors[i])
    rewards, descriptors = padded(rewards, descriptors)
    params = np.arange(MAX_CANDIDATES, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)
    archive = archive_lib.init(capacity, 3, 2)
    archive, _ = insert_many(
        archive, jnp.asarray(params), jnp.asarray(rewards), jnp.asarray(descriptors),
        jnp.zeros((MAX_CANDIDATES, 0)), threshold,
    )
    assert contents(archive) == reference.contents()


@settings(max_examples=25, deadline=None)
@given(st.lists(candidate, min_size=1, max_size=MAX_CANDIDATES), st.integers(1, 4))
def test_a_batch_stores_each_kept_candidates_own_fields_and_reports_its_slot(candidates, capacity):
    """Against the reference: which candidates are accepted, and every archived slot holding
    its candidate's params, reward, behaviour and extras together."""
    reference = ReferenceArchive(capacity, 0.5)
    rewards = np.asarray([c[0] for c in candidates], np.float32)
    descriptors = np.asarray([c[1] for c in candidates], np.float32) * 0.5
    accepted = [reference.insert(i, rewards[i], descriptors[i]) for i in range(len(candidates))]
    rewards, descriptors = padded(rewards, descriptors)
    params = np.arange(MAX_CANDIDATES, dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)
    extras = np.stack([rewards * 2.0], -1)
    archive, slots = insert_many(archive_lib.init(capacity, 2, 2, 1), jnp.asarray(params), jnp.asarray(rewards),
                                 jnp.asarray(descriptors), jnp.asarray(extras), 0.5)
    slots = np.asarray(slots)
    assert (slots[: len(candidates)] >= 0).tolist() == accepted
    assert np.all(slots[len(candidates):] == -1)  # the NaN padding
    assert contents(archive) == reference.contents()
    for slot in np.flatnonzero(np.asarray(archive.valid)):
        ident = int(archive.params[slot, 0])
        np.testing.assert_array_equal(archive.params[slot], params[ident])
        assert float(archive.rewards[slot]) == rewards[ident]
        np.testing.assert_array_equal(archive.descriptors[slot], descriptors[ident])
        np.testing.assert_array_equal(archive.extras[slot], extras[ident])
        assert slots[ident] == slot  # the slot it was reported to take, and still holds


def test_nonfinite_parameters_never_enter():
    archive = archive_lib.init(3, 2, 2)
    archive, slot = archive_lib.insert(
        archive, jnp.asarray([jnp.nan, 0.0]), jnp.asarray(1.0), jnp.zeros(2), jnp.zeros(0), 0.1
    )
    assert int(slot) == -1 and not bool(archive.valid.any())


def test_replacement_takes_a_new_order_and_full_archive_evicts_oldest():
    archive = archive_lib.init(2, 1, 1)
    def insert(a, i, r, d):
        return archive_lib.insert(a, jnp.asarray([float(i)]), jnp.asarray(r), jnp.asarray([d]), jnp.zeros(0), 0.1)

    archive, _ = insert(archive, 0, 1.0, 0.0)
    archive, _ = insert(archive, 1, 1.0, 1.0)
    archive, _ = insert(archive, 2, 5.0, 0.05)  # beats policy 0, its near neighbour
    archive, _ = insert(archive, 3, 0.0, 3.0)  # novel, full: evicts the oldest, policy 1
    assert contents(archive) == [(2, 2), (3, 3)]


novelty = jax.jit(novelty_lib.novelty, static_argnums=3)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 30), st.sampled_from([1, 3, 10, 40]), st.integers(0, 2**31 - 1))
def test_novelty_matches_brute_force(num_archived, k, seed):
    # 30 slots, of which the first num_archived may be valid (k = 40 > slots is clipped).
    rng = np.random.default_rng(seed)
    archived = rng.normal(size=(30, 3)).astype(np.float32)
    valid = (rng.random(30) < 0.7) & (np.arange(30) < num_archived)
    queries = rng.normal(size=(5, 3)).astype(np.float32)
    ours = np.asarray(novelty(jnp.asarray(queries), jnp.asarray(archived), jnp.asarray(valid), k))
    for q, value in zip(queries, ours):
        d = np.sort(np.linalg.norm(archived[valid] - q, axis=1))[:k]
        expected = d.mean() if len(d) else 0.0
        np.testing.assert_allclose(value, expected, rtol=1e-4, atol=1e-5)


def numpy_novelty(point, archived, valid, k, exclude_self):
    """Eq. (1) by brute force: the mean of the k smallest distances to valid rows, one exact
    match (the point's own entry) dropped first when ``exclude_self``; 0 with none left."""
    d = np.sort(np.linalg.norm(archived[valid] - point, axis=1))
    if exclude_self and len(d) and d[0] == 0.0:
        d = d[1:]
    return d[:k].mean() if len(d[:k]) else 0.0


novelty_excluding_self = jax.jit(functools.partial(novelty_lib.novelty, exclude_self=True), static_argnums=3)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 30), st.sampled_from([1, 3, 10, 40]), st.integers(0, 2**31 - 1))
@example(num_archived=1, k=3, seed=0)  # a point alone in its reference: nothing else, novelty 0
def test_novelty_excluding_self_skips_one_own_entry_as_numpy_does(num_archived, k, seed):
    # Queries are archived rows (valid or not, one of them archived twice) and new points:
    # only a query's own entry is skipped, never a second copy, nor anything for a new point.
    rng = np.random.default_rng(seed)
    archived = rng.normal(size=(30, 3)).astype(np.float32)
    valid = (rng.random(30) < 0.7) & (np.arange(30) < num_archived)
    valid[0] = True
    archived[29], valid[29] = archived[0], num_archived == 30  # a duplicate of row 0 when valid
    queries = np.concatenate([archived[[0, 1, 2, 29]], rng.normal(size=(3, 3)).astype(np.float32)])
    ours = np.asarray(novelty_excluding_self(jnp.asarray(queries), jnp.asarray(archived), jnp.asarray(valid), k))
    expected = [numpy_novelty(q, archived, valid, k, exclude_self=True) for q in queries]
    np.testing.assert_allclose(ours, expected, rtol=1e-4, atol=1e-5)
    # A query whose own entry is archived is scored on the others alone: without
    # exclude_self it would count a distance of 0 among its k nearest.
    with_self = np.asarray(novelty(jnp.asarray(queries[:1]), jnp.asarray(archived), jnp.asarray(valid), k))
    np.testing.assert_allclose(with_self, [numpy_novelty(queries[0], archived, valid, k, False)], rtol=1e-4, atol=1e-5)


def test_nearest_distances_pads_with_inf_past_a_short_reference():
    """k larger than the reference: (n, k) still, the reference's distances ascending, then inf."""
    points = jnp.asarray([[0.0, 0.0], [3.0, 0.0]])
    reference = jnp.asarray([[1.0, 0.0], [0.0, 2.0], [5.0, 0.0]])
    distances = np.asarray(novelty_lib.nearest_distances(points, reference, jnp.asarray([True, True, True]), 7))
    assert distances.shape == (2, 7)
    np.testing.assert_allclose(distances[:, :3], [[1.0, 2.0, 5.0], [2.0, 2.0, np.sqrt(13.0)]], rtol=1e-6)
    assert np.all(np.isinf(distances[:, 3:]))
