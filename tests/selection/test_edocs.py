"""EDO-CS (``selection/edocs.py``): clustering-based selection (paper Figure 1), its parents
drawn from their own clusters' best, and its update: the archive's insertion (§3.1) and the UCB
bandit's scaled gains (Eq. 7, §3.4), on hand-built archives and states (tests/selection/)."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax.bandits import ucb as bandit_lib
from edocs_jax.config import bandit_arms
from edocs_jax.loop import tell
from edocs_jax.selection import ALGORITHMS, edocs
from edocs_jax.state import Selection
from tests.selection import archives
from tests.selection.archives import figure1_archive, region_of
from tests.selection.scenes import (
    DIVERGED,
    DROPPED,
    FILLS_2,
    REPLACES_0,
    SCENE_AFTER_FOUR,
    P,
    adam_counts,
    assert_archive,
    make_archive,
    make_ctx,
    make_state,
    opt_states,
    scene,
    scene_offspring,
)


# BIRCH is left out: with scikit-learn's threshold (0.5, in descriptor units) it merges
# regions of this unit-square archive, the weakness Figure 5 reports for small archives.
@pytest.mark.parametrize("method", ["kmeans", "ward", "spectral"])
def test_clustering_based_selection_covers_all_four_regions(method):
    archive = figure1_archive()
    ctx = archives.make_ctx(num_selected=4, archive_size=40, clustering=method)
    state = types.SimpleNamespace(archive=archive, bandit=bandit_lib.init(jnp.asarray([0.0, 0.5])))
    picks = jax.jit(lambda key: edocs.select(ctx, state, key).indices)(jax.random.key(0))
    regions = region_of(np.asarray(archive.descriptors)[np.asarray(picks)])
    assert sorted(regions.tolist()) == [0, 1, 2, 3]
    assert int(picks[0]) == int(np.argmax(archive.rewards))  # the best policy comes first


@pytest.mark.parametrize("name", ["edocs", "edo_dos_pair", "edo_dos_det"])
def test_edocs_update_inserts_the_offspring_and_feeds_the_scaled_gains_to_their_arms(name):
    ctx = make_ctx(num_selected=4)
    bandit = bandit_lib.Bandit(arms=jnp.asarray([0.0, 0.5]), counts=jnp.asarray([1.0, 2.0]),
                               totals=jnp.asarray([0.5, -0.2]))
    state = make_state(scene(), bandit=bandit)
    # Parents of rewards 1, 2, 1.5, 0 drew arms 1, 0, 1, 0; the archive's reward spread was 4.
    selection = Selection(params=jnp.zeros((4, P)), opt_state=opt_states(4, 0), lambdas=jnp.asarray([0.5, 0, 0.5, 0]),
                          parent_rewards=jnp.asarray([1.0, 2.0, 1.5, 0.0]), indices=jnp.asarray([0, 1, 0, 1]),
                          arms=jnp.asarray([1, 0, 1, 0]), gain_scale=jnp.asarray(4.0))
    children = scene_offspring(REPLACES_0, FILLS_2, DROPPED, DIVERGED)
    after = jax.jit(lambda s: tell(ctx, ALGORITHMS[name], s, selection, children))(state)
    assert_archive(after.archive, SCENE_AFTER_FOUR)
    # Gains 8, -1.5, -0.5, NaN; over the spread 4: 2 (clipped to 1), -0.375, -0.125, skipped.
    # Arm 1 gets 1 and -0.125; arm 0 gets -0.375.
    np.testing.assert_allclose(after.bandit.counts, [1.0 + 1, 2.0 + 2])
    np.testing.assert_allclose(after.bandit.totals, [0.5 - 0.375, -0.2 + 1.0 - 0.125], rtol=1e-6)
    np.testing.assert_array_equal(after.bandit.arms, [0.0, 0.5])
    # With a fixed λ the bandit's arms are all that λ (config.bandit_arms), so whatever it
    # draws is that λ; the archive is updated the same, and the arms stay that λ.
    fixed = make_ctx(num_selected=4, fixed_lambda=0.5)
    assert bandit_arms(fixed.config) == (0.5, 0.5) and bandit_arms(ctx.config) == (0.0, 0.5)
    fixed_state = make_state(scene(), bandit=bandit.replace(arms=jnp.asarray(bandit_arms(fixed.config))))
    after = jax.jit(lambda s: tell(fixed, ALGORITHMS[name], s, selection, children))(fixed_state)
    assert_archive(after.archive, SCENE_AFTER_FOUR)
    np.testing.assert_array_equal(after.bandit.arms, [0.5, 0.5])


# 12 slots in 4 clusters (labels), slot 11 empty. Rewards are distinct; M = 2.
LABELS = np.array([0, 0, 0, 1, 1, 1, 1, 2, 3, 3, 3, -1])


REWARDS = np.array([5.0, 3.0, 4.0, 9.0, 1.0, 8.5, 7.0, 2.0, 0.5, 6.0, 0.7, 99.0])


VALID = np.arange(12) < 11


def cluster_m_best(cluster, m=2):
    members = np.flatnonzero((LABELS == cluster) & VALID)
    return set(members[np.argsort(-REWARDS[members])][:m].tolist())


def test_edocs_non_best_picks_come_from_their_own_clusters_m_best():
    picks = jax.jit(jax.vmap(lambda key: edocs.clustering_selection(
        key, jnp.asarray(LABELS), jnp.asarray(REWARDS), jnp.asarray(VALID), 4, 2)))(
        jax.random.split(jax.random.key(0), 200))
    picks = np.asarray(picks)
    assert np.all(picks[:, 0] == 3)  # the best valid policy (slot 11 is empty), of cluster 1
    # The others: clusters 0, 2, 3 in order, each pick among its own cluster's 2 best;
    # cluster 2 has one member, which it always gives.
    for column, cluster in zip((1, 2, 3), (0, 2, 3)):
        seen = set(picks[:, column].tolist())
        assert seen == cluster_m_best(cluster), (cluster, seen)  # every one of the M best is drawn
    # Cluster 3 empty (its members relabelled to cluster 0): its pick is drawn from the
    # archive's 2 best, {3 (9.0), 5 (8.5)}.
    labels = np.where(LABELS == 3, 0, LABELS)
    picks = np.asarray(jax.jit(jax.vmap(lambda key: edocs.clustering_selection(
        key, jnp.asarray(labels), jnp.asarray(REWARDS), jnp.asarray(VALID), 4, 2)))(
        jax.random.split(jax.random.key(1), 200)))
    assert np.all(picks[:, 0] == 3)
    assert set(picks[:, 1].tolist()) == {9, 0}  # cluster 0 now holds slot 9 (6.0) and 0 (5.0)
    assert set(picks[:, 2].tolist()) == {7}
    assert set(picks[:, 3].tolist()) == {3, 5}


def test_edocs_select_takes_archive_policies_with_fresh_adam_states_and_the_bandits_lambdas():
    # Four tight, far-apart pairs: K-means finds them; slots 8 and 9 are empty.
    descriptors = np.array([[0, 0], [0, 0.01], [5, 0], [5, 0.01], [0, 5], [0, 5.01], [5, 5], [5, 5.01],
                            [2, 2], [3, 3]], np.float32)
    rewards = np.array([1.0, 2.0, 3.0, 0.5, -1.0, 0.0, 7.0, 6.0, 50.0, 50.0])
    valid = np.arange(10) < 8
    archive = make_archive(rewards, descriptors, valid)
    bandit = bandit_lib.Bandit(arms=jnp.asarray([0.0, 0.5]), counts=jnp.asarray([4.0, 1.0]),
                               totals=jnp.asarray([1.2, 0.2]))
    ctx = make_ctx(num_selected=4, archive_size=10)
    state = make_state(archive, bandit=bandit)
    selection = jax.jit(lambda key: edocs.select(ctx, state, key))(jax.random.key(0))
    indices = np.asarray(selection.indices)
    assert indices[0] == 6  # the best valid policy
    assert sorted(indices[1:] // 2) == [0, 1, 2]  # one of each other pair, never an empty slot
    np.testing.assert_array_equal(selection.params, np.asarray(archive.params)[indices])
    np.testing.assert_array_equal(selection.parent_rewards, rewards[indices].astype(np.float32))
    assert np.all(adam_counts(selection.opt_state) == 0)
    np.testing.assert_array_equal(np.asarray(selection.opt_state[1][0].mu), 0.0)
    # Eq. (7) with pending counts, by hand (c = ucb_c): means 0.3 and 0.2 (arms 1, 1, 1, 0
    # for the default c = 2.83).
    c = ctx.config.ucb_c
    counts, arms = np.array([4.0, 1.0]), []
    for _ in range(4):
        t = counts.sum() + 1
        arm = int(np.argmax(np.array([0.3, 0.2]) + c * np.sqrt(np.log(t) / counts)))
        arms.append(arm)
        counts[arm] += 1
    np.testing.assert_array_equal(selection.arms, arms)
    np.testing.assert_array_equal(selection.lambdas, np.array([0.0, 0.5])[arms])
    assert float(selection.gain_scale) == pytest.approx(7.0 - (-1.0))  # the valid rewards' spread
