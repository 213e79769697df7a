"""The paper's MuJoCo locomotion tasks (§4.2, §4.3) as Brax envs with the edocs contract.

Every env here is one of Brax's own (``brax.envs``), on the backend of the caller's
choice (``backend="mjx"`` by default; Brax's ``generalized``, ``positional`` and
``spring`` also run every task), wrapped by :class:`Task`, which

- sets ``State.info["descriptor"]`` to the torso's (x, y) after every reset and step
  (the final-state behaviour characterization reads it at the end of the episode),
  from Brax's body transforms ``pipeline_state.x`` as Brax's own rewards read them (on
  MJX they trail the joint positions ``q`` by one physics substep);
- carries the task facts that :func:`edocs_jax.envs.task_spec` reads: ``episode_length``,
  ``behavior``, ``insert_threshold``, ``descriptor_bounds`` and ``eval_metrics``.

Tasks:

- multi-modal (§4.2): ``halfcheetah_fwdbwd`` and ``ant_fwdbwd`` reward speed in either
  direction, |v_x|, in place of Brax's forward speed v_x (the other reward terms, the
  control cost and for the Ant the survival bonus, are Brax's). Their single-direction
  test tasks ``*_fwd`` (+v_x) and ``*_bwd`` (−v_x) are envs of their own. All six carry
  both test rewards in ``State.metrics["fwd"]`` and ``["bwd"]`` every step, and declare
  them as ``eval_metrics`` (summed over the episode, the archive's highest reported), so
  the trainer reports ``best_fwd`` and ``best_bwd`` as the paper's Table 2 does.
  Behaviour: the final (x, y).
- single-modal (§4.3): ``hopper``, ``walker2d``, ``ant``, ``humanoid``, Brax's standard
  tasks unchanged, with the action-based behaviour characterization by default (the
  trainer computes it: the policy's actions on 20 fixed states, concatenated).

Insertion thresholds (the archive adds a policy whose behaviour is farther than this from
every archived one, else keeps the better of the two; paper §3.1):

- final (x, y), in metres: :data:`POSITION_THRESHOLD` = 0.5, so that offspring that end
  within half a metre of an archived policy compete with it rather than evict the oldest
  policy, while the paper's diverse gaits (forward and backward, hundreds of metres
  apart) are far apart;
- actions: the descriptor is S·a actions in [-1, 1] (S = 20 states, a = action size), so
  the threshold is :data:`ACTION_RMS_THRESHOLD` = 0.05 of root-mean-square difference per
  action, i.e. 0.05·√(20·a): 0.39 (Hopper), 0.55 (Walker2d), 0.63 (Ant), 0.92 (Humanoid).

``descriptor_bounds`` are those of the final (x, y) (the region used by grids and plots,
generous enough for the best runs of the paper: ~7 m/s for 50 s for the HalfCheetah);
action-based descriptors always lie in [-1, 1]^(S·a) (the policy ends in tanh).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

from edocs_jax.envs import quiet
from edocs_jax.envs.base import BEHAVIORS, EpisodeMetric

BACKENDS = ("mjx", "generalized", "positional", "spring")
POSITION_THRESHOLD = 0.5
ACTION_RMS_THRESHOLD = 0.05
ACTION_STATES = 20  # states of the action characterization the thresholds assume (§4.3)
DIRECTIONS = ("fwdbwd", "fwd", "bwd")
DIRECTION_METRICS = (
    EpisodeMetric("fwd", "fwd", episode="sum", archive="max"),
    EpisodeMetric("bwd", "bwd", episode="sum", archive="max"),
)


def check_backend(backend: str, supported: tuple[str, ...] = BACKENDS) -> None:
    """Raises ``ValueError`` naming the supported backends when ``backend`` is not one."""
    if backend not in supported:
        raise ValueError(f"unknown backend {backend!r}; this task supports: {', '.join(supported)}")


def check_behavior(behavior: str) -> None:
    """Raises ``ValueError`` naming the behaviour characterizations when ``behavior`` is not one."""
    if behavior not in BEHAVIORS:
        raise ValueError(f"unknown behavior {behavior!r}; expected one of {', '.join(BEHAVIORS)}")


def action_threshold(action_size: int, states: int = ACTION_STATES) -> float:
    """The insertion threshold for action descriptors: 0.05 RMS per action (module docstring)."""
    return ACTION_RMS_THRESHOLD * math.sqrt(states * action_size)


def torso_xy(pipeline_state: Any) -> jax.Array:
    """The (x, y) of the first body (the torso of every Brax locomotion robot)."""
    return pipeline_state.x.pos[0, :2]


class Task(Wrapper):
    """A Brax env with the descriptor of :mod:`edocs_jax.envs.base` and the task's facts.

    ``State.info["descriptor"]`` is the torso's (x, y), set after every reset and step.
    """

    def __init__(
        self,
        env: Env,
        *,
        episode_length: int,
        behavior: str,
        insert_threshold: float,
        descriptor_bounds: tuple[tuple[float, ...], tuple[float, ...]],
        eval_metrics: tuple[EpisodeMetric, ...] = (),
    ):
        super().__init__(env)
        check_behavior(behavior)
        self.episode_length = int(episode_length)
        self.behavior = behavior
        self.insert_threshold = float(insert_threshold)
        self.descriptor_bounds = descriptor_bounds
        self.eval_metrics = tuple(eval_metrics)

    def reset(self, rng: jax.Array) -> State:
        return self._describe(self.env.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        return self._describe(self.env.step(state, action))

    @staticmethod
    def _describe(state: State) -> State:
        return state.replace(info={**state.info, "descriptor": torso_xy(state.pipeline_state)})


class Directional(Wrapper):
    """Replaces a Brax task's forward-speed reward term by |v_x|, +v_x or −v_x (§4.2).

    ``speed_term``: the key of ``State.metrics`` where the wrapped env records the speed
    term of its reward (v_x with weight 1; Brax: "reward_run" for the HalfCheetah,
    "reward_forward" for the Ant). The reward becomes ``rest + s(v_x)``, where ``rest``
    is the wrapped reward less that term (control cost, survival bonus) and ``s`` is
    ``abs`` ("fwdbwd"), ``+`` ("fwd") or ``−`` ("bwd"). ``State.metrics["fwd"]`` and
    ``["bwd"]`` hold the two single-direction rewards, ``rest ± v_x``, at every step, so
    the "fwdbwd" reward is always the larger of the two.
    """

    def __init__(self, env: Env, direction: str, speed_term: str):
        super().__init__(env)
        if direction not in DIRECTIONS:
            raise ValueError(f"unknown direction {direction!r}; expected one of {', '.join(DIRECTIONS)}")
        self.direction = direction
        self.speed_term = speed_term

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        zero = jnp.zeros(())
        return state.replace(metrics={**state.metrics, "fwd": zero, "bwd": zero})

    def step(self, state: State, action: jax.Array) -> State:
        state = self.env.step(state, action)
        speed = state.metrics[self.speed_term]  # v_x
        rest = state.reward - speed
        fwd, bwd = rest + speed, rest - speed
        reward = {"fwdbwd": rest + jnp.abs(speed), "fwd": fwd, "bwd": bwd}[self.direction]
        return state.replace(reward=reward, metrics={**state.metrics, "fwd": fwd, "bwd": bwd})


# -- factories (registered in envs/__init__.py) ----------------------------------------------


def _brax(name: str, backend: str, options: dict[str, Any]) -> Env:
    check_backend(backend)
    from brax import envs as brax_envs

    with quiet.brax_loading():
        return brax_envs.get_environment(name, backend=backend, **options)


def _position_task(env: Env, episode_length: int, bounds: Any, eval_metrics: tuple = ()) -> Task:
    return Task(
        env,
        episode_length=episode_length,
        behavior="final_state",
        insert_threshold=POSITION_THRESHOLD,
        descriptor_bounds=bounds,
        eval_metrics=eval_metrics,
    )


# (Brax name, speed term of its reward, final-(x, y) bounds)
_DIRECTIONAL = {
    "halfcheetah": ("halfcheetah", "reward_run", ((-400.0, -1.0), (400.0, 1.0))),
    "ant": ("ant", "reward_forward", ((-250.0, -250.0), (250.0, 250.0))),
}
# The coverage / QD-score grids of the FwdBwd tasks (edocs_jax.qd): 5 m cells (the
# HalfCheetah is planar, so one cell across y), and each robot's lowest return of 1000
# steps: speed terms are >= 0 for |v_x| and the survival bonus >= 0, so the floor is the
# largest control cost, 0.1·6 (HalfCheetah) and 0.5·8 (Ant) per step. The single-direction
# test tasks (±v_x) have no floor of this kind (−v_x is unbounded below), so no grid either.
_DIRECTIONAL_GRID = {"halfcheetah": ((160, 1), -600.0), "ant": ((100, 100), -4000.0)}


def directional(robot: str, direction: str, backend: str = "mjx", **options: Any) -> Task:
    """``<robot>_<direction>`` (§4.2): Brax's HalfCheetah or Ant rewarded for |v_x|, +v_x or −v_x.

    ``options`` go to Brax's env (e.g. ``ctrl_cost_weight``). Episodes of 1000 steps;
    behaviour: the final (x, y); task scores ``fwd`` and ``bwd`` (module docstring).
    """
    if robot not in _DIRECTIONAL:
        raise ValueError(f"unknown robot {robot!r}; expected one of {', '.join(_DIRECTIONAL)}")
    name, speed_term, bounds = _DIRECTIONAL[robot]
    if robot == "halfcheetah" and options.get("forward_reward_weight", 1.0) != 1.0:
        raise ValueError("forward_reward_weight must be 1: the speed term is replaced by ±v_x")
    env = Directional(_brax(name, backend, options), direction, speed_term)
    task = _position_task(env, 1000, bounds, DIRECTION_METRICS)
    if direction == "fwdbwd":
        task.qd_grid, task.reward_floor = _DIRECTIONAL_GRID[robot]
    return task


def _directional_factory(robot: str, direction: str) -> Callable[..., Task]:
    def factory(backend: str = "mjx", **options: Any) -> Task:
        return directional(robot, direction, backend, **options)

    factory.__name__ = f"{robot}_{direction}"
    factory.__doc__ = f"``{robot}_{direction}``: see :func:`directional`."
    return factory


halfcheetah_fwdbwd = _directional_factory("halfcheetah", "fwdbwd")
halfcheetah_fwd = _directional_factory("halfcheetah", "fwd")
halfcheetah_bwd = _directional_factory("halfcheetah", "bwd")
ant_fwdbwd = _directional_factory("ant", "fwdbwd")
ant_fwd = _directional_factory("ant", "fwd")
ant_bwd = _directional_factory("ant", "bwd")


# Brax name, action size, final-(x, y) bounds of the single-modal tasks (§4.3).
_STANDARD = {
    "hopper": ("hopper", 3, ((-10.0, -1.0), (40.0, 1.0))),
    "walker2d": ("walker2d", 6, ((-10.0, -1.0), (40.0, 1.0))),
    "ant": ("ant", 8, ((-250.0, -250.0), (250.0, 250.0))),
    "humanoid": ("humanoid", 17, ((-50.0, -50.0), (50.0, 50.0))),
}


def standard(task: str, backend: str = "mjx", behavior: str = "action", **options: Any) -> Task:
    """One of Brax's standard tasks (§4.3), 1000-step episodes, action-based behaviour by default.

    ``behavior="final_state"`` makes the torso's final (x, y) the default behaviour
    instead (and the insertion threshold metres). ``options`` go to Brax's env.
    """
    if task not in _STANDARD:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(_STANDARD)}")
    check_behavior(behavior)
    name, action_size, bounds = _STANDARD[task]
    threshold = action_threshold(action_size) if behavior == "action" else POSITION_THRESHOLD
    return Task(
        _brax(name, backend, options),
        episode_length=1000,
        behavior=behavior,
        insert_threshold=threshold,
        descriptor_bounds=bounds,
    )


def _standard_factory(task: str) -> Callable[..., Task]:
    def factory(backend: str = "mjx", behavior: str = "action", **options: Any) -> Task:
        return standard(task, backend, behavior, **options)

    factory.__name__ = task
    factory.__doc__ = f"``{task}``: see :func:`standard`."
    return factory


hopper = _standard_factory("hopper")
walker2d = _standard_factory("walker2d")
ant = _standard_factory("ant")
humanoid = _standard_factory("humanoid")
