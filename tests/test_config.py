"""Config validation: every bad value is a ValueError naming the field and the valid range."""

import dataclasses

import pytest

import edocs_jax
from edocs_jax import Config
from edocs_jax.config import VALID
from edocs_jax.selection import ALGORITHMS, num_iterations


@pytest.mark.parametrize(
    "changes,field,hint",
    [
        (dict(num_selected=30, archive_size=20, num_generations=3000), "num_selected", "archive_size"),
        (dict(candidates_per_cluster=0), "candidates_per_cluster", ">= 1"),
        (dict(candidates_per_cluster=25, archive_size=20), "candidates_per_cluster", "archive_size"),
        (dict(num_generations=105, generations_per_iteration=10), "num_generations", "multiple"),
        (dict(sigma=0.0), "sigma", "> 0"),
        (dict(sigma=-0.1), "sigma", "> 0"),
        (dict(sigma=float("nan")), "sigma", "finite"),
        (dict(learning_rate=-1.0), "learning_rate", "> 0"),
        (dict(novelty_k=20, archive_size=20), "novelty_k", "< archive_size"),
        (dict(novelty_k=0), "novelty_k", ">= 1"),
        (dict(algo="no_such_algo"), "algo", "edocs"),
        (dict(lambda_arms=()), "lambda_arms", "[0, 1]"),
        (dict(lambda_arms=(0.0, 1.5)), "lambda_arms", "[0, 1]"),
        (dict(ucb_c=0.0), "ucb_c", "> 0"),
        (dict(num_pairs=0), "num_pairs", ">= 1"),
        (dict(num_pairs=2.5), "num_pairs", "integer"),
        (dict(archive_size=0), "archive_size", ">= 1"),
        (dict(generations_per_iteration=0), "generations_per_iteration", ">= 1"),
        (dict(eval_episodes=0), "eval_episodes", ">= 1"),
        (dict(episode_length=0), "episode_length", ">= 1"),
        (dict(insert_threshold=-1.0), "insert_threshold", ">= 0"),
        (dict(l2_coeff=-0.1), "l2_coeff", ">= 0"),
        (dict(hidden_sizes=(32, 0)), "hidden_sizes", ">= 1"),
        (dict(behavior="pixels"), "behavior", "final_state"),
        (dict(fitness_shaping="softmax"), "fitness_shaping", "centered_ranks"),
        (dict(log_every=0), "log_every", ">= 1"),
    ],
)
def test_invalid_values_name_the_field(changes, field, hint):
    with pytest.raises(ValueError) as error:
        Config(**changes)
    message = str(error.value)
    assert f"Config.{field}" in message and hint in message


@pytest.mark.parametrize("name", list(VALID))
def test_every_field_declares_its_valid_values_and_a_wrong_type_is_told_them(name):
    valid = VALID[name]
    assert [f.name for f in dataclasses.fields(Config)] == list(VALID)
    with pytest.raises(ValueError) as error:
        Config(**{name: object()})
    assert str(error.value).startswith(f"Config.{name} = <object object at ")
    assert str(error.value).endswith(f" is invalid: {valid.message()}") and valid.message().startswith("must be ")


def test_unknown_env_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown env 'nope'.*point_maze"):
        edocs_jax.train(Config(env="nope"))


def test_replace_validates():
    with pytest.raises(ValueError, match="Config.sigma"):
        Config().replace(sigma=-1.0)


def test_defaults_are_valid_and_resolved_by_the_env():
    from edocs_jax.program import build

    ctx, _ = build(Config())
    assert ctx.config.episode_length == 50
    assert ctx.config.behavior == "final_state"
    assert ctx.config.insert_threshold == pytest.approx(0.1)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_the_paper_budget_is_3000_generations_in_all_for_every_algorithm(algo):
    """§4: 3000 ES generations per run, whatever the algorithm reproduces an iteration:
    60 EDO-CS iterations of K = 5 policies at T' = 10 on AntWall, 300 of Vanilla ES: with
    2n = 200 perturbations of 400 steps, 240M perturbation-rollout env steps per seed for
    every one of them."""
    config = Config.paper("antwall", algo=algo)
    algorithm = ALGORITHMS[algo]
    parents = algorithm.num_parents(config)
    iterations = num_iterations(algorithm, config)
    assert iterations == (300 if parents == 1 else 60)
    assert iterations * parents * config.generations_per_iteration == config.total_generations == 3000
    # The paper run's rollout settings (the env steps a run takes are counted, not derived, in
    # test_train.py's test_env_steps_are_the_live_steps_actually_run).
    assert (config.num_pairs, config.episode_length) == (100, 400)
    # Algorithm 1's counter read per policy slot: K times the generations, the same iterations for every K.
    per_slot = config.replace(budget_per="slot")
    assert per_slot.total_generations == 15_000
    assert num_iterations(algorithm, per_slot) == (1500 if parents == 1 else 300)


def test_a_budget_that_is_not_whole_iterations_is_refused():
    with pytest.raises(ValueError, match=r"num_generations.*multiple of 50 \(T'·K"):
        Config(num_generations=3010, generations_per_iteration=10, num_selected=5)
    per_slot = Config(num_generations=3010, generations_per_iteration=10, num_selected=5, budget_per="slot")
    assert per_slot.total_generations == 5 * 3010  # whole iterations of T' = 10 per slot
    with pytest.raises(ValueError, match="budget_per"):
        Config(budget_per="episode")


# The algorithms of the paper's Table 1 and Appendix A.2, and the ablations each honours
# (Table 5's fixed λ where a λ is drawn, Figure 5's clusterings for EDO-CS), as the paper names them.
PAPER_ALGORITHMS = {
    "edocs": {"fixed_lambda", "clustering"},
    "vanilla_es": set(),
    "nsr_es": set(),
    "cvt_es": set(),
    "me_es": set(),
    "dvd_es": {"fixed_lambda"},
    "qd_rl": set(),
    "edo_dos_pair": {"fixed_lambda"},
    "edo_dos_det": {"fixed_lambda"},
}


def test_config_accepts_the_papers_algorithms_with_their_ablations_and_nothing_else():
    assert sorted(edocs_jax.ALGORITHMS) == sorted(PAPER_ALGORITHMS)
    for name, ablations in PAPER_ALGORITHMS.items():
        assert Config(algo=name).algo == name
        for field, value in (("fixed_lambda", 0.5), ("clustering", "ward")):
            if field in ablations:
                assert getattr(Config(algo=name, **{field: value}), field) == value
            else:
                with pytest.raises(ValueError, match=f"Config.{field}.*does not use it"):
                    Config(algo=name, **{field: value})
    with pytest.raises(ValueError, match="Config.clustering.*it applies to edocs$"):
        Config(algo="dvd_es", clustering="ward")
    with pytest.raises(ValueError, match="algo.*must be one of cvt_es, dvd_es"):
        Config(algo="edo_cs")


def test_paper_refuses_unknown_fields_and_a_behavior_without_its_threshold():
    with pytest.raises(ValueError, match="unknown Config field.*sigmaa"):
        Config.paper("antwall", sigmaa=0.1)
    with pytest.raises(ValueError, match="insert_threshold"):
        Config.paper("hopper", behavior="final_state")
    assert Config.paper("hopper", behavior="final_state", insert_threshold=0.5).behavior == "final_state"


# -- a new user's inputs: a misspelt field, NumPy numbers, a budget past the counters ----------


def test_a_misspelt_field_is_refused_with_the_closest_field_names():
    from edocs_jax.config import UnknownFieldError

    for make in (lambda: Config(num_generation=60), lambda: Config().replace(num_generation=60)):
        with pytest.raises(UnknownFieldError, match="no field 'num_generation'; did you mean 'num_generations'"):
            make()
    for kind in (TypeError, ValueError):  # both kinds, as a caller may catch either
        with pytest.raises(kind):
            Config(num_generation=60)
    with pytest.raises(ValueError, match="no field 'zzz'; its fields: env, algo, seed"):
        Config(zzz=1)


def test_numpy_numbers_and_lists_are_the_config_they_read_as():
    import numpy as np

    config = Config(seed=np.int64(3), sigma=np.float64(0.1), num_pairs=np.int32(8), quiet=np.bool_(True),
                    hidden_sizes=[64, np.int32(64)], lambda_arms=[np.float32(0.0), 0.5])
    assert config == Config(seed=3, sigma=0.1, num_pairs=8, quiet=True, hidden_sizes=(64, 64), lambda_arms=(0.0, 0.5))
    assert [type(v) for v in (config.seed, config.sigma, config.num_pairs, config.quiet)] == [int, float, int, bool]
    assert type(config.hidden_sizes) is tuple and [type(h) for h in config.hidden_sizes] == [int, int]
    assert hash(config) == hash(Config(seed=3, sigma=0.1, num_pairs=8, quiet=True, hidden_sizes=(64, 64)))
    with pytest.raises(ValueError, match="seed"):
        Config(seed=np.float64(3.5))


def test_the_simplest_rule_is_told_first():
    # K past the archive is the mistake, not the generations that K makes a non-multiple.
    with pytest.raises(ValueError, match=r"Config.num_selected = 30 is invalid: K must be <= archive_size"):
        Config(num_selected=30)


def episodes_of(algo: str = "edocs", **changes: int) -> int:
    """The episodes a run of ``Config``'s defaults with ``changes`` plays, counted
    independently: the warm-up's l·e, then per iteration each parent's T' generations of 2n
    rollouts and its evaluation."""
    fields = {"num_generations": 2000, "generations_per_iteration": 10, "num_selected": 5, "num_pairs": 50,
              "archive_size": 20, "eval_episodes": 1, **changes}
    parents = 1 if algo in ("vanilla_es", "nsr_es") else fields["num_selected"]
    iterations = fields["num_generations"] // (fields["generations_per_iteration"] * parents)
    per_parent = fields["generations_per_iteration"] * 2 * fields["num_pairs"] + fields["eval_episodes"]
    return fields["archive_size"] * fields["eval_episodes"] + iterations * parents * per_parent


@pytest.mark.parametrize("algo", ["edocs", "vanilla_es"])
def test_a_budget_past_the_int32_episode_count_is_refused_with_the_largest_that_fits(algo):
    import re

    with pytest.raises(ValueError, match="Config.num_generations = 100000000000000 is invalid") as refused:
        Config(algo=algo, num_generations=10**14)
    message = str(refused.value)
    assert f"the run would play {episodes_of(algo, num_generations=10**14):,} episodes" in message
    most = int(re.search(r"at most ([\d,]+) at these settings", message).group(1).replace(",", ""))
    Config(algo=algo, num_generations=most)  # the largest is valid ...
    assert episodes_of(algo, num_generations=most) <= 2**31 - 1
    with pytest.raises(ValueError, match="num_generations"):  # ... and the next multiple (T'·K = 50) is not
        Config(algo=algo, num_generations=most + 50)
    assert episodes_of(algo, num_generations=most + 50) > 2**31 - 1


def test_one_iteration_past_the_episode_count_names_num_pairs():
    import re

    with pytest.raises(ValueError, match=r"Config.num_pairs = 100000000 is invalid: one iteration") as refused:
        Config(num_pairs=10**8)
    most = int(re.search(r"at most (\d+) pairs", str(refused.value)).group(1))
    one_iteration = episodes_of(num_generations=50, num_pairs=most)  # the warm-up and one iteration
    assert one_iteration <= 2**31 - 1 < episodes_of(num_generations=50, num_pairs=most + 1)


@pytest.mark.parametrize("function", ["train", "train_seeds", "train_variants"])
def test_the_training_functions_say_that_they_take_a_config(function):
    call = {"train": lambda c: edocs_jax.train(c), "train_seeds": lambda c: edocs_jax.train_seeds(c, [0]),
            "train_variants": lambda c: edocs_jax.train_variants([c], [0])}[function]
    with pytest.raises(TypeError, match=rf"{function} takes an edocs_jax.Config, got str 'point_maze'; for the env "
                                        rf"'point_maze': {function}\(Config\(env='point_maze'\)\)"):
        call("point_maze")
    with pytest.raises(TypeError, match=rf"got dict \{{'seed': 1\}}; for a dict of fields: {function}\(Config"):
        call({"seed": 1})


def test_ablations_are_rejected_for_algorithms_that_ignore_them():
    with pytest.raises(ValueError, match="fixed_lambda.*does not use it"):
        Config(algo="nsr_es", fixed_lambda=0.5)
    with pytest.raises(ValueError, match="clustering.*does not use it"):
        Config(algo="qd_rl", clustering="ward")
    with pytest.raises(ValueError, match="fixed_lambda"):
        Config(fixed_lambda=1.5)
    with pytest.raises(ValueError, match="clustering.*kmeans"):
        Config(clustering="dbscan")
    Config(algo="edo_dos_det", fixed_lambda=0.0)
