"""DvD-ES's Thompson-sampling bandit over λ (Parker-Holder et al. 2020).

One λ for the whole population per iteration, from the arms ``Config.lambda_arms`` (DvD uses
{0, 0.5}, our default): Beta(1, 1) priors; the first iteration uses the first arm, the next
``RANDOM_ITERATIONS`` draw arms uniformly, then each arm is drawn from its Beta posterior.
The feedback of the arm used in an iteration is 1 if the population's mean reward afterwards
exceeds the best mean reward of the previous ``FEEDBACK_LOOKBACK`` iterations (0.5 on a tie,
0 otherwise), and the posteriors count the last ``FEEDBACK_WINDOW`` feedbacks. (The public
code's pandas windows leave out the iteration just before the arm's; we include it.)
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

RANDOM_ITERATIONS = 5  # DvD's bandit: arms drawn uniformly for its first iterations (``prev``)


FEEDBACK_LOOKBACK = 5  # an arm succeeds if the reward beats the best of this many before it


FEEDBACK_WINDOW = 50  # the posteriors count this many latest feedbacks (``window``)


@flax.struct.dataclass
class ThompsonBandit:
    arms: jax.Array  # (m,) values of λ
    window_arms: jax.Array  # (W,) int: arms of the latest feedbacks (ring)
    window_feedback: jax.Array  # (W,) in {0, 0.5, 1}
    window_count: jax.Array  # () int: feedbacks recorded
    recent_rewards: jax.Array  # (FEEDBACK_LOOKBACK,) the latest mean rewards, -inf before any
    draws: jax.Array  # () int: iterations so far (arms drawn)


def init(arms: jax.Array, initial_reward: jax.Array) -> ThompsonBandit:
    recent = jnp.full((FEEDBACK_LOOKBACK,), -jnp.inf).at[-1].set(initial_reward)
    return ThompsonBandit(
        arms=jnp.asarray(arms, jnp.float32),
        window_arms=jnp.zeros((FEEDBACK_WINDOW,), jnp.int32),
        window_feedback=jnp.zeros((FEEDBACK_WINDOW,)),
        window_count=jnp.zeros((), jnp.int32),
        recent_rewards=recent,
        draws=jnp.zeros((), jnp.int32),
    )


def posteriors(bandit: ThompsonBandit) -> tuple[jax.Array, jax.Array]:
    """(a, b) of each arm's Beta posterior over the feedback window."""
    m = bandit.arms.shape[0]
    recorded = jnp.arange(FEEDBACK_WINDOW) < jnp.minimum(bandit.window_count, FEEDBACK_WINDOW)
    onehot = jax.nn.one_hot(bandit.window_arms, m) * recorded[:, None]
    successes = onehot.T @ bandit.window_feedback
    return 1.0 + successes, 1.0 + jnp.sum(onehot, 0) - successes


def draw(bandit: ThompsonBandit, key: jax.Array) -> jax.Array:
    """() the arm of this iteration: the first arm at first, then uniform, then Thompson."""
    uniform_key, beta_key = jax.random.split(key)
    a, b = posteriors(bandit)
    thompson = jnp.argmax(jax.random.beta(beta_key, a, b))
    uniform = jax.random.randint(uniform_key, (), 0, bandit.arms.shape[0])
    arm = jnp.where(bandit.draws <= RANDOM_ITERATIONS, uniform, thompson)
    return jnp.where(bandit.draws == 0, 0, arm).astype(jnp.int32)


def update(bandit: ThompsonBandit, arm: jax.Array, mean_reward: jax.Array) -> ThompsonBandit:
    """Records the feedback of ``arm``, used this iteration, given the mean reward after it."""
    finite = jnp.isfinite(mean_reward)
    best_before = jnp.max(bandit.recent_rewards)
    feedback = (jnp.sign(mean_reward - best_before) + 1.0) / 2.0
    slot = bandit.window_count % FEEDBACK_WINDOW
    bandit = bandit.replace(
        window_arms=bandit.window_arms.at[slot].set(jnp.where(finite, arm, bandit.window_arms[slot])),
        window_feedback=bandit.window_feedback.at[slot].set(
            jnp.where(finite, feedback, bandit.window_feedback[slot])
        ),
        window_count=bandit.window_count + finite.astype(jnp.int32),
        recent_rewards=jnp.where(
            finite, jnp.concatenate([bandit.recent_rewards[1:], mean_reward[None]]), bandit.recent_rewards
        ),
        draws=bandit.draws + 1,
    )
    return bandit


__all__ = [
    "FEEDBACK_LOOKBACK", "FEEDBACK_WINDOW", "RANDOM_ITERATIONS", "ThompsonBandit",
    "draw", "init", "posteriors", "update",
]
