"""Table 5's runs as one program: EDO-CS with the bandit, with λ fixed at 0 and at 0.5, each
over the same seeds, vmapped together by ``train_variants``; each run's result must equal
its run alone (``train_seeds`` of its own config)."""

import jax
import numpy as np
import pytest

from edocs_jax import Config
from edocs_jax.api import train_seeds, train_variants
from edocs_jax.config import bandit_arms

TINY = dict(num_generations=24, generations_per_iteration=2, num_selected=2, archive_size=6, novelty_k=2,
            num_pairs=3, episode_length=10, hidden_sizes=(4,), kmeans_steps=3, kmeans_restarts=1, quiet=True)
SEEDS = (3, 4)
CONFIGS = [Config(**TINY), Config(**TINY, fixed_lambda=0.0), Config(**TINY, fixed_lambda=0.5)]


@pytest.fixture(scope="module")
def together():
    return train_variants(CONFIGS, SEEDS)


def test_a_fixed_lambda_is_a_bandit_whose_arms_all_equal_it():
    assert bandit_arms(CONFIGS[0]) == (0.0, 0.5)
    assert bandit_arms(CONFIGS[2]) == (0.5, 0.5)
    assert bandit_arms(Config(**TINY, lambda_arms=(0.0, 0.25, 0.5), fixed_lambda=1.0)) == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("variant", range(len(CONFIGS)))
def test_each_run_of_one_program_equals_its_run_alone(together, variant):
    alone = train_seeds(CONFIGS[variant], SEEDS)
    run = together[variant]
    assert run.seeds == SEEDS and run.config.fixed_lambda == CONFIGS[variant].fixed_lambda
    assert run.metrics.keys() == alone.metrics.keys()
    # Bit for bit on the CPU (on an accelerator, within float reassociation of the wider batch).
    for name, rows in alone.metrics.items():
        np.testing.assert_array_equal(run.metrics[name], rows, err_msg=name)
    for x, y in zip(jax.tree.leaves(run.archive), jax.tree.leaves(alone.archive), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # What tells the variants apart: λ of every selected policy.
    lambdas = set(np.unique(run.metrics["lambdas"]).tolist())
    assert lambdas == ({0.0, 0.5} if CONFIGS[variant].fixed_lambda is None else {CONFIGS[variant].fixed_lambda})


def test_the_variants_run_differently(together):
    assert not np.array_equal(together[1].archive.params, together[2].archive.params)


def test_configs_differing_in_more_than_data_are_refused():
    with pytest.raises(ValueError, match="config 1 differs from config 0 in sigma; runs in one program may differ "
                                         "only in fixed_lambda"):
        train_variants([Config(**TINY), Config(**TINY, sigma=0.1)], SEEDS)
    with pytest.raises(ValueError, match="writes no metrics_path or tensorboard_dir"):
        streamed = dict(TINY, metrics_path="m.jsonl")
        train_variants([Config(**streamed), Config(**streamed, fixed_lambda=0.0)], SEEDS)
    with pytest.raises(ValueError, match="at least one config"):
        train_variants([], SEEDS)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_checkpoint_of_the_variants_resumes_them_and_refuses_other_arms(together, tmp_path):
    configs = [c.replace(checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=2, log_every=2) for c in CONFIGS]
    stopped = train_variants(configs, SEEDS, on_chunk=lambda done, state: done >= 2)
    assert not stopped[0].finished
    resumed = train_variants(configs, SEEDS, resume=True)
    for a, b in zip(resumed, together, strict=True):
        np.testing.assert_array_equal(a.metrics["best_reward"], b.metrics["best_reward"])
        np.testing.assert_array_equal(a.archive.params, b.archive.params)
    from edocs_jax.checkpoint import CheckpointError

    swapped = [configs[0], configs[2], configs[1]]
    with pytest.raises(CheckpointError, match="arms"):
        train_variants(swapped, SEEDS, resume=True)


# -- Vanilla ES in NSR-ES's program ----------------------------------------------------------

ONE_PARENT = [Config(**TINY, algo="nsr_es"), Config(**TINY, algo="vanilla_es")]


@pytest.fixture(scope="module")
def one_parent():
    return train_variants(ONE_PARENT, SEEDS)


@pytest.mark.parametrize("variant", range(len(ONE_PARENT)))
def test_vanilla_es_beside_nsr_es_in_one_program_equals_each_run_alone(one_parent, variant):
    alone = train_seeds(ONE_PARENT[variant], SEEDS)
    run = one_parent[variant]
    assert run.config.algo == ONE_PARENT[variant].algo
    assert run.metrics.keys() == alone.metrics.keys()
    for name, rows in alone.metrics.items():
        np.testing.assert_array_equal(run.metrics[name], rows, err_msg=name)
    for x, y in zip(jax.tree.leaves(run.archive), jax.tree.leaves(alone.archive), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_hosted_vanilla_es_runs_are_vanilla_es(one_parent):
    nsr, vanilla = one_parent
    # Vanilla ES: always agent 0, on reward alone; NSR-ES: agents drawn by novelty, w = 0.5.
    assert np.all(vanilla.metrics["selected"] == 0) and np.all(vanilla.metrics["lambdas"] == 0.0)
    assert np.all(nsr.metrics["lambdas"] == 0.5) and len(np.unique(nsr.metrics["selected"])) > 1
    np.testing.assert_array_equal(np.asarray(vanilla.state.algo.run.agents), [1, 1])
    # Its agents not in play never move: they still behave as they did at the warm-up, when
    # their behaviours became the novelty archive's first entries.
    algo, k = vanilla.state.algo, ONE_PARENT[1].num_selected
    np.testing.assert_array_equal(
        np.asarray(algo.population.descriptors[:, 1:]), np.asarray(algo.novelty_archive.descriptors[:, 1:k])
    )
    moved = np.asarray(algo.population.descriptors[:, 0]) != np.asarray(algo.novelty_archive.descriptors[:, 0])
    assert moved.any()


def test_only_a_hosted_algorithm_shares_a_program():
    with pytest.raises(ValueError, match="edocs, vanilla_es cannot run in one program; algorithms that can: "
                                         "nsr_es with vanilla_es"):
        train_variants([Config(**TINY), Config(**TINY, algo="vanilla_es")], SEEDS)
    with pytest.raises(ValueError, match="config 1 differs from config 0 in sigma"):
        train_variants([ONE_PARENT[0], ONE_PARENT[1].replace(sigma=0.1)], SEEDS)
