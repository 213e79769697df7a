"""The environment contract of edocs-jax, and the task facts a trainer reads from an env.

An environment is a Brax ``Env`` (``reset(key) -> State``, ``step(state, action) -> State``,
``action_size``). Its ``State.info["descriptor"]`` holds the behaviour descriptor of the
current state (for locomotion: the torso's (x, y)), updated every step; the final-state
behaviour characterization reads it at the end of the episode, or at the first step where
``done`` is set.

``observation_size`` is never read by edocs-jax's own code (trainer, experiments, tests),
because Brax computes it on MJX envs by running an un-jitted reset (37-43 s for AntWall on
a 2-core CPU). Shapes come from ``jax.eval_shape`` of ``reset`` and ``step`` instead
(:func:`check_contract`), so an env need not implement it at all. (Brax's own ES trainer,
the peer of ``experiments/bench/bench.py``, reads it inside Brax.)

Beyond that contract an env may carry task facts as plain attributes. Every one is
optional; :func:`task_spec` reads them with the defaults below, so any Brax env that
keeps the contract can be trained on.

- ``episode_length`` (int): steps per episode when the config does not set one.
- ``behavior`` ("final_state" or "action", or "feet_contact" for an env built to compute it,
  :data:`FEET_CONTACT`): the default behaviour characterization.
- ``insert_threshold`` (float): the default archive insertion distance, in descriptor units.
  There is no default: a run on an env without one must set ``Config.insert_threshold``
  (the trainer refuses to guess; see :func:`missing_threshold_message`).
- ``name`` (str): the env's label for runs and results folders; ``edocs_jax.envs.make`` sets it to
  the registered name, and without one the class name is used (:func:`label`).
- ``descriptor_bounds`` ((low, high) tuples): the region the final-state descriptors live
  in, for grids (CVT-ES, ME-ES) and plots.
- ``eval_metrics`` (tuple of :class:`EpisodeMetric`): extra per-episode scores that the
  trainer records for every evaluated policy and reports for the archive.
- ``qd_grid`` (tuple of ints, one per descriptor dimension) and ``reward_floor`` (float):
  the fixed grid over ``descriptor_bounds`` and the lowest episode reward of the task, from
  which every iteration reports the archive's ``coverage`` and ``qd_score`` as QDax defines
  them (:mod:`edocs_jax.qd`); an env without a grid (or without bounds) reports neither.
- ``goal_radius`` (float): with an eval metric named ``goal_distance``, the distance within
  which a policy's final position counts as the goal reached; every iteration then reports
  ``reached_goal``, whether the archive's highest-reward policy ends that close.
- ``draw(ax)``: draws the task (walls, goal) onto a matplotlib axis under the archive plot.
- ``descriptor_names`` (tuple of str, one per descriptor dimension): what each dimension is
  ("final x", "contact share of left_foot"), for the archive plot's axis labels.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Literal

import jax

BEHAVIORS = ("final_state", "action")
"""The characterizations every env has: its descriptor at the episode's end, the policy's actions."""
FEET_CONTACT = "feet_contact"
"""Per foot, the share of the episode's control steps with the foot on the floor: an env computes it
in ``State.info["descriptor"]`` when built for it (``edocs_jax.envs.playground.FEET``'s envs, made
with ``behavior="feet_contact"``), and the trainer reads it at the episode's end, as the final state."""
STATE_BEHAVIORS = ("final_state", FEET_CONTACT)
"""The characterizations read from ``State.info["descriptor"]`` at the episode's end (not "action")."""
ALL_BEHAVIORS = (*BEHAVIORS, FEET_CONTACT)
# The physics the MJX tasks can be stepped on: MJX-JAX, MJX's Warp implementation
# (``edocs_jax.envs.warp``), and Brax's own pipelines.
WARP_BACKEND = "mjx_warp"
PHYSICS_BACKENDS = ("mjx", WARP_BACKEND, "generalized", "positional", "spring")


@dataclasses.dataclass(frozen=True)
class EpisodeMetric:
    """A per-episode score read from ``State.metrics[key]``.

    ``episode``: "sum" adds the per-step values over the live steps of the episode
    (a test reward), "final" keeps the value at the last live step (a final distance).
    ``archive``: how the iteration metric :attr:`archive_name` reduces it over the whole
    archive: "max" or "min", or "any" for a yes/no score (1.0 or 0.0), which is 1 when any
    archived policy scores 1.

    Every iteration reports two metrics of each score, which answer different questions:

    - ``archive_<archive>_<name>`` (:attr:`archive_name`), the extreme over the whole
      archive, for example ``archive_min_goal_distance`` (the closest any archived policy
      gets) or ``archive_any_past_wall``; the best per direction of the paper's Table 2 is
      of this kind (``archive_max_fwd``);
    - ``best_policy_<name>`` (:attr:`best_policy_name`), the score of the archive's
      highest-reward policy, the one the paper's learning curves follow ("the rewards of the
      best-performing policy in the current archive").

    Checkpoints written before these names held the first kind as ``best_<name>``
    (:attr:`legacy_name`); they are read under the new names (:mod:`edocs_jax.checkpoint_legacy`).
    """

    name: str
    key: str
    episode: Literal["sum", "final"] = "sum"
    archive: Literal["max", "min", "any"] = "max"

    def __post_init__(self) -> None:
        if self.episode not in ("sum", "final"):
            raise ValueError(f"EpisodeMetric {self.name!r}: episode={self.episode!r} is invalid; use 'sum' or 'final'")
        if self.archive not in ("max", "min", "any"):
            raise ValueError(
                f"EpisodeMetric {self.name!r}: archive={self.archive!r} is invalid; use 'max', 'min' or 'any'"
            )

    @property
    def archive_name(self) -> str:
        """The iteration metric of this score's extreme over the archive."""
        return f"archive_{self.archive}_{self.name}"

    @property
    def best_policy_name(self) -> str:
        """The iteration metric of this score for the archive's highest-reward policy."""
        return f"best_policy_{self.name}"

    @property
    def legacy_name(self) -> str:
        """What checkpoints and results written before the two names called :attr:`archive_name`."""
        return f"best_{self.name}"

    @property
    def higher_is_better(self) -> bool:
        """Whether a larger score is better (for rankings): "max" and "any" scores."""
        return self.archive != "min"


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """The task facts of an env, with defaults filled in (see the module docstring)."""

    episode_length: int
    behavior: str
    insert_threshold: float | None  # None: the env has none, the config must give one
    descriptor_bounds: tuple[tuple[float, ...], tuple[float, ...]] | None
    eval_metrics: tuple[EpisodeMetric, ...]
    qd_grid: tuple[int, ...] | None = None  # cells per descriptor dimension over descriptor_bounds
    reward_floor: float | None = None  # the lowest episode reward: QD-score counts reward - floor
    goal_radius: float | None = None  # final distance to the goal that counts as reaching it


def task_spec(env: Any) -> TaskSpec:
    """Reads the optional task attributes of ``env`` (see the module docstring)."""
    return TaskSpec(
        episode_length=int(getattr(env, "episode_length", 1000)),
        behavior=str(getattr(env, "behavior", "final_state")),
        insert_threshold=None if getattr(env, "insert_threshold", None) is None else float(env.insert_threshold),
        descriptor_bounds=getattr(env, "descriptor_bounds", None),
        eval_metrics=tuple(getattr(env, "eval_metrics", ())),
        qd_grid=None if getattr(env, "qd_grid", None) is None else tuple(int(c) for c in env.qd_grid),
        reward_floor=None if getattr(env, "reward_floor", None) is None else float(env.reward_floor),
        goal_radius=None if getattr(env, "goal_radius", None) is None else float(env.goal_radius),
    )


def label(env: Any) -> str:
    """The env's label for runs and folders: its ``name``, else its class name in snake case."""
    name = getattr(env, "name", None)
    if isinstance(name, str) and name:
        return name
    return re.sub(r"(?<!^)(?=[A-Z])", "_", type(env).__name__).lower()


def missing_threshold_message(spec: TaskSpec) -> str:
    """Why a run on an env without ``insert_threshold`` needs ``Config.insert_threshold``, and how to choose it."""
    hint = ""
    if spec.descriptor_bounds is not None:
        low, high = spec.descriptor_bounds
        side = min(float(b) - float(a) for a, b in zip(low, high, strict=False))
        hint = f"; a twentieth of the env's smallest descriptor range, {side / 20:.3g}, is a place to start"
    return (
        "Config.insert_threshold = None is invalid for this env: it has no insert_threshold of its own. Give the "
        "behaviour distance under which a new policy counts as the same behaviour as an archived one (it then "
        "replaces that one only if better, instead of evicting the oldest policy): about the smallest distance "
        "between behaviours worth telling apart, in descriptor units (the point maze uses 0.1 in its [-1, 1]^2 "
        f"square, AntWall 0.5 m){hint}"
    )


CONTRACT = (
    "an env must be a Brax Env: reset(key) -> State and step(state, action) -> State, "
    "with action_size >= 1, State.obs a 1-D float array, State.reward and State.done "
    "scalars, State.info['descriptor'] holding a 1-D float array (the behaviour "
    "descriptor, e.g. the final (x, y)) updated every step, and step returning a State "
    "of the same structure, shapes and dtypes as reset's"
)


def check_contract(env: Any) -> tuple[int, int, int]:
    """Checks ``env`` against the contract without running it, by shape inference.

    Returns ``(observation_size, action_size, descriptor_size)``. Raises ``ValueError``
    saying what is wrong and what the contract is. Shapes come from ``jax.eval_shape``
    rather than ``env.observation_size``, which on MJX runs an un-jitted reset. The
    optional task attributes (module docstring) are checked too, when present.
    """
    return checked_reset_state(env)[0]


def checked_reset_state(env: Any) -> tuple[tuple[int, int, int], Any]:
    """:func:`check_contract`'s sizes, and the abstract ``State`` of ``env.reset`` that it
    checked (tracing an MJX reset takes seconds: a caller that needs the state's shapes too
    traces it once)."""
    for name in ("reset", "step"):
        if not callable(getattr(env, name, None)):
            raise ValueError(f"env has no callable {name}(); {CONTRACT}")
    try:
        action_size = int(env.action_size)
    except Exception as error:  # noqa: BLE001 - any failure here is a contract breach
        raise ValueError(f"env.action_size could not be read ({error}); {CONTRACT}") from error
    if action_size < 1:
        raise ValueError(f"env.action_size is {action_size}, expected >= 1; {CONTRACT}")
    try:
        state = jax.eval_shape(env.reset, jax.random.key(0))
    except Exception as error:  # noqa: BLE001
        raise ValueError(f"env.reset(key) failed under jax.eval_shape ({error}); {CONTRACT}") from error
    descriptor = _check_state(state, "env.reset(key)")
    obs = state.obs
    try:
        stepped = jax.eval_shape(env.step, state, jax.ShapeDtypeStruct((action_size,), "float32"))
    except Exception as error:  # noqa: BLE001
        raise ValueError(f"env.step(state, action) failed under jax.eval_shape ({error}); {CONTRACT}") from error
    stepped_descriptor = _check_state(stepped, "env.step(state, action)")
    if stepped_descriptor.shape != descriptor.shape:
        raise ValueError(f"env.step changes the shape of State.info['descriptor']; {CONTRACT}")
    if stepped.obs.shape != obs.shape:
        raise ValueError(f"env.step changes the observation shape {obs.shape} -> {stepped.obs.shape}; {CONTRACT}")
    _check_same_layout(state, stepped)
    _check_task_attributes(env, state, stepped, int(descriptor.shape[0]))
    return (int(obs.shape[0]), action_size, int(descriptor.shape[0])), state


def _is_float(leaf: Any) -> bool:
    return jax.numpy.issubdtype(leaf.dtype, jax.numpy.floating)


def _check_state(state: Any, origin: str) -> Any:
    """The descriptor of an (abstract) State, after checking its fields; ValueError if one breaks the contract."""
    info = getattr(state, "info", None)
    if not isinstance(info, dict) or "descriptor" not in info:
        raise ValueError(f"{origin}.info has no 'descriptor'; {CONTRACT}")
    descriptor = info["descriptor"]
    if not hasattr(descriptor, "shape") or len(descriptor.shape) != 1 or descriptor.shape[0] < 1:
        raise ValueError(
            f"State.info['descriptor'] has shape {getattr(descriptor, 'shape', type(descriptor))}, expected (d,) "
            f"with d >= 1; {CONTRACT}"
        )
    if not _is_float(descriptor):
        raise ValueError(f"State.info['descriptor'] has dtype {descriptor.dtype}, expected a float dtype; {CONTRACT}")
    obs = getattr(state, "obs", None)
    if obs is None or not hasattr(obs, "shape") or len(obs.shape) != 1 or obs.shape[0] < 1:
        raise ValueError(
            f"State.obs must be a 1-D array of size >= 1, got {getattr(obs, 'shape', type(obs))} from {origin}; "
            f"{CONTRACT}"
        )
    if not _is_float(obs):
        raise ValueError(f"State.obs from {origin} has dtype {obs.dtype}, expected a float dtype; {CONTRACT}")
    for field in ("reward", "done"):
        value = getattr(state, field, None)
        if value is None or getattr(value, "shape", None) != ():
            raise ValueError(
                f"State.{field} from {origin} must be a scalar, got {getattr(value, 'shape', type(value))}; {CONTRACT}"
            )
    return descriptor


def _check_same_layout(state: Any, stepped: Any) -> None:
    """step's State must match reset's leaf for leaf: the rollout carries it through lax.scan."""
    before = jax.tree_util.tree_flatten_with_path(state)
    after = jax.tree_util.tree_flatten_with_path(stepped)
    if before[1] != after[1]:
        paths = lambda flat: {jax.tree_util.keystr(p) for p, _ in flat[0]}  # noqa: E731
        added, removed = sorted(paths(after) - paths(before)), sorted(paths(before) - paths(after))
        raise ValueError(
            f"env.step returns a State of another structure than env.reset's (added: {added or 'none'}, "
            f"removed: {removed or 'none'}); put every key step sets into reset's info and metrics too; {CONTRACT}"
        )
    for (path, a), (_, b) in zip(before[0], after[0], strict=True):
        if a.shape != b.shape or a.dtype != b.dtype:
            raise ValueError(
                f"env.step changes State{jax.tree_util.keystr(path)} from {a.dtype}{list(a.shape)} to "
                f"{b.dtype}{list(b.shape)}; {CONTRACT}"
            )


def _check_task_attributes(env: Any, state: Any, stepped: Any, descriptor_size: int) -> None:
    """The optional task attributes of the module docstring, where the env sets them."""
    try:
        spec = task_spec(env)
    except Exception as error:  # noqa: BLE001 - a malformed attribute
        raise ValueError(f"the env's task attributes could not be read ({error}); see edocs_jax.envs.base") from error
    if spec.episode_length < 1:
        raise ValueError(f"env.episode_length is {spec.episode_length}, expected an integer >= 1")
    if spec.behavior not in ALL_BEHAVIORS:
        raise ValueError(f"env.behavior is {spec.behavior!r}, expected one of {ALL_BEHAVIORS}")
    if spec.insert_threshold is not None and (not math.isfinite(spec.insert_threshold) or spec.insert_threshold < 0):
        raise ValueError(f"env.insert_threshold is {spec.insert_threshold}, expected a finite number >= 0")
    if spec.descriptor_bounds is not None:
        try:
            low, high = (tuple(float(v) for v in bound) for bound in spec.descriptor_bounds)
        except Exception as error:  # noqa: BLE001
            raise ValueError(f"env.descriptor_bounds must be (low, high) tuples of numbers ({error})") from error
        ordered = all(a < b for a, b in zip(low, high, strict=False))
        if len(low) != descriptor_size or len(high) != descriptor_size or not ordered:
            raise ValueError(
                f"env.descriptor_bounds {spec.descriptor_bounds} must be (low, high) tuples of {descriptor_size} "
                "numbers each, with low < high"
            )
    _check_grid(spec, descriptor_size)
    if spec.goal_radius is not None:
        if not (math.isfinite(spec.goal_radius) and spec.goal_radius > 0):
            raise ValueError(f"env.goal_radius is {spec.goal_radius}, expected a finite distance > 0")
        if "goal_distance" not in [m.name for m in spec.eval_metrics]:
            raise ValueError(
                "env.goal_radius needs an eval metric named 'goal_distance' (the final distance to the goal, "
                "EpisodeMetric('goal_distance', key, episode='final', archive='min')); env.eval_metrics names "
                f"{[m.name for m in spec.eval_metrics] or 'none'}"
            )
    for metric in spec.eval_metrics:
        for origin, s in (("reset", state), ("step", stepped)):
            metrics = getattr(s, "metrics", None)
            value = metrics.get(metric.key) if isinstance(metrics, dict) else None
            if getattr(value, "shape", None) != ():
                raise ValueError(
                    f"env.eval_metrics names {metric.name!r}, read from State.metrics[{metric.key!r}], but the "
                    f"State of env.{origin} has no such scalar metric"
                )


def _check_grid(spec: TaskSpec, descriptor_size: int) -> None:
    """``qd_grid`` and ``reward_floor`` come together, over ``descriptor_bounds``, a count of cells per dimension."""
    if spec.qd_grid is None and spec.reward_floor is None:
        return
    if spec.qd_grid is None or spec.reward_floor is None:
        raise ValueError(
            f"env.qd_grid = {spec.qd_grid} and env.reward_floor = {spec.reward_floor}: set both (the grid of the "
            "coverage and QD-score, and the lowest episode reward the QD-score counts from) or neither"
        )
    if len(spec.qd_grid) != descriptor_size or min(spec.qd_grid) < 1:
        raise ValueError(
            f"env.qd_grid is {spec.qd_grid}, expected {descriptor_size} cell counts >= 1, one per descriptor dimension"
        )
    if not math.isfinite(spec.reward_floor):
        raise ValueError(f"env.reward_floor is {spec.reward_floor}, expected a finite number")
