"""The UCB bandit that sets λ of Eq. (2) for each selected policy (paper §3.4, Eq. 7).

Arms are the candidate values of λ; an arm's reward is the gain in reward that a policy
made during its update with that λ. Raw gains are in task units (hundreds on MuJoCo), so
the caller scales them (see :func:`scale_gains`) before :func:`update`.

K policies draw their arms in one iteration before any gain is known. Plain Eq. (7) would
give all K the same arm, so the draws are sequential with *pending* counts: after each
draw the chosen arm's count N and the total t grow by one, the mean μ does not. With
two arms this spreads a fresh bandit's first draws over both arms, and later draws go to
the arm of larger upper bound in proportion to its lead.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Bandit:
    arms: jax.Array  # (m,) the values of λ
    counts: jax.Array  # (m,) N_t(λ_i): number of updates made with each arm
    totals: jax.Array  # (m,) sum of the scaled gains observed for each arm


def init(arms: jax.Array) -> Bandit:
    arms = jnp.asarray(arms, jnp.float32)
    return Bandit(arms=arms, counts=jnp.zeros(arms.shape), totals=jnp.zeros(arms.shape))


def ucb_scores(means: jax.Array, counts: jax.Array, t: jax.Array, c: float) -> jax.Array:
    """Eq. (7): μ + c sqrt(ln t / N); an arm never drawn scores +inf."""
    bonus = c * jnp.sqrt(jnp.log(jnp.maximum(t, 1.0)) / jnp.maximum(counts, 1e-12))
    return jnp.where(counts > 0, means + bonus, jnp.inf)


def select(bandit: Bandit, num_draws: int, c: float) -> jax.Array:
    """Draws ``num_draws`` arm indices by Eq. (7) with pending counts (module docstring)."""
    means = bandit.totals / jnp.maximum(bandit.counts, 1.0)

    def draw(counts, _):
        # t counts the draws so far, this one included (Eq. 7's t starts at 1).
        arm = jnp.argmax(ucb_scores(means, counts, jnp.sum(counts) + 1.0, c))
        return counts.at[arm].add(1.0), arm

    _, arms = jax.lax.scan(draw, bandit.counts, None, length=num_draws)
    return arms


def update(bandit: Bandit, arms: jax.Array, gains: jax.Array) -> Bandit:
    """Adds each finite gain to the arm that produced it; non-finite gains are skipped."""
    finite = jnp.isfinite(gains)
    onehot = jax.nn.one_hot(arms, bandit.arms.shape[0]) * finite[:, None]
    return bandit.replace(
        counts=bandit.counts + jnp.sum(onehot, 0),
        totals=bandit.totals + jnp.sum(onehot * jnp.where(finite, gains, 0.0)[:, None], 0),
    )


def scale_gains(gains: jax.Array, reward_spread: jax.Array) -> jax.Array:
    """Gains divided by the archive's reward spread (max - min), clipped to [-1, 1].

    This makes c task-independent: a gain as large as the whole archive's range scores 1.
    """
    return jnp.clip(gains / jnp.maximum(reward_spread, 1e-8), -1.0, 1.0)
