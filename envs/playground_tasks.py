"""Which MuJoCo Playground envs exist, and the behaviours each one's task can describe.

Read by :mod:`edocs_jax.envs.playground`, which builds the tasks; kept apart so that the table of
names and descriptors reads in one place, and is known without importing Playground.

- :data:`ALL_ENVS`: Playground 0.2.0's registry; :data:`MENAGERIE` the envs whose robots it loads
  from the MuJoCo Menagerie;
- :data:`DESCRIPTORS`: each family's final-state descriptor (a body's final position, with the
  bounds that make coverage and QD-score defined);
- :data:`FEET`: the robots with feet, whose ``behavior="feet_contact"`` descriptor is, per foot,
  the share of the episode's control steps on the floor (:func:`feet_in_contact`);
- the action characterization's threshold (paper §4.3) for every other env.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib.util
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.envs.base import BEHAVIORS, FEET_CONTACT

PREFIX = "playground/"
INSTALL_HINT = 'pip install -e ".[playground]" (playground 0.2.0)'
ACTION_RMS_THRESHOLD = 0.05  # as the paper's action tasks (edocs_jax.envs.locomotion)
ACTION_STATES = 20
POSITION_THRESHOLD = 0.5  # metres, as the paper's final-(x, y) tasks
ARENA_THRESHOLD_FRACTION = 1 / 20  # of an arena's side: the point maze's 0.1 in its side of 2
GRID_2D = (20, 20)
GRID_1D = (50,)
FEET_THRESHOLD = 0.05  # a twentieth of a contact share's [0, 1], as ARENA_THRESHOLD_FRACTION of an arena
FEET_KEYS = ("feet_contact_steps", "feet_control_steps")  # the running sums the task carries in State.info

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


@dataclasses.dataclass(frozen=True)
class Feet:
    """A robot's feet for the foot-contact descriptor: per foot, the share of the episode's
    control steps after which that foot touches the floor.

    ``bodies``: one body per foot, in the descriptor's order; a foot is every geom of its body
    (the humanoid's foot bodies hold two capsules each). ``floor``: the floor geom's name.
    """

    bodies: tuple[str, ...]
    floor: str
    what: str


FEET: dict[str, Feet] = {
    # Bodies and floors as named in Playground 0.2.0's dm_control_suite/xmls (walker.xml, ...).
    **{name: Feet(("left_foot", "right_foot"), "floor", "left and right foot of the walker")
       for name in ("WalkerStand", "WalkerWalk", "WalkerRun")},
    "CheetahRun": Feet(("bfoot", "ffoot"), "ground", "back and front foot of the cheetah"),
    **{name: Feet(("foot",), "floor", "the hopper's foot") for name in ("HopperStand", "HopperHop")},
    **{name: Feet(("left_foot", "right_foot"), "floor", "left and right foot of the humanoid")
       for name in ("HumanoidStand", "HumanoidWalk", "HumanoidRun")},
}
"""The Playground envs whose robot has feet, which take ``behavior="feet_contact"``. The Menagerie
robots are left out: Playground names their foot geoms in Python (``go1_constants.FEET_GEOMS``
and the like), but their floors and contact pairs are in scene files that are not here to check
against."""


def behaviors(name: str) -> tuple[str, ...]:
    """The behaviour characterizations the Playground env ``name`` (bare) takes, its default first:
    the final state where it has a :data:`DESCRIPTORS` entry, ``"feet_contact"`` where it has
    :data:`FEET`, and the action characterization, which every env has."""
    return (
        *(("final_state",) if name in DESCRIPTORS else ()),
        *((FEET_CONTACT,) if name in FEET else ()),
        "action",
    )


def feet_names() -> str:
    """The envs of :data:`FEET`, for messages: ``playground/CheetahRun, playground/HopperHop, ...``."""
    return ", ".join(PREFIX + name for name in sorted(FEET))


def behavior_message(name: str, behavior: object) -> str | None:
    """Why ``behavior`` is not one of the Playground env ``name``'s (bare), in one line; None when it is."""
    valid = behaviors(name)
    if behavior in valid:
        return None
    why = f" (feet_contact: the envs whose robot has feet, {feet_names()})" if behavior == FEET_CONTACT else ""
    return f"behavior = {behavior!r} is invalid for {PREFIX}{name}{why}; its behaviours: {', '.join(map(repr, valid))}"


def feet_contact_message(env: str, registered: bool) -> str | None:
    """Why ``behavior = 'feet_contact'`` is invalid for the env named ``env``, in one line; None
    when it is valid, or when the name is neither a Playground one nor ``registered`` (the label
    of a user's env object, which the trainer checks itself)."""
    if env.startswith(PREFIX):
        bare = env[len(PREFIX):]
        return behavior_message(bare, FEET_CONTACT) if bare in ALL_ENVS else None
    if not registered:
        return None
    return (f"behavior = 'feet_contact' is invalid for {env!r}: it is for the Playground envs whose robot has "
            f"feet ({feet_names()}); {env}'s behaviours: {', '.join(map(repr, BEHAVIORS))}")


def check_feet_backend(name: str, backend: str) -> None:
    """ValueError in one line unless the foot-contact descriptor of ``name`` runs on ``backend``:
    MJX-JAX only, whose ``Data`` holds each world's own contacts (MJX-Warp keeps one contact pool
    for the whole batch)."""
    if backend != "mjx":
        raise ValueError(
            f"behavior 'feet_contact' is invalid on backend {backend!r} for {name}: it reads MJX-JAX's per-world "
            "Data.contact; use backend 'mjx'"
        )


def foot_geoms(mj_model: Any, feet: Feet) -> tuple[np.ndarray, int]:
    """The geom ids of each foot of ``feet`` (feet x most geoms of a foot, padded with -1) and the
    floor's geom id, in ``mj_model``; ValueError naming a foot without geoms."""
    geom_body = np.asarray(mj_model.geom_bodyid)
    per_foot = []
    for body in feet.bodies:
        geoms = np.flatnonzero(geom_body == mj_model.body(body).id)
        if not len(geoms):
            raise ValueError(f"foot body {body!r} has no geoms to touch the floor with")
        per_foot.append(geoms)
    table = np.full((len(per_foot), max(len(g) for g in per_foot)), -1, np.int32)
    for i, geoms in enumerate(per_foot):
        table[i, : len(geoms)] = geoms
    return table, int(mj_model.geom(feet.floor).id)


def feet_in_contact(contact: Any, geoms: np.ndarray, floor: int) -> jax.Array:
    """Per foot, 1.0 if any of its ``geoms`` (a row of :func:`foot_geoms`' table) touches the
    ``floor`` geom in MJX's ``contact`` (``Data.contact``), else 0.0.

    A contact touches when its ``dist`` is <= 0 (no gap; negative: penetration), QDax's test.
    MJX-JAX's contact arrays hold every candidate pair of the model, touching or not, with
    ``geom`` (n, 2) their geom ids in either order: the test reads all of them. A model's
    ``max_geom_pairs`` (the walker's 4, the hopper's 2) culls no floor pair: MJX 3.17's broad
    phase skips planes (``collision_driver._GEOM_NO_BROADPHASE``).
    """
    geom = jnp.asarray(contact.geom).reshape(-1, 2)
    first, second = geom[:, 0], geom[:, 1]
    # The geom on the other side of a floor contact; -2 (no geom) otherwise.
    other = jnp.where(first == floor, second, jnp.where(second == floor, first, -2))
    touching = jnp.asarray(contact.dist).reshape(-1) <= 0
    geoms = jnp.asarray(geoms)
    is_foot = (other[None, :, None] == geoms[:, None, :]) & (geoms[:, None, :] >= 0)  # the table's -1 pads
    hit = touching[None, :, None] & is_foot
    return jnp.any(hit, axis=(1, 2)).astype(jnp.float32)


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
