"""The run configuration: one frozen dataclass of flat, documented fields.

Names follow the paper's symbols (Algorithm 1, Eq. 2, Eq. 7, Tables 3-4). Fields that
depend on the task (episode length, insertion threshold, behaviour characterization)
default to ``None``, meaning "the env's own default" (see :mod:`edocs_jax.envs.base`); ``train``
resolves them and returns the resolved config in its result.

Every value is checked at construction, each field against the valid values it declares
(:data:`VALID`), then the rules between fields (:data:`RULES`); a bad one raises
``ValueError`` naming the field and what is valid, so no bad config reaches XLA. The env
name is checked by ``train`` (a user may pass their own env object, and then the name is
only a label).
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

import numpy as np

from edocs_jax import envs, presets
from edocs_jax.clustering import CLUSTERINGS
from edocs_jax.envs import playground_tasks
from edocs_jax.envs.base import ALL_BEHAVIORS, FEET_CONTACT, PHYSICS_BACKENDS
from edocs_jax.fields import FLAG, PATH, POSITIVE, Valid, field, integer, number, one_of, tuple_of
from edocs_jax.registry import ALGORITHMS
from edocs_jax.strategies import OPTIMIZERS

SHAPINGS = ("centered_ranks", "none")
BUDGETS = ("run", "slot")
INT32_MAX = 2**31 - 1  # the loop's count of episodes is an int32 on the device
ABLATIONS: dict[str, Any] = {"fixed_lambda": None, "clustering": "kmeans"}
"""The fields of the paper's ablations (Appendix A.2: Table 5's fixed λ, Figure 5's
clusterings), each with its value when unset; an algorithm names those it honours
(``Algorithm.ablations``), and a Config that sets another for it is refused."""



@dataclasses.dataclass(frozen=True)
class Config:
    """One EDO-CS (or baseline) run; each field declares its valid values (:func:`field`).

    :meth:`paper` gives the paper's settings of a task; :mod:`edocs_jax.presets` lists them
    and the choices the paper leaves open, with the source of each default taken here.
    """

    # -- the task and the algorithm --
    env: str = field("point_maze", Valid(lambda v: isinstance(v, str) and v != "", "a non-empty env name"))
    """Environment name (``edocs_jax.envs.names()``). With an env object passed to ``train``, the
    run is labelled by that env (``edocs_jax.envs.label``) unless this is a label of the user's own."""
    algo: str = field("edocs", one_of(ALGORITHMS, quote=False, sort=True))
    """Algorithm name: a key of ``edocs_jax.ALGORITHMS`` (each algorithm names the ablations
    it honours, ``Algorithm.ablations``)."""
    seed: int = field(0, integer(0, below=2**32))
    """PRNG seed; the same config and seed give the same result. Below 2**32: ``jax.random.key``
    keeps 32 bits, so a larger seed would repeat a smaller one's run."""

    # -- budget (Algorithm 1, §4) --
    num_generations: int = field(2000, POSITIVE)
    """T: ES generations of the whole run, every reproduced policy's together (§4's 3000; why
    T counts them all: :mod:`edocs_jax.presets`), so an algorithm of K policies an iteration
    runs T / (T'·K) iterations and one of a single policy T / T': the same env steps for both.
    The default is the main job's: EDO-CS escapes the point maze's trap in 40 iterations
    (of K = 5 policies × T' = 10 generations), Vanilla ES stays trapped in its 200."""
    budget_per: str = field("run", one_of(BUDGETS))
    """What T counts: "run" (§4, above: all generations of the run; T must be a multiple of
    T'·K) or "slot" (T generations per policy slot: K·T in all, the same iterations T / T'
    for every K, as Figure 6's "same number of iterations")."""
    generations_per_iteration: int = field(10, POSITIVE)
    """T': ES generations each selected policy is updated for in one iteration."""

    # -- selection (§3.2) --
    num_selected: int = field(5, POSITIVE)
    """K: policies selected (clusters) per iteration."""
    candidates_per_cluster: int = field(2, POSITIVE)
    """M: a cluster's representative is drawn uniformly from its M best policies."""
    archive_size: int = field(20, POSITIVE)
    """l: archive capacity; the warm-up adds l random policies to it by the archive's own
    insertion rule, so it starts with at most l (``edocs_jax.loop.warm_up``)."""
    insert_threshold: float | None = field(None, number(0).or_none("the env's"))
    """Behaviour distance above which a new policy is added rather than compared; None: the env's."""
    kmeans_steps: int = field(30, POSITIVE)
    """Lloyd iterations per K-means run."""
    kmeans_restarts: int = field(4, POSITIVE)
    """k-means++ seedings per selection; the clustering of least inertia is kept."""
    clustering: str = field("kmeans", one_of(CLUSTERINGS))
    """How clustering-based selection splits the archive: "kmeans" (§3.2), or Figure 5's
    "ward", "spectral", "birch" (``edocs_jax.clustering``). Only for algorithms that cluster."""

    # -- reproduction (§3.3) --
    num_pairs: int = field(50, POSITIVE)
    """n: antithetic perturbation pairs per policy per generation (2n rollouts). The default
    is the main job's, for the point maze; the paper presets use DvD-ES's 100."""
    sigma: float = field(0.05, number(0, above=True))
    """σ: perturbation scale."""
    learning_rate: float = field(0.02, number(0, above=True))
    """η: Adam step size."""
    l2_coeff: float = field(0.0, number(0))
    """l2 coefficient on the parameters, added to the ES direction (ME-ES uses 0.005)."""
    fitness_shaping: str = field("centered_ranks", one_of(SHAPINGS))
    """"centered_ranks" or "none" (raw scores, for testing the estimator)."""
    optimizer: str = field("openai_es", one_of(OPTIMIZERS, quote=False))
    """The policy optimiser of every algorithm: "openai_es", the paper's OpenAI-ES with Adam at
    η (§3.3, ``edocs_jax.es``), or an evosax strategy by name (full CMA-ES only where its P × P
    covariance fits). A strategy needs the evosax extra; ``edocs_jax.strategies`` says which
    of σ, η and l2_coeff it takes."""
    novelty_k: int = field(10, POSITIVE)
    """k of Eq. (1): Div is the mean distance to the k nearest archive behaviours."""

    # -- quality-diversity balance (§3.4) --
    lambda_arms: tuple[float, ...] = field((0.0, 0.5), tuple_of(number(0, 1), empty=False))
    """The bandit's arms: candidate values of λ in Eq. (2), each in [0, 1]."""
    ucb_c: float = field(2.83, number(0, above=True))
    """c of Eq. (7). Gains are scaled to [-1, 1], a range of 2, so UCB1's sqrt(2) for
    rewards in [0, 1] becomes 2·sqrt(2); with c = 1 the bandit all but stops drawing
    λ = 0.5 (its gains are mostly negative) and exploration dies on the point maze."""
    fixed_lambda: float | None = field(None, number(0, 1).or_none("the bandit"))
    """Table 5's ablation: every selected policy uses this λ instead of the bandit's draw; only
    for algorithms whose λ comes from a bandit (EDO-CS's UCB, EDO-DOS's, DvD-ES's Thompson
    sampling). It is data, not structure: the run's bandit gets as many arms as ``lambda_arms``,
    each equal to this λ (:func:`bandit_arms`), so that whatever it draws is this λ, and runs
    that differ only here are one compiled program (``edocs_jax.train_variants``)."""

    # -- the physics --
    backend: str | None = field(None, one_of(PHYSICS_BACKENDS).or_none("the default physics"))
    """Physics of the MJX tasks (``edocs_jax.envs.PHYSICS_BACKENDS``): "mjx" (MJX-JAX), "mjx_warp"
    (MJX's Warp implementation: NVIDIA GPUs, ``pip install "edocs-jax[warp]"``; ``edocs_jax.envs.warp``),
    or Brax's "generalized", "positional", "spring"; None: ``edocs_jax.envs.default_backend()``. The
    tiny point-mass tasks have no physics engine and take None only."""

    # -- the policy and its episodes --
    hidden_sizes: tuple[int, ...] = field((32, 32), tuple_of(POSITIVE, empty=True))
    """Hidden layer widths of the tanh MLP policy."""
    normalize_observations: bool = field(True, FLAG)
    """Normalise observations by running mean and std."""
    episode_length: int | None = field(None, POSITIVE.or_none("the env's"))
    """Steps per episode; None: the env's default."""
    eval_episodes: int = field(1, POSITIVE)
    """Episodes that evaluate each offspring (and each warm-up policy)."""
    behavior: str | None = field(None, one_of(ALL_BEHAVIORS).or_none("the env's"))
    """Behaviour characterization: "final_state" or "action", or "feet_contact" (per foot, the share
    of the episode's control steps on the floor) for the Playground envs whose robot has feet
    (``edocs_jax.envs.playground_tasks.FEET``: walker, cheetah, hopper, humanoid), which then takes its
    insertion threshold (0.05) and [0, 1] bounds from the descriptor; None: the env's default."""
    behavior_states: int = field(20, POSITIVE)
    """States that the action-based characterization reads (§4.3: 20)."""

    # -- running --
    log_every: int = field(10, POSITIVE)
    """Iterations per compiled chunk: progress, metrics and checkpoints happen between chunks."""
    quiet: bool = field(False, FLAG)
    """No progress output."""
    checkpoint_dir: str | None = field(None, PATH)
    """Folder of the run's checkpoints (orbax); None: no checkpoints. ``train(config,
    resume=True)`` continues from the latest one (``edocs_jax.checkpoint``)."""
    checkpoint_every: int = field(10, POSITIVE)
    """Iterations between checkpoints (and one at the end), a multiple of ``log_every`` so that
    they fall on chunk ends; the default, every chunk of the default ``log_every``: a restarted
    job (``resume="auto"``) loses at most one chunk."""
    checkpoint_keep: int = field(3, POSITIVE)
    """How many of the newest checkpoints are kept."""
    metrics_path: str | None = field(None, PATH)
    """A JSONL file that gets one line of metrics per iteration as the run goes (appended
    and flushed after every chunk); None: none."""
    tensorboard_dir: str | None = field(None, PATH)
    """A folder for TensorBoard event files of the scalar metrics (needs tensorboardX); None: none."""
    devices: int | None = field(None, POSITIVE.or_none("every visible device"))
    """Devices over which each generation's K·2n perturbation rollouts are sharded
    (``edocs_jax.sharding``); None: every visible device; 1: the single-device program.
    ``train`` checks it against ``jax.device_count()`` and the batch (it must divide K·2n)."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Config:
        check_field_names(kwargs)  # an unknown name, before the generated __init__'s bare TypeError
        return super().__new__(cls)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            plain = _plain(value)
            if plain is not value:
                object.__setattr__(self, f.name, plain)  # frozen: the one place a field is set
        validate(self)

    def replace(self, **changes: Any) -> Config:
        """A copy with ``changes`` applied (and validated)."""
        check_field_names(changes, "Config.replace")
        return dataclasses.replace(self, **changes)

    @classmethod
    def paper(cls, env: str, **overrides: Any) -> Config:
        """The paper's settings for ``env`` (Tables 3-4, §4; :mod:`edocs_jax.presets`), with ``overrides``.

        Raises ``ValueError`` for a task without a preset, for an unknown field, and when
        ``behavior`` is overridden without an ``insert_threshold`` (the env's default
        threshold is in the units of its own characterization).
        """
        settings = presets.paper_settings(env)
        unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown Config field(s) {', '.join(unknown)} in the overrides of Config.paper")
        behavior = overrides.get("behavior", settings["behavior"])
        if behavior != settings["behavior"] and overrides.get("insert_threshold") is None:
            raise ValueError(
                f"Config.behavior = {behavior!r} overrides the paper's {settings['behavior']!r} for {env!r}: "
                "pass insert_threshold too (the env's default is in the units of its own characterization)"
            )
        return cls(**{**settings, **overrides})

    @property
    def total_generations(self) -> int:
        """ES generations the run spends in all, over every policy it reproduces."""
        return self.num_generations * (self.num_selected if self.budget_per == "slot" else 1)


class UnknownFieldError(TypeError, ValueError):
    """A keyword that is not a Config field: a TypeError as Python's own, a ValueError as any bad value."""


def check_field_names(names: Any, where: str = "Config") -> None:
    """Raises :class:`UnknownFieldError` for a name that is not a Config field, suggesting the
    closest field names."""
    fields = [f.name for f in dataclasses.fields(Config)]
    for name in (name for name in names if name not in fields):
        close = difflib.get_close_matches(name, fields, n=3)
        hint = f"did you mean {' or '.join(repr(c) for c in close)}?" if close else f"its fields: {', '.join(fields)}"
        raise UnknownFieldError(f"{where}: Config has no field {name!r}; {hint}")


def _plain(value: Any) -> Any:
    """NumPy scalars as the Python numbers they hold, and lists as tuples (with the same done
    to their items), so that ``Config(seed=np.int64(3))`` or ``hidden_sizes=[64, 64]`` is the
    config it reads as; any other value as it is."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        items = tuple(_plain(item) for item in value)
        if isinstance(value, list) or any(a is not b for a, b in zip(items, value)):
            return items
    return value


def bandit_arms(config: Config) -> tuple[float, ...]:
    """The values of λ the run's bandit draws from (§3.4): ``lambda_arms``, or as many arms
    all equal to ``fixed_lambda`` (Table 5's ablation as data: ``Config.fixed_lambda``)."""
    if config.fixed_lambda is None:
        return tuple(float(x) for x in config.lambda_arms)
    return (float(config.fixed_lambda),) * len(config.lambda_arms)


# -- rules between fields -------------------------------------------------------------------


def _require(ok: bool, name: str, value: Any, valid: str) -> None:
    if not ok:
        raise ValueError(f"Config.{name} = {value!r} is invalid: {valid}")


def _generations_of_one_iteration(config: Config) -> int:
    """Of ``num_generations``: T'·K (``budget_per = "run"``), T' (per slot)."""
    return config.generations_per_iteration * (config.num_selected if config.budget_per == "run" else 1)


def selection_fits_the_archive(config: Config) -> None:
    """K and M are at most l, the archive's capacity; novelty's k is below it."""
    size = f"archive_size (l = {config.archive_size})"
    _require(config.num_selected <= config.archive_size, "num_selected", config.num_selected, f"K must be <= {size}")
    _require(config.candidates_per_cluster <= config.archive_size, "candidates_per_cluster",
             config.candidates_per_cluster, f"M must be <= {size}")
    _require(config.novelty_k < config.archive_size, "novelty_k", config.novelty_k, f"k must be < {size}")


def budget_is_whole_iterations(config: Config) -> None:
    """T is a whole number of iterations, each of T' generations of 1 or K policies."""
    unit = _generations_of_one_iteration(config)
    why = ("T'·K: the generations of one K-policy iteration, when budget_per = 'run'" if config.budget_per == "run"
           else "T', the generations of one iteration")
    _require(config.num_generations % unit == 0, "num_generations", config.num_generations,
             f"must be a multiple of {unit} ({why})")


def episodes_fit_the_count(config: Config) -> None:
    """The run's episodes, warm-up included, fit the int32 count the loop keeps on the device
    (``edocs_jax.loop.nominal_budget``); a refusal gives the most that fit."""
    parents, t = ALGORITHMS[config.algo].num_parents(config), config.generations_per_iteration
    per_iteration = parents * (t * 2 * config.num_pairs + config.eval_episodes)
    warm_up = config.archive_size * config.eval_episodes
    room, iterations = INT32_MAX - warm_up, config.total_generations // (t * parents)
    count = f"more than the {INT32_MAX:,} that the run's int32 count holds"
    pairs = (room // parents - config.eval_episodes) // (2 * t)
    _require(per_iteration <= room, "num_pairs", config.num_pairs, f"one iteration would play "
             f"{warm_up + per_iteration:,} episodes with the warm-up, {count}; at most {pairs} pairs at these settings")
    unit = _generations_of_one_iteration(config)
    most = room // per_iteration * (config.num_generations // iterations) // unit * unit
    _require(iterations * per_iteration <= room, "num_generations", config.num_generations,
             f"the run would play {warm_up + iterations * per_iteration:,} episodes (warm-up, then {iterations:,} "
             f"iterations of {per_iteration:,}), {count}; at most {most:,} at these settings")


def ablations_fit_the_algorithm(config: Config) -> None:
    """An ablation (:data:`ABLATIONS`) is set only for an algorithm that honours it."""
    for name, unset in ABLATIONS.items():
        users = ", ".join(sorted(algo for algo, algorithm in ALGORITHMS.items() if name in algorithm.ablations))
        _require(getattr(config, name) == unset or name in ALGORITHMS[config.algo].ablations, name,
                 getattr(config, name), f"algo {config.algo!r} does not use it; it applies to {users}")


def checkpoints_fall_on_chunk_ends(config: Config) -> None:
    """With checkpoints, ``checkpoint_every`` is a multiple of ``log_every``."""
    _require(config.checkpoint_dir is None or config.checkpoint_every % config.log_every == 0, "checkpoint_every",
             config.checkpoint_every, f"must be a multiple of log_every ({config.log_every}) when checkpoint_dir is "
             "set: checkpoints are written between compiled chunks of log_every iterations")


def behavior_fits_the_env(config: Config) -> None:
    """``"feet_contact"`` only for a Playground env with feet (``edocs_jax.envs.playground_tasks.FEET``);
    an unknown name is left to ``train``, which names the closest ones and checks the env itself."""
    if config.behavior == FEET_CONTACT:
        message = playground_tasks.feet_contact_message(config.env, registered=config.env in envs.names())
        if message is not None:
            raise ValueError(f"Config.{message}")


RULES = (selection_fits_the_archive, budget_is_whole_iterations, episodes_fit_the_count, ablations_fit_the_algorithm,
         checkpoints_fall_on_chunk_ends, behavior_fits_the_env)
"""The rules between fields, the simplest first; each runs once every field is valid on its own."""


VALID: dict[str, Valid] = {f.name: f.metadata["valid"] for f in dataclasses.fields(Config)}
"""Each field's valid values (declared with the field), in the order of the fields."""


def validate(config: Config) -> None:
    """Raises ``ValueError`` naming the first invalid field and its valid values: each field
    against :data:`VALID`, then :data:`RULES`."""
    for name, valid in VALID.items():
        if not valid.accepts(value := getattr(config, name)):
            raise ValueError(f"Config.{name} = {value!r} is invalid: {valid.message()}")
    for rule in RULES:
        rule(config)
