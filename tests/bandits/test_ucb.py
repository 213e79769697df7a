"""The UCB bandit against Eq. (7) computed by hand."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax.bandits import ucb as bandit_lib


def test_untried_arms_come_first():
    bandit = bandit_lib.init(jnp.asarray([0.0, 0.5]))
    arms = np.asarray(bandit_lib.select(bandit, 2, c=1.0))
    assert sorted(arms.tolist()) == [0, 1]


def test_scores_match_equation_7_by_hand():
    bandit = bandit_lib.init(jnp.asarray([0.0, 0.5, 1.0]))
    bandit = bandit_lib.update(bandit, jnp.asarray([0, 0, 1, 2]), jnp.asarray([0.2, 0.4, 0.9, -0.5]))
    # means 0.3, 0.9, -0.5; counts 2, 1, 1; next draw t = 4 + 1.
    c = 0.7
    scores = np.asarray(bandit_lib.ucb_scores(bandit.totals / bandit.counts, bandit.counts, jnp.asarray(5.0), c))
    bonus = [c * math.sqrt(math.log(5) / n) for n in (2, 1, 1)]
    expected = [0.3 + bonus[0], 0.9 + bonus[1], -0.5 + bonus[2]]
    np.testing.assert_allclose(scores, expected, rtol=1e-5)
    assert int(bandit_lib.select(bandit, 1, c)[0]) == int(np.argmax(expected))


def test_sequential_draws_use_pending_counts():
    # Hand-run of the pending-count rule: arm 0 mean 0.5 (N=4), arm 1 mean 0.4 (N=1), c = 0.1.
    bandit = bandit_lib.init(jnp.asarray([0.0, 0.5]))
    bandit = bandit.replace(counts=jnp.asarray([4.0, 1.0]), totals=jnp.asarray([2.0, 0.4]))
    c, means, counts, expected = 0.1, np.asarray([0.5, 0.4]), np.asarray([4.0, 1.0]), []
    for _ in range(6):
        t = counts.sum() + 1
        arm = int(np.argmax(means + c * np.sqrt(np.log(t) / counts)))
        expected.append(arm)
        counts[arm] += 1
    assert np.asarray(bandit_lib.select(bandit, 6, c)).tolist() == expected
    assert len(set(expected)) == 2  # the pending counts do spread the draws


def test_update_skips_nonfinite_gains():
    bandit = bandit_lib.init(jnp.asarray([0.0, 0.5]))
    bandit = bandit_lib.update(bandit, jnp.asarray([0, 1, 1]), jnp.asarray([0.5, jnp.nan, 0.25]))
    np.testing.assert_allclose(np.asarray(bandit.counts), [1, 1])
    np.testing.assert_allclose(np.asarray(bandit.totals), [0.5, 0.25])


@pytest.mark.parametrize("gain,spread,expected", [(50.0, 100.0, 0.5), (-300.0, 100.0, -1.0), (3.0, 0.0, 1.0)])
def test_gain_scaling(gain, spread, expected):
    assert float(bandit_lib.scale_gains(jnp.asarray(gain), jnp.asarray(spread))) == pytest.approx(expected)
