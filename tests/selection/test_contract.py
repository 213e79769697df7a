"""The contract every registered algorithm keeps, checked over ``selection.ALGORITHMS`` and
the ablations, against NumPy and scikit-learn computations of the documented rules.

The runs are tests/tiny.py's tiny point-maze runs of every algorithm and ablation: each keeps
finite metrics of the right shape; its final state, probed by one small program each
(tests/selection/contract.py), selects, measures novelty and updates as the algorithm's
declaration in ``CONTRACT`` says. A registered algorithm without a declaration fails
:func:`test_every_registered_algorithm_declares_its_contract`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.metrics.pairwise import rbf_kernel
from sklearn.neighbors import NearestNeighbors

import edocs_jax as e
from edocs_jax import envs, loop
from edocs_jax.api import train_seeds
from edocs_jax.selection import ALGORITHMS
from tests.selection.contract import (
    CONTRACT,
    LAMBDA_RULES,
    REFERENCES,
    THOMPSON_PHASES,
    Declared,
    assert_same,
    probed,
    undeclared,
)
from tests.tiny import CASES, IDS, TINY, check_finite_metrics, run

# -- every run: finite metrics of the right shape, and what a config or env must give -----------


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_runs_with_finite_metrics_of_the_right_shape(case):
    check_finite_metrics(case)


def test_grid_algorithms_explain_what_they_need():
    with pytest.raises(ValueError, match="me_es needs a grid"):
        e.train(e.Config(algo="me_es", behavior="action", insert_threshold=0.05, **TINY))
    env = envs.make("point_maze")
    env.descriptor_bounds = None  # an env without the optional attribute
    with pytest.raises(ValueError, match="cvt_es .* needs its bounds"):
        e.train(e.Config(algo="cvt_es", **TINY), env=env)


def test_vmapped_seeds_match_single_runs():
    config = e.Config(algo="nsr_es", **TINY)
    batch = train_seeds(config, (0, 5))
    single = run(config)  # seed 0, shared with the parametrized case
    assert batch.metrics["best_reward"].shape == (2, 6)
    for key in ("best_reward", "mean_reward", "env_steps", "offspring_rewards", "selected", "lambdas"):
        np.testing.assert_allclose(batch.metrics[key][0], single.metrics[key], rtol=1e-5, atol=1e-5, err_msg=key)
    np.testing.assert_allclose(batch.run(0).archive.params, single.archive.params, rtol=1e-5, atol=1e-5)
    assert not np.allclose(batch.metrics["offspring_rewards"][0], batch.metrics["offspring_rewards"][1])


# -- the declarations -----------------------------------------------------------------------


def test_every_registered_algorithm_declares_its_contract():
    missing = undeclared(ALGORITHMS)
    assert not missing, f"registered without a declaration in tests/selection/contract.py's CONTRACT: {missing}"
    assert undeclared([*ALGORITHMS, "new_algo"]) == ["new_algo"]  # what a new algorithm would meet
    assert set(CONTRACT) == set(ALGORITHMS), f"declared but not registered: {set(CONTRACT) - set(ALGORITHMS)}"
    for name, declared in CONTRACT.items():
        assert declared.parents in ("archive", "population"), name
        assert declared.reference in REFERENCES, name
        assert declared.lambdas in LAMBDA_RULES or isinstance(declared.lambdas, float), name
        assert (declared.lambdas in ("thompson", "alternating")) == bool(declared.phases), name
        assert (declared.parents == "population") == (declared.population is not None), name
        assert (declared.population is None) == (declared.in_play is None), name
        assert (declared.reference == "novelty_log") == (declared.log_rows is not None), name


def numpy_novelty(points: np.ndarray, reference: np.ndarray, k: int) -> np.ndarray:
    """Eq. (1): mean distance to the k nearest reference rows (all of them when fewer)."""
    neighbours = NearestNeighbors(n_neighbors=min(k, len(reference))).fit(reference)
    distances, _ = neighbours.kneighbors(points)
    return distances.mean(1)


def numpy_dvd_det(embeddings: np.ndarray) -> float:
    """det of DvD-ES's RBF kernel (γ = 1/d) over per-feature z-scores clipped to [-2, 2]."""
    z = np.clip((embeddings - embeddings.mean(0)) / (embeddings.std(0) + 1e-8), -2.0, 2.0)
    return float(np.linalg.det(rbf_kernel(z, gamma=1.0 / embeddings.shape[1])))


def numpy_ucb_draws(counts: np.ndarray, totals: np.ndarray, draws: int, c: float) -> list[int]:
    """Eq. (7), one draw after another, each counted as pending (N and t grow, μ does not)."""
    counts = counts.astype(np.float64).copy()
    means = totals / np.maximum(counts, 1.0)
    arms = []
    for _ in range(draws):
        t = counts.sum() + 1.0
        with np.errstate(divide="ignore"):
            scores = np.where(counts > 0, means + c * np.sqrt(np.log(t) / counts), np.inf)
        arm = int(np.argmax(scores))
        arms.append(arm)
        counts[arm] += 1
    return arms


def reference_rows(declared: Declared, state) -> np.ndarray:
    if declared.reference == "archive":
        return np.asarray(state.archive.descriptors)[np.asarray(state.archive.valid)]
    log = state.algo.novelty_archive
    return np.asarray(log.descriptors)[: int(log.count)]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_selection_takes_the_documented_parents_in_range_with_the_documented_lambdas(case):
    config, ctx, result, state, _, (selection, *_) = probed(case)
    declared = CONTRACT[case[0]]
    n = ALGORITHMS[case[0]].num_parents(config)
    indices = np.asarray(selection.indices)
    assert indices.shape == (n,) and np.issubdtype(indices.dtype, np.integer)
    assert np.asarray(selection.params).shape == (n, ctx.policy.num_params)
    if declared.parents == "archive":
        archive = state.archive
        assert np.all((0 <= indices) & (indices < config.archive_size)) and np.asarray(archive.valid)[indices].all()
        source, rewards = np.asarray(archive.params), np.asarray(archive.rewards)
    else:
        population = declared.population(state.algo)
        source, rewards = np.asarray(population.params), np.asarray(population.rewards)
        assert np.all((0 <= indices) & (indices < declared.in_play(state.algo)))
        if case[0] == "dvd_es":
            assert indices.tolist() == list(range(config.num_selected))  # every agent, jointly
    np.testing.assert_array_equal(selection.params, source[indices])
    np.testing.assert_array_equal(selection.parent_rewards, rewards[indices])
    lambdas = np.asarray(selection.lambdas)
    assert lambdas.shape == (n,)
    rule = declared.lambdas
    if rule == "ucb":
        bandit = state.bandit
        expected = numpy_ucb_draws(np.asarray(bandit.counts), np.asarray(bandit.totals), n, config.ucb_c)
        assert len(set(expected)) > 1, "a state whose pending counts change no draw cannot tell them apart"
        assert np.asarray(selection.arms).tolist() == expected
        np.testing.assert_array_equal(lambdas, np.asarray(bandit.arms)[expected])
        if "fixed_lambda" in case[1]:
            assert np.all(lambdas == case[1]["fixed_lambda"])
    elif rule == "thompson":
        arms = np.asarray(selection.arms)
        assert np.all(arms == arms[0])  # one λ for the whole population
        np.testing.assert_array_equal(lambdas, np.asarray(state.algo.bandit.arms)[arms])
    elif rule == "alternating":
        exploit, explore = (length for _, length in declared.phases)
        np.testing.assert_array_equal(lambdas, float(int(state.iteration) % (exploit + explore) >= exploit))
    elif rule == "halves":
        assert sorted(lambdas.tolist()) == [0.0] * ((n + 1) // 2) + [1.0] * (n // 2)
    else:
        np.testing.assert_array_equal(lambdas, rule)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_the_perturbations_novelty_is_measured_against_the_documented_reference_with_k(case):
    config, ctx, _, state, descriptors, (selection, diversity, *_) = probed(case)
    declared = CONTRACT[case[0]]
    diversity = np.asarray(diversity)
    assert diversity.shape == descriptors.shape[:2]
    if declared.reference == "population":
        expected = [numpy_dvd_det(descriptors[:, j]) for j in range(descriptors.shape[1])]
        np.testing.assert_allclose(diversity, np.broadcast_to(expected, diversity.shape), rtol=1e-4, atol=1e-6)
        return
    reference = reference_rows(declared, state)
    k = config.novelty_k
    # More rows than k, or another k could give the same novelty.
    assert len(reference) > k, f"{len(reference)} reference rows cannot tell k = {k} from a larger k"
    flat = descriptors.reshape(-1, descriptors.shape[-1])
    expected = numpy_novelty(flat, reference, k).reshape(diversity.shape)
    np.testing.assert_allclose(diversity, expected, rtol=1e-5, atol=1e-6)
    # And not against the other reference, where there is one.
    if declared.reference == "novelty_log":
        other = np.asarray(state.archive.descriptors)[np.asarray(state.archive.valid)]
        assert not np.allclose(diversity, numpy_novelty(flat, other, k).reshape(diversity.shape), atol=1e-4)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_the_reproduction_shapes_on_the_algorithms_own_diversity(case, monkeypatch):
    """``loop.reproduce`` calls the algorithm's ``diversity`` (Eq. 1 against the archive where
    it has none); traced only, nothing compiled."""
    config, ctx, _, state, _, (selection, *_) = probed(case)
    algorithm = ALGORITHMS[case[0]]
    called = []

    def spy(original):
        def diversity(*args):
            called.append(original)
            return original(*args)

        return diversity

    if algorithm.diversity is None:
        expected = loop.novelty_diversity
        monkeypatch.setattr(loop, "novelty_diversity", spy(expected))
    else:
        algorithm = algorithm._replace(diversity=spy(algorithm.diversity))
        expected = ALGORITHMS[case[0]].diversity
    selection = jax.tree.map(jnp.asarray, selection)
    jax.eval_shape(lambda s, k: loop.reproduce(ctx, algorithm, s, selection, k), state, jax.random.key(0))
    assert called and all(f is expected for f in called), called


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_non_finite_offspring_change_no_state(case):
    _, _, _, state, _, (_, _, _, _, after_diverged) = probed(case)
    declared = CONTRACT[case[0]]
    for why, after in after_diverged.items():
        assert_same(after.archive, state.archive, f"archive after offspring with a non-finite {why}")
        assert_same(after.bandit, state.bandit, f"bandit after offspring with a non-finite {why}")
        if declared.bandit_on_nonfinite:
            assert_same(after.algo.population, state.algo.population, f"population, non-finite {why}")
        else:
            assert_same(after.algo, state.algo, f"the algorithm's state after offspring with a non-finite {why}")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_an_update_moves_only_what_was_in_play(case):
    config, _, _, state, _, (selection, _, children, after, _) = probed(case)
    declared = CONTRACT[case[0]]
    rows = np.asarray(selection.indices)
    child_params = np.asarray(children.params)
    # Archive: every slot either as it was or holding one of the offspring.
    before, now = state.archive, after.archive
    changed = [s for s in range(config.archive_size) if not all(
        np.array_equal(np.asarray(getattr(before, f))[s], np.asarray(getattr(now, f))[s])
        for f in ("params", "rewards", "descriptors", "valid", "order"))]
    assert len(changed) <= len(rows)
    for slot in changed:
        matches = np.flatnonzero((child_params == np.asarray(now.params)[slot]).all(1))
        assert len(matches) == 1, slot
        assert float(now.rewards[slot]) == float(children.rewards[matches[0]])
        np.testing.assert_array_equal(now.descriptors[slot], children.descriptors[matches[0]])
    if declared.population is not None:
        old, new = declared.population(state.algo), declared.population(after.algo)
        for row in range(np.asarray(old.params).shape[0]):
            if row in rows:
                np.testing.assert_array_equal(new.params[row], child_params[list(rows).index(row)])
                assert float(new.rewards[row]) == float(children.rewards[list(rows).index(row)])
            else:  # an agent not in play never moves
                np.testing.assert_array_equal(new.params[row], old.params[row])
                np.testing.assert_array_equal(new.descriptors[row], old.descriptors[row])
                assert float(new.rewards[row]) == float(old.rewards[row])
    if declared.log_rows is not None:
        old, new = state.algo.novelty_archive, after.algo.novelty_archive
        count = int(old.count)
        assert int(new.count) == count + len(rows)
        np.testing.assert_array_equal(new.descriptors[:count], old.descriptors[:count])
        np.testing.assert_array_equal(new.descriptors[count:count + len(rows)], children.descriptors)
    if declared.lambdas == "ucb":
        # Eq. (7)'s statistics: each arm drawn counts once more, with the gain over the parent
        # scaled by the archive's reward spread and clipped to [-1, 1] (§3.4).
        valid = np.asarray(before.valid)
        spread = np.asarray(before.rewards)[valid].max() - np.asarray(before.rewards)[valid].min()
        gains = np.clip((np.asarray(children.rewards) - np.asarray(selection.parent_rewards)) / spread, -1, 1)
        arms = np.asarray(selection.arms)
        m = len(np.asarray(state.bandit.arms))
        counts = np.asarray(state.bandit.counts) + np.bincount(arms, minlength=m)
        np.testing.assert_allclose(after.bandit.counts, counts)
        np.testing.assert_allclose(after.bandit.totals, np.asarray(state.bandit.totals)
                                   + np.bincount(arms, weights=gains, minlength=m), rtol=1e-5, atol=1e-6)
    else:
        assert_same(after.bandit, state.bandit, "the loop's bandit, which only EDO-CS and EDO-DOS use")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_over_a_whole_run_no_log_or_archive_wraps_or_loses_an_entry(case):
    config, ctx, result, _, _, _ = probed(case)
    declared = CONTRACT[case[0]]
    state, metrics = jax.device_get(result.state), result.metrics
    iterations, parents = metrics["selected"].shape
    # The sample-fair budget (paper §4): T ES generations in all, T' per parent an iteration.
    assert iterations * parents * config.generations_per_iteration == TINY["num_generations"]
    assert iterations == ctx.num_iterations == int(state.iteration) == len(metrics["iteration"])
    assert np.all(np.isfinite(metrics["offspring_rewards"]))  # so every offspring is logged
    archive = state.archive
    valid = np.asarray(archive.valid)
    orders = np.asarray(archive.order)[valid]
    assert len(set(orders.tolist())) == valid.sum() and np.all(orders < int(archive.next_order))
    selected = metrics["selected"]
    assert parents == ctx.num_parents == (1 if case[0] in ("vanilla_es", "nsr_es") else config.num_selected)
    bound = config.archive_size if declared.parents == "archive" else config.num_selected
    assert np.all((0 <= selected) & (selected < bound))
    if declared.log_rows is not None:
        log = state.algo.novelty_archive
        rows = declared.log_rows(config, iterations)
        # Sized for the run: every behaviour logged, none overwritten.
        assert int(log.count) == rows == np.asarray(log.descriptors).shape[0]
        logged = np.asarray(log.descriptors)
        kept = (np.asarray(declared.population(state.algo).descriptors) if declared.population
                else np.asarray(archive.descriptors)[valid])
        for behaviour in kept:  # every behaviour the algorithm holds is still in its log
            assert (logged == behaviour).all(1).any(), behaviour
    if declared.lambdas == "thompson":
        bandit = state.algo.bandit
        assert int(bandit.draws) == iterations and int(bandit.window_count) == iterations
        first_arm = THOMPSON_PHASES[0][1]
        np.testing.assert_array_equal(metrics["lambdas"][:first_arm], np.asarray(bandit.arms)[0])
    if declared.lambdas == "alternating":
        exploit, explore = (length for _, length in declared.phases)
        expected = (np.arange(iterations) % (exploit + explore) >= exploit).astype(float)
        np.testing.assert_array_equal(metrics["lambdas"], np.broadcast_to(expected[:, None], metrics["lambdas"].shape))
    if isinstance(declared.lambdas, float):
        np.testing.assert_array_equal(metrics["lambdas"], declared.lambdas)
