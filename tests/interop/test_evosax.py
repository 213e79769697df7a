"""evosax strategies as the optimiser of every algorithm (``Config.optimizer``, ``edocs_jax.strategies``).

- the sign: evosax minimises, J is ascended; a strategy told J through
  :func:`~edocs_jax.strategies.told_fitness` climbs a reward, and one told J itself descends it;
- the contract: every registered algorithm runs with two strategies on the tiny point maze of
  ``tests/tiny.py`` and keeps the contract's checks of those runs (``check_finite_metrics``: metric
  shapes, finite values, the sample-fair env steps); the default suite runs each algorithm with one of the two, the slow
  suite the whole matrix;
- evosax's Open-ES against ours (``edocs_jax.es``): told the same J they are the same estimator
  (antithetic pairs, centered ranks, Adam at η), so from the same noise their parameters agree to
  float precision on a quadratic, and on the point maze they reach the same quality;
- checkpoints: a run stopped and resumed with strategy states in its loop state equals the run
  that went through, bit for bit (CPU);
- full CMA-ES is refused in one line where its P × P covariance does not fit.

evosax is an optional extra (``pip install -e ".[evosax]"``); without it this module skips.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import edocs_jax as e
from edocs_jax import es, strategies
from edocs_jax.selection import ALGORITHMS
from tests.helpers import assert_stopped_and_resumed_is_the_run_through
from tests.tiny import TINY, check_finite_metrics, run

pytest.importorskip("evosax")
pytestmark = pytest.mark.extras

TWO = ("SNES", "Sep-CMA-ES")
"""The contract's strategies: a natural-gradient ES and a diagonal CMA-ES, both O(P) per parent."""


def quadratic_reward(target: jax.Array):
    return jax.vmap(lambda x: -jnp.sum((x - target) ** 2))


def climb(strategy: strategies.Strategy, reward, start: jax.Array, generations: int, tell=None) -> jax.Array:
    """The strategy's mean after ``generations`` asked and told on ``reward`` (J = the reward)."""
    tell = tell or strategy.tell

    def generation(state, key):
        ask_key, tell_key = jax.random.split(key)
        population, state = strategy.ask(ask_key, state)
        return tell(tell_key, population, reward(population), state), None

    keys = jax.random.split(jax.random.key(0), generations)
    state, _ = jax.lax.scan(generation, strategy.init(start), keys)
    return strategy.mean(state)


# -- the sign ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["Open-ES", "SNES"])
def test_a_strategy_told_j_climbs_the_reward_and_the_sign_is_needed(name):
    assert float(strategies.told_fitness(jnp.asarray(2.0))) == -2.0
    target = jnp.linspace(-1.0, 1.0, 6)
    reward = quadratic_reward(target)
    strategy = strategies.make(name, num_params=6, num_pairs=8, sigma=0.1, learning_rate=0.05, l2_coeff=0.0)
    start = jnp.zeros(6)
    climbed = climb(strategy, reward, start, 150)
    assert float(reward(climbed[None])[0]) > 0.05 * float(reward(start[None])[0])  # 95% of the way up
    # Told J itself (no negation), evosax minimises the reward: the mean moves away.
    unsigned = lambda k, p, f, s: strategy.algorithm.tell(k, p, f, s, strategy.params)[0]  # noqa: E731
    descended = climb(strategy, reward, start, 150, tell=unsigned)
    assert float(reward(descended[None])[0]) < float(reward(start[None])[0])


# -- every algorithm, two strategies ----------------------------------------------------------


def contract_cases(slow: bool) -> list:
    """(algo, strategy): in the default suite each algorithm with one of :data:`TWO` in turn,
    in the slow suite each algorithm with the other one too."""
    names = sorted(ALGORITHMS)
    return [(algo, TWO[(i + slow) % 2]) for i, algo in enumerate(names)]


def check_run(algo: str, optimizer: str) -> None:
    check_finite_metrics((algo, {"optimizer": optimizer}))
    result = run(e.Config(algo=algo, optimizer=optimizer, **TINY))
    assert result.config.optimizer == optimizer


@pytest.mark.parametrize("case", contract_cases(False), ids=lambda c: f"{c[0]}-{c[1]}")
def test_every_algorithm_runs_with_an_evosax_strategy(case):
    check_run(*case)


@pytest.mark.slow
@pytest.mark.parametrize("case", contract_cases(True), ids=lambda c: f"{c[0]}-{c[1]}")
def test_every_algorithm_runs_with_the_other_evosax_strategy(case):
    check_run(*case)


def test_population_algorithms_carry_the_strategy_state_across_iterations():
    result = run(e.Config(algo="nsr_es", optimizer="SNES", **TINY))
    population = result.state.algo.population
    agents = population.params.shape[0]
    # One SNES state per agent, its mean the agent's parameters, its std adapted from σ.
    np.testing.assert_array_equal(np.asarray(population.opt_state.mean), np.asarray(population.params))
    assert population.opt_state.std.shape == population.params.shape
    # NSR-ES trains the one agent it samples each iteration: the 6 iterations of T' = 1 advance
    # the agents' counters by 6 in all, each agent's by the iterations it was trained.
    counters = np.asarray(population.opt_state.generation_counter)
    assert counters.sum() == 6 and counters.shape == (agents,)
    assert agents == TINY["num_selected"]


# -- evosax's Open-ES and ours ------------------------------------------------------------------


def test_open_es_and_ours_are_the_same_estimator_on_a_quadratic():
    """From the same keys both draw the same noise; told the same centered-rank J, evosax's
    Open-ES at η and σ steps where ours steps: the parameters after 200 generations agree to
    1e-4, and both end within 0.05 of the optimum's reward."""
    dim, pairs, sigma, eta = 5, 16, 0.1, 0.05
    target = jnp.asarray([0.5, -1.0, 2.0, 0.0, 1.0])
    reward = quadratic_reward(target)
    optimizer = es.make_optimizer(eta)
    strategy = strategies.make("Open-ES", dim, pairs, sigma, eta, 0.0)

    def ours(carry, key):
        params, opt_state = carry
        params, opt_state, _ = es.step(key, optimizer, params, opt_state, reward, pairs, sigma)
        return (params, opt_state), params

    def theirs(state, key):
        population, state = strategy.ask(key, state)
        state = strategy.tell(key, population, es.shape(reward(population), "centered_ranks"), state)
        return state, strategy.mean(state)

    keys = jax.random.split(jax.random.key(3), 200)
    start = jnp.zeros(dim)
    _, ours_path = jax.lax.scan(ours, (start, optimizer.init(start)), keys)
    _, theirs_path = jax.lax.scan(theirs, strategy.init(start), keys)
    np.testing.assert_allclose(np.asarray(theirs_path), np.asarray(ours_path), atol=1e-4)
    for path in (ours_path, theirs_path):
        assert float(reward(path[-1:])[0]) > -0.05


MAZE = dict(
    env="point_maze", algo="vanilla_es", num_generations=40, generations_per_iteration=4, num_selected=1,
    archive_size=4, novelty_k=2, num_pairs=16, episode_length=50, hidden_sizes=(8,), log_every=10, quiet=True,
)
MAZE_SEEDS = (0, 1, 2, 3)
MAZE_TOLERANCE = 0.15
"""How far apart the two optimisers' mean best rewards over :data:`MAZE_SEEDS` may be on the
point maze (rewards are negative distances to the goal, the random start at about -1.3): a
tenth of the climb they make from the warm-up, and beyond four seeds' spread of either."""


@pytest.fixture(scope="module")
def maze_runs():
    return {
        optimizer: e.train_seeds(e.Config(**MAZE, optimizer=optimizer), MAZE_SEEDS)
        for optimizer in ("openai_es", "Open-ES")
    }


def test_open_es_and_ours_reach_the_same_quality_on_the_point_maze(maze_runs):
    start, final = {}, {}
    for optimizer, result in maze_runs.items():
        best = np.asarray(result.metrics["best_reward"])  # (seeds, iterations)
        start[optimizer], final[optimizer] = best[:, 0].mean(), best[:, -1].mean()
        assert final[optimizer] > start[optimizer], optimizer  # both climb
    assert abs(final["Open-ES"] - final["openai_es"]) < MAZE_TOLERANCE, final


# -- checkpoints --------------------------------------------------------------------------------


def test_a_run_stopped_and_resumed_with_strategy_states_equals_the_run_through(tmp_path):
    config = e.Config(algo="nsr_es", optimizer="SNES", **{**TINY, "num_generations": 12}, checkpoint_every=2)
    assert_stopped_and_resumed_is_the_run_through(config, tmp_path, stop_at=4)


# -- full CMA-ES ------------------------------------------------------------------------------


def test_full_cma_es_runs_where_its_covariance_fits_and_is_refused_in_one_line_where_not():
    strategies.check_covariance_fits("CMA-ES", 1_000, 5, 10**9)  # 60 MB of 1 GB
    strategies.check_covariance_fits("Sep-CMA-ES", 10**6, 5, 10**9)  # O(P): never refused
    with pytest.raises(ValueError, match=r"^Config\.optimizer = 'CMA-ES' is invalid for policies of 100,000 "
                                         r"parameters: .* needs 600 GB, more than the 1 GB there is; use Sep-CMA-ES"):
        strategies.check_covariance_fits("CMA-ES", 100_000, 5, 10**9)
    with pytest.raises(ValueError, match="CMA-ES"):
        strategies.check_covariance_fits("CMA-ES", 50_000, 1, 10**15)  # P² past evosax's int32 count
    with pytest.raises(ValueError, match="invalid for policies of"):
        e.train(e.Config(optimizer="CMA-ES", **{**TINY, "hidden_sizes": (20_000,)}))
