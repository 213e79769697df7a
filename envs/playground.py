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
- the behaviour descriptor is the env family's final state (:data:`DESCRIPTORS`): the final
  (x, y) of the body for the point mass, swimmer, fish and humanoid and of the floating base for
  the locomotion robots, the final x of the torso for the planar cheetah, walker and hopper. Its
  bounds are the arena's floor, or the distance the task's target speed covers in one episode of
  the env's config, so that coverage and QD-score are defined (not for the Menagerie robots, whose
  rewards have no stated floor). Every other env (cartpole, acrobot, pendulum, finger,
  ball-in-cup, manipulation) has no stated final-state descriptor: it says so in one line when
  built and runs with the action characterization (paper §4.3), whose insertion threshold is the
  paper tasks' 0.05 RMS per action. The position is MJX's ``Data.xpos`` after the step, as the
  paper's Brax tasks read theirs (``pipeline_state.x``): MuJoCo computes it from the ``qpos`` its
  last physics substep started from, one ``sim_dt`` before the step's end.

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

import dataclasses
import difflib
import importlib.util
import math
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.envs.base import WARP_BACKEND

PREFIX = "playground/"
INSTALL_HINT = 'pip install -e ".[playground]" (playground 0.2.0)'
BACKENDS = ("mjx", WARP_BACKEND)
IMPLS = {"mjx": "jax", WARP_BACKEND: "warp"}
ACTION_RMS_THRESHOLD = 0.05  # as the paper's action tasks (edocs_jax.envs.locomotion)
ACTION_STATES = 20
POSITION_THRESHOLD = 0.5  # metres, as the paper's final-(x, y) tasks
ARENA_THRESHOLD_FRACTION = 1 / 20  # of an arena's side: the point maze's 0.1 in its side of 2
GRID_2D = (20, 20)
GRID_1D = (50,)

# Playground 0.2.0's registry (mujoco_playground.registry.ALL_ENVS), in its order: listed here so
# that names() and check_name() answer without importing Playground (about 10 s of imports);
# tests/interop/test_playground.py checks the list against the registry.
DM_CONTROL = (
    "AcrobotSwingup", "AcrobotSwingupSparse", "BallInCup", "CartpoleBalance", "CartpoleBalanceSparse",
    "CartpoleSwingup", "CartpoleSwingupSparse", "CheetahRun", "FingerSpin", "FingerTurnEasy", "FingerTurnHard",
    "FishSwim", "HopperHop", "HopperStand", "HumanoidStand", "HumanoidWalk", "HumanoidRun", "PendulumSwingup",
    "PointMass", "ReacherEasy", "ReacherHard", "SwimmerSwimmer6", "WalkerRun", "WalkerStand", "WalkerWalk",
)
LOCOMOTION = (
    "ApolloJoystickFlatTerrain", "BarkourJoystick", "BerkeleyHumanoidJoystickFlatTerrain",
    "BerkeleyHumanoidJoystickRoughTerrain", "G1JoystickFlatTerrain", "G1JoystickRoughTerrain",
    "Go1JoystickFlatTerrain", "Go1JoystickRoughTerrain", "Go1Getup", "Go1Handstand", "Go1Footstand",
    "H1InplaceGaitTracking", "H1JoystickGaitTracking", "Op3Joystick", "SpotFlatTerrainJoystick", "SpotGetup",
    "SpotJoystickGaitTracking", "T1JoystickFlatTerrain", "T1JoystickRoughTerrain",
)
MANIPULATION = (
    "AlohaHandOver", "AlohaSinglePegInsertion", "PandaPickCube", "PandaPickCubeOrientation",
    "PandaPickCubeCartesian", "PandaOpenCabinet", "PandaRobotiqPushCube", "LeapCubeReorient",
    "LeapCubeRotateZAxis", "AeroCubeRotateZAxis",
)
ALL_ENVS = DM_CONTROL + LOCOMOTION + MANIPULATION
MENAGERIE = frozenset(LOCOMOTION + MANIPULATION)  # Playground loads their robots from the Menagerie


@dataclasses.dataclass(frozen=True)
class Descriptor:
    """A final-state descriptor: the world position of ``body`` on ``axes`` (0: x, 1: y).

    ``body``: a body name of the env's model, or None for the body of its first free joint (a
    locomotion robot's floating base). The bounds are a square (or segment) around the origin,
    where every one of these bodies starts: of half-side ``half`` metres for an arena (its floor's
    half-size), or, with ``speed``, the distance covered at that speed in one episode of the env's
    config (``episode_length * ctrl_dt`` seconds; a task's own target speed, Playground's
    ``_RUN_SPEED`` and the like, or 1 m/s for a standing task). ``threshold``: the archive's
    insertion distance in metres; None: a twentieth of the bounds' side, as the point maze's 0.1 in
    its [-1, 1]^2. ``grid``: whether coverage and QD-score are reported, on a 20 x 20 (or 50-cell)
    grid from a reward floor of 0 (DM Control's per-step rewards lie in [0, 1]); the Menagerie
    robots' rewards carry penalties of no stated floor, so they get none.
    """

    body: str | None
    axes: tuple[int, ...]
    what: str
    half: float | None = None
    speed: float | None = None
    threshold: float | None = None
    grid: bool = True

    def half_side(self, seconds: float) -> float:
        """Half the side of the bounds, in metres, for an episode of ``seconds``."""
        return float(self.half) if self.half is not None else float(self.speed) * seconds

    def bounds(self, seconds: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        half = self.half_side(seconds)
        return tuple(-half for _ in self.axes), tuple(half for _ in self.axes)

    def insert_threshold(self, seconds: float) -> float:
        if self.threshold is not None:
            return float(self.threshold)
        return ARENA_THRESHOLD_FRACTION * 2 * self.half_side(seconds)


def arena(body: str, half: float, what: str) -> Descriptor:
    """The final (x, y) of ``body`` in a square arena of side ``2 * half`` (its floor's size)."""
    return Descriptor(body, (0, 1), what, half=half)


def reach(body: str | None, axes: tuple[int, ...], speed: float, what: str, grid: bool = True) -> Descriptor:
    """A body's final position within ``speed`` times the episode's seconds of the start."""
    return Descriptor(body, axes, what, speed=speed, threshold=POSITION_THRESHOLD, grid=grid)


DESCRIPTORS: dict[str, Descriptor] = {
    # The arenas' half-sizes are their floors' (point_mass.xml, swimmer.xml, fish.xml).
    "PointMass": arena("pointmass", 0.3, "final (x, y) of the point mass in its 0.6 m arena"),
    "SwimmerSwimmer6": arena("head", 2.0, "final (x, y) of the swimmer's head over its 4 m floor"),
    "FishSwim": arena("torso", 0.5, "final (x, y) of the fish's torso over its 1 m floor"),
    **{
        name: reach("torso", (0, 1), speed, f"final (x, y) of the humanoid's torso (within {speed} m/s)")
        for name, speed in (("HumanoidStand", 1.0), ("HumanoidWalk", 1.0), ("HumanoidRun", 10.0))
    },
    "CheetahRun": reach("torso", (0,), 10.0, "final x of the cheetah's torso (within 10 m/s)"),
    **{
        name: reach("torso", (0,), speed, f"final x of the walker's torso (within {speed} m/s)")
        for name, speed in (("WalkerStand", 1.0), ("WalkerWalk", 1.0), ("WalkerRun", 8.0))
    },
    **{
        name: reach("torso", (0,), 2.0, "final x of the hopper's torso (within 2 m/s)")
        for name in ("HopperStand", "HopperHop")
    },
    **{
        name: reach(None, (0, 1), 1.0, "final (x, y) of the robot's floating base (within 1 m/s)", grid=False)
        for name in LOCOMOTION
    },
}


def installed() -> bool:
    """Whether MuJoCo Playground can be imported (without importing it)."""
    return importlib.util.find_spec("mujoco_playground") is not None


def is_playground(name: object) -> bool:
    """Whether ``name`` is of the form ``playground/<Name>``."""
    return isinstance(name, str) and name.startswith(PREFIX)


def names() -> tuple[str, ...]:
    """Every Playground env as ``playground/<Name>``, when Playground is installed (else none)."""
    return tuple(PREFIX + name for name in ALL_ENVS) if installed() else ()


def closest(bare: str, n: int = 3) -> list[str]:
    """The Playground names closest to ``bare``, case aside (``cheetahrun`` finds ``CheetahRun``)."""
    lower = {name.lower(): name for name in ALL_ENVS}
    return [lower[m] for m in difflib.get_close_matches(bare.lower(), list(lower), n=n, cutoff=0.5)]


def check_name(name: str) -> str:
    """The Playground name of ``playground/<Name>``; ``ValueError`` in one line for an unknown one
    (with the closest names) or when Playground is not installed."""
    if not is_playground(name):
        raise ValueError(f"{name!r} is not a Playground env name: write it {PREFIX}<Name>, e.g. {PREFIX}CheetahRun")
    bare = name[len(PREFIX):]
    if not installed():
        raise ValueError(f"env {name!r} needs MuJoCo Playground, which is not installed: {INSTALL_HINT}")
    if bare not in ALL_ENVS:
        close = closest(bare)
        hint = (f"did you mean {' or '.join(repr(PREFIX + c) for c in close)}?" if close
                else f"Playground's {len(ALL_ENVS)} envs are listed by edocs_jax.envs.names()")
        raise ValueError(f"unknown Playground env {name!r}; {hint}")
    return bare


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


def root_body(mj_model: Any) -> int:
    """The body of the model's first free joint (a floating base); ValueError if it has none."""
    import mujoco

    free = np.flatnonzero(np.asarray(mj_model.jnt_type) == int(mujoco.mjtJoint.mjJNT_FREE))
    if not len(free):
        raise ValueError("the model has no free joint, so no floating base to describe")
    return int(mj_model.jnt_bodyid[free[0]])


def descriptor_body(mj_model: Any, descriptor: Descriptor) -> int:
    """The body id of ``descriptor`` in ``mj_model``."""
    if descriptor.body is None:
        return root_body(mj_model)
    return int(mj_model.body(descriptor.body).id)


def action_threshold(action_size: int, states: int = ACTION_STATES) -> float:
    """The action characterization's insertion threshold: 0.05 RMS per action over ``states`` states."""
    return ACTION_RMS_THRESHOLD * math.sqrt(states * action_size)


class PlaygroundTask:
    """A Playground env with the edocs contract (module docstring).

    ``State`` is Brax's (``brax.envs.base.State``): ``pipeline_state`` holds MJX's ``Data``, ``obs``
    the flat observation, ``info`` Playground's info with ``"descriptor"`` added (and, for a dict
    observation, the whole observation under ``"playground_obs"``, which Playground's ``step`` reads
    back), ``metrics`` Playground's metrics. ``unwrapped`` is Playground's env.
    """

    def __init__(self, env: Any, name: str, backend: str):
        self.unwrapped = env
        self.name = PREFIX + name
        self.backend = backend
        config = env._config
        self.episode_length = int(config.episode_length)
        self.dt = float(config.ctrl_dt)
        seconds = self.episode_length * self.dt
        self.descriptor = DESCRIPTORS.get(name)
        self.descriptor_note: str | None = None
        self._body: int | None = None
        if self.descriptor is None:
            self.behavior = "action"
            self.insert_threshold = action_threshold(int(env.action_size))
            self.descriptor_note = (
                f"note: {self.name} has no final-state descriptor of its own; it runs with the action "
                f"characterization (the policy's actions on {ACTION_STATES} visited states, paper §4.3)"
            )
        else:
            self.behavior = "final_state"
            self.insert_threshold = self.descriptor.insert_threshold(seconds)
            self.descriptor_bounds = self.descriptor.bounds(seconds)
            if self.descriptor.grid:
                self.qd_grid = GRID_2D if len(self.descriptor.axes) == 2 else GRID_1D
                self.reward_floor = 0.0
            self._body = descriptor_body(env.mj_model, self.descriptor)
            self._axes = np.asarray(self.descriptor.axes)

    @property
    def action_size(self) -> int:
        return int(self.unwrapped.action_size)

    def describe(self, data: Any) -> jax.Array:
        """The behaviour descriptor of MJX ``data``: the descriptor body's world position on its axes
        (a constant 0 for an env without one: its runs use the action characterization)."""
        if self._body is None:
            return jnp.zeros((1,), jnp.float32)
        return data.xpos[self._body, self._axes].astype(jnp.float32)

    def reset(self, rng: jax.Array) -> Any:
        return self._to_brax(self.unwrapped.reset(rng))

    def step(self, state: Any, action: jax.Array) -> Any:
        return self._to_brax(self.unwrapped.step(self._to_playground(state), action))

    def _to_brax(self, pg_state: Any) -> Any:
        from brax.envs.base import State

        info = {**pg_state.info, "descriptor": self.describe(pg_state.data)}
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

        info = {k: v for k, v in state.info.items() if k not in ("descriptor", "playground_obs")}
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
        """The descriptor's bounds (grey frame) and the origin, where the body starts, under the
        archive plot (2-D descriptors; the plot draws no 1-D archive)."""
        if self.descriptor is None or len(self.descriptor.axes) != 2:
            return
        from matplotlib.patches import Rectangle

        (x0, y0), (x1, y1) = self.descriptor_bounds
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="0.4", label="descriptor bounds"))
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
) -> PlaygroundTask:
    """``playground/<Name>`` adapted to the edocs contract (module docstring).

    ``backend``: "mjx" (Playground's ``impl="jax"``) or "mjx_warp" (``impl="warp"``, on an NVIDIA GPU
    unless ``allow_cpu``), whose contact pool is sized for ``max_worlds`` envs stepped at once.
    ``config_overrides``: Playground's flattened config keys (``{"episode_length": 200}``);
    ``impl`` comes from ``backend``. ``verbose``: print the one-line note of an env without a
    final-state descriptor.
    """
    bare = check_name(name)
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
    task = PlaygroundTask(load(bare, IMPLS[backend], overrides), bare, backend)
    if verbose and task.descriptor_note is not None:
        print(task.descriptor_note, file=sys.stderr, flush=True)
    return task
