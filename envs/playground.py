"""MuJoCo Playground's environments as edocs-jax tasks: ``edocs_jax.envs.make("playground/<Name>")``.

`MuJoCo Playground <https://github.com/google-deepmind/mujoco_playground>`_ (``pip install -e
".[playground]"``, playground 0.2.0) holds the maintained MJX environments: the DeepMind Control
Suite, locomotion robots of the MuJoCo Menagerie (Go1, Spot, G1, H1, ...) and manipulation tasks.
:func:`make` loads any name of its registry with the env's default config (and optional
``config_overrides``, Playground's own flattened keys) and adapts it to the contract of
:mod:`edocs_jax.envs.base` (:class:`PlaygroundTask`):

- a dict observation (the locomotion robots: ``{"state": ..., "privileged_state": ...}``) is read
  at its ``"state"`` entry, what the policy of Playground's own PPO sees;
- ``episode_length`` and the control step ``dt`` are the env config's ``episode_length`` and
  ``ctrl_dt`` (Playground's envs do not end episodes themselves; the trainer's rollout does);
- the physics implementation follows the run's backend: ``"mjx"`` (MJX-JAX) sets Playground's
  ``impl="jax"``, ``"mjx_warp"`` its ``impl="warp"`` (Playground's default; NVIDIA GPUs, see
  :mod:`edocs_jax.envs.warp`), with the contact pool sized for the run's batch;
- the behaviour descriptor is the env family's final state (:data:`DESCRIPTORS`, in
  :mod:`edocs_jax.envs.playground_tasks` with its bounds and why): a body's final (x, y), or final
  x for the planar cheetah, walker and hopper; every other env says so in one line when built and
  runs with the action characterization (paper §4.3). The position is MJX's ``Data.xpos`` after
  the step, as the paper's Brax tasks read theirs (``pipeline_state.x``): MuJoCo computes it from
  the ``qpos`` its last physics substep started from, one ``sim_dt`` before the step's end;
- where the robot has feet (:data:`FEET`), ``behavior="feet_contact"`` makes the descriptor a
  gait's, as QDax's ``feet_contact`` tasks: per foot, the share of the episode's control steps
  after which the foot touches the floor (:meth:`PlaygroundTask.feet_step`), accumulated in
  ``State.info`` and reset with the episode; MJX-JAX only, elsewhere refused in one line naming
  the env's valid behaviours.

Refused in one line (``ValueError`` / ``RuntimeError``), never with a traceback of Playground's:
an unknown name (with the closest names), an env whose MuJoCo Menagerie assets are missing (where
Playground looks for them and how to put them there; Playground would otherwise try to clone them
from the network), and an env that Playground itself cannot build on the pinned mujoco 3.17
(``ReacherEasy`` and ``ReacherHard`` call ``MjSpec.find_body``, which mujoco 3.17 lacks).

The physics state is MJX's ``Data`` (``State.pipeline_state``), not Brax's: Brax HTML replays
(:mod:`edocs_jax.replay`, which reads Brax's body transforms) do not apply; Playground's own
renderer draws a rollout of the task's states (:meth:`PlaygroundTask.render`).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.envs.base import FEET_CONTACT, WARP_BACKEND
from edocs_jax.envs.playground_tasks import (
    ACTION_STATES,
    DESCRIPTORS,
    FEET,
    FEET_KEYS,
    FEET_THRESHOLD,
    GRID_1D,
    GRID_2D,
    MENAGERIE,
    PREFIX,
    action_threshold,
    behavior_message,
    check_feet_backend,
    check_name,
    descriptor_body,
    feet_in_contact,
    foot_geoms,
)

BACKENDS = ("mjx", WARP_BACKEND)
IMPLS = {"mjx": "jax", WARP_BACKEND: "warp"}
def menagerie_path() -> Path:
    """Where Playground looks for the MuJoCo Menagerie's robot assets (inside its own install)."""
    from mujoco_playground._src import mjx_env

    return Path(str(mjx_env.MENAGERIE_PATH))


def missing_assets_message(name: str) -> str | None:
    """Why ``name`` cannot load here because its Menagerie assets are missing; None if they are there.

    Checked before Playground is asked: its loader would otherwise try to ``git clone`` the
    Menagerie from GitHub, which on a machine without network fails after a progress bar and a
    traceback of ``subprocess``'s."""
    if name not in MENAGERIE:
        return None
    from mujoco_playground._src import mjx_env

    path = menagerie_path()
    if path.exists():
        return None
    sha = mjx_env.MENAGERIE_COMMIT_SHA
    return (
        f"{PREFIX}{name} needs the MuJoCo Menagerie's robot assets, which Playground looks for in {path} and "
        f"otherwise clones from GitHub (no network here?): put the Menagerie at commit {sha} there: git clone "
        f"https://github.com/google-deepmind/mujoco_menagerie {path} && git -C {path} checkout {sha}"
    )


def load(name: str, impl: str, overrides: dict[str, Any] | None = None) -> Any:
    """Playground's env ``name`` on ``impl``, or a one-line ``RuntimeError`` saying why it cannot be built."""
    message = missing_assets_message(name)
    if message is not None:
        raise RuntimeError(message)
    from mujoco_playground._src import registry

    try:
        return registry.load(name, config_overrides={"impl": impl, **(overrides or {})})
    except Exception as error:  # noqa: BLE001 - whatever Playground raises, one line that says why
        reason = " ".join(f"{type(error).__name__}: {error}".split())
        raise RuntimeError(
            f"{PREFIX}{name} cannot be built by Playground {_version()} on mujoco {_mujoco_version()}: {reason}"
        ) from None


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("playground")
    except PackageNotFoundError:
        return "(unknown version)"


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


def warp_capacity(env: Any, max_worlds: int) -> dict[str, int]:
    """``naconmax`` and ``njmax`` for a batch of ``max_worlds`` envs on MJX-Warp: Playground's own
    values (sized for its PPO batch) or MJX-JAX's every-candidate counts times the batch
    (:mod:`edocs_jax.envs.warp`), whichever is larger."""
    from edocs_jax.envs import warp

    contacts, rows = warp.capacity_per_world(env.mj_model)
    config = env._config
    return {
        "naconmax": max(int(config.get("naconmax", 0) or 0), math.ceil(warp.CONTACT_MARGIN * contacts * max_worlds)),
        "njmax": max(int(config.get("njmax", 0) or 0), math.ceil(warp.CONTACT_MARGIN * rows)),
    }


class PlaygroundTask:
    """A Playground env with the edocs contract (module docstring).

    ``State`` is Brax's (``brax.envs.base.State``): ``pipeline_state`` holds MJX's ``Data``, ``obs``
    the flat observation, ``info`` Playground's info with ``"descriptor"`` added (and, for a dict
    observation, the whole observation under ``"playground_obs"``, which Playground's ``step`` reads
    back; with ``behavior="feet_contact"``, the running sums of :data:`FEET_KEYS`), ``metrics``
    Playground's metrics. ``unwrapped`` is Playground's env.

    ``behavior``: None, the env's default (its final-state descriptor, else the action
    characterization), or one of :func:`behaviors`; ``"feet_contact"`` makes the descriptor the
    feet's contact shares (:meth:`feet_step`), with bounds [0, 1] per foot, a 20 x 20 grid for two
    feet (50 cells for one) and an insertion threshold of :data:`FEET_THRESHOLD`.
    """

    def __init__(self, env: Any, name: str, backend: str, behavior: str | None = None):
        self.unwrapped = env
        self.name = PREFIX + name
        self.backend = backend
        config = env._config
        self.episode_length = int(config.episode_length)
        self.dt = float(config.ctrl_dt)
        seconds = self.episode_length * self.dt
        message = None if behavior is None else behavior_message(name, behavior)
        if message is not None:
            raise ValueError(message)
        self.descriptor = DESCRIPTORS.get(name)
        self.descriptor_note: str | None = None
        self._body: int | None = None
        self._feet: tuple[np.ndarray, int] | None = None
        self.behavior = behavior or ("final_state" if self.descriptor is not None else "action")
        if self.behavior == FEET_CONTACT:
            check_feet_backend(self.name, backend)
            feet = FEET[name]
            self._feet = foot_geoms(env.mj_model, feet)
            count = len(feet.bodies)
            self.insert_threshold = FEET_THRESHOLD
            self.descriptor_bounds = ((0.0,) * count, (1.0,) * count)
            self.qd_grid = GRID_2D if count == 2 else GRID_1D
            self.reward_floor = 0.0
            self.descriptor_names = tuple(f"contact share of {body}" for body in feet.bodies)
        elif self.behavior == "action":
            self.insert_threshold = action_threshold(int(env.action_size))
            if self.descriptor is None:
                self.descriptor_note = (
                    f"note: {self.name} has no final-state descriptor of its own; it runs with the action "
                    f"characterization (the policy's actions on {ACTION_STATES} visited states, paper §4.3)"
                )
        if self.descriptor is not None:
            self._body = descriptor_body(env.mj_model, self.descriptor)
            self._axes = np.asarray(self.descriptor.axes)
        if self.behavior == "final_state":
            self.insert_threshold = self.descriptor.insert_threshold(seconds)
            self.descriptor_bounds = self.descriptor.bounds(seconds)
            if self.descriptor.grid:
                self.qd_grid = GRID_2D if len(self.descriptor.axes) == 2 else GRID_1D
                self.reward_floor = 0.0
            self.descriptor_names = tuple(f"final {'xy'[axis]}" for axis in self.descriptor.axes)

    @property
    def action_size(self) -> int:
        return int(self.unwrapped.action_size)

    def describe(self, data: Any) -> jax.Array:
        """The final-state descriptor of MJX ``data``: the descriptor body's world position on its
        axes (a constant 0 for an env without one: its runs use the action characterization)."""
        if self._body is None:
            return jnp.zeros((1,), jnp.float32)
        return data.xpos[self._body, self._axes].astype(jnp.float32)

    def feet_contacts(self, data: Any) -> jax.Array:
        """Per foot, 1.0 if it touches the floor in MJX ``data`` (:func:`feet_in_contact`).

        MJX 3.17 keeps MJX-JAX's contacts in ``Data._impl.contact`` (its ``Data.contact`` is a
        deprecated alias that warns on every trace)."""
        geoms, floor = self._feet
        return feet_in_contact(data._impl.contact, geoms, floor)

    def feet_step(self, info: dict[str, Any], data: Any) -> dict[str, Any]:
        """The foot-contact descriptor after one more control step ending in ``data``: the sums of
        ``info`` (the previous step's, or the reset's zeros) with this step's contacts added, and
        ``"descriptor"``, per foot the share of the episode's control steps so far that ended with
        the foot on the floor.

        As QDax's ``feet_contact`` tasks (``FeetContactWrapper`` and ``get_feet_contact_proportion``,
        qdax 0.5.0), the share is the mean of a 0/1 contact per foot, a contact of ``dist`` <= 0 with
        the floor. QDax averages the contact of each transition's first state (the reset's
        included, the last step's not); ours, of the states each control step ends in, so that the
        share after a step is final whenever the rollout stops (at ``done`` or the episode's end)
        and the reset state, which no action chose, does not count. Substeps between control steps
        are not read.
        """
        steps = info[FEET_KEYS[0]] + self.feet_contacts(data)
        count = info[FEET_KEYS[1]] + 1.0
        return {FEET_KEYS[0]: steps, FEET_KEYS[1]: count, "descriptor": steps / count}

    def reset(self, rng: jax.Array) -> Any:
        return self._to_brax(self.unwrapped.reset(rng))

    def step(self, state: Any, action: jax.Array) -> Any:
        feet = {key: state.info[key] for key in FEET_KEYS} if self._feet is not None else None
        return self._to_brax(self.unwrapped.step(self._to_playground(state), action), feet)

    def _to_brax(self, pg_state: Any, feet: dict[str, jax.Array] | None = None) -> Any:
        """Playground's state as the contract's; ``feet``: the previous step's foot-contact sums
        (None at a reset: they start at zero, and so does the descriptor)."""
        from brax.envs.base import State

        if self._feet is None:
            added = {"descriptor": self.describe(pg_state.data)}
        elif feet is None:
            count = len(self._feet[0])
            zeros = jnp.zeros((count,), jnp.float32)
            added = {FEET_KEYS[0]: zeros, FEET_KEYS[1]: jnp.zeros((), jnp.float32), "descriptor": zeros}
        else:
            added = self.feet_step(feet, pg_state.data)
        info = {**pg_state.info, **added}
        obs = pg_state.obs
        if isinstance(obs, dict):
            if "state" not in obs:
                raise ValueError(
                    f"{self.name}'s observation is a dict without a 'state' entry (it has {sorted(obs)}): the "
                    "policy reads the 'state' entry"
                )
            info["playground_obs"] = obs
            obs = obs["state"]
        return State(
            pipeline_state=pg_state.data,
            obs=jnp.asarray(obs, jnp.float32),
            reward=jnp.asarray(pg_state.reward, jnp.float32),
            done=jnp.asarray(pg_state.done, jnp.float32),
            metrics=dict(pg_state.metrics),
            info=info,
        )

    def _to_playground(self, state: Any) -> Any:
        from mujoco_playground._src.mjx_env import State

        ours = ("descriptor", "playground_obs", *FEET_KEYS)
        info = {k: v for k, v in state.info.items() if k not in ours}
        obs = state.info.get("playground_obs", state.obs)
        return State(
            data=state.pipeline_state, obs=obs, reward=state.reward, done=state.done, metrics=state.metrics, info=info
        )

    def render(self, states: Any, **options: Any) -> Any:
        """Frames of a rollout by Playground's own renderer (``mujoco_playground.render_array``):
        ``states``, a list of this task's States or one State stacked over time. Brax's HTML replays
        (:mod:`edocs_jax.replay`) do not apply: they read Brax's body transforms, which MJX's
        ``Data`` does not carry."""
        from mujoco_playground import render_array

        if isinstance(states, list | tuple):
            converted: Any = [self._to_playground(s) for s in states]
        else:
            converted = self._to_playground(states)
        return render_array(self.unwrapped.mj_model, converted, **options)

    def draw(self, ax: Any) -> None:
        """The descriptor's bounds under the archive plot: a grey frame (2-D descriptors) or the x
        limits (1-D, whose plot puts the reward on y), and the origin, where a final-state body
        starts. Nothing for the action characterization, which has no bounds."""
        bounds = getattr(self, "descriptor_bounds", None)
        if self.behavior == "action" or bounds is None:
            return
        low, high = bounds
        origin = self.behavior == "final_state"
        if len(low) == 1:
            ax.set_xlim(low[0], high[0])
            if origin:
                ax.axvline(0.0, color="k", linestyle=":", linewidth=1, label="origin")
            return
        from matplotlib.patches import Rectangle

        (x0, y0), (x1, y1) = low, high
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="0.4", label="descriptor bounds"))
        if origin:
            ax.plot(0.0, 0.0, marker="o", color="k", linestyle="", label="origin")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")


def make(
    name: str,
    backend: str = "mjx",
    max_worlds: int = 1024,
    allow_cpu: bool = False,
    config_overrides: dict[str, Any] | None = None,
    verbose: bool = True,
    behavior: str | None = None,
) -> PlaygroundTask:
    """``playground/<Name>`` adapted to the edocs contract (module docstring).

    ``backend``: "mjx" (Playground's ``impl="jax"``) or "mjx_warp" (``impl="warp"``, on an NVIDIA GPU
    unless ``allow_cpu``), whose contact pool is sized for ``max_worlds`` envs stepped at once.
    ``config_overrides``: Playground's flattened config keys (``{"episode_length": 200}``);
    ``impl`` comes from ``backend``. ``verbose``: print the one-line note of an env without a
    final-state descriptor. ``behavior``: None (the env's default) or one of :func:`behaviors`,
    e.g. ``"feet_contact"`` for the envs of :data:`FEET` (MJX-JAX only), refused in one line
    naming the env's valid ones.
    """
    bare = check_name(name)
    message = None if behavior is None else behavior_message(bare, behavior)
    if message is not None:
        raise ValueError(message)
    if backend not in BACKENDS:
        raise ValueError(
            f"backend {backend!r} is invalid for {name}: Playground's envs run on {' or '.join(BACKENDS)}"
        )
    overrides = dict(config_overrides or {})
    if "impl" in overrides:
        raise ValueError("config_overrides must not set 'impl': the backend sets it (mjx: jax, mjx_warp: warp)")
    if backend == WARP_BACKEND:
        from edocs_jax.envs import quiet, warp

        quiet.want_warp()  # MuJoCo's Warp import messages matter now: let them through
        warp.check_warp(allow_cpu)
        sized = load(bare, IMPLS["mjx"], overrides)  # MJX-JAX allocates every candidate: it sizes Warp's pool
        overrides = {**warp_capacity(sized, max_worlds), **overrides}
    if behavior == FEET_CONTACT:
        check_feet_backend(name, backend)  # before Playground builds the env: the refusal comes at once
    task = PlaygroundTask(load(bare, IMPLS[backend], overrides), bare, backend, behavior)
    if verbose and task.descriptor_note is not None:
        print(task.descriptor_note, file=sys.stderr, flush=True)
    return task
