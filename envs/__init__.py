"""Environments of edocs-jax, by name: ``edocs_jax.envs.make(name, **options)``.

Every env keeps the contract of :mod:`edocs_jax.envs.base` (a Brax ``Env`` whose
``State.info["descriptor"]`` is the behaviour descriptor). Factories are named by
``"module:attribute"`` and imported on first use, so the tiny pure-jnp tasks do not pay
for importing MuJoCo. MuJoCo Playground's environments are named ``"playground/<Name>"``
(:mod:`edocs_jax.envs.playground`; listed by :func:`names` when Playground is installed).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from edocs_jax.envs import playground, playground_tasks, quiet
from edocs_jax.envs.base import (
    ALL_BEHAVIORS,
    BEHAVIORS,
    CONTRACT,
    FEET_CONTACT,
    PHYSICS_BACKENDS,
    WARP_BACKEND,
    EpisodeMetric,
    TaskSpec,
    check_contract,
    label,
    task_spec,
)

# Before any env module imports Brax (and with it mujoco.mjx): MuJoCo's "Failed to import
# warp" lines stay off the screen unless the Warp implementation was asked for.
quiet.install()

# name -> "module:factory"; the factory takes the options of make() as keywords.
_REGISTRY: dict[str, str] = {
    "point_maze": "edocs_jax.envs.point:PointMaze",
    "four_peaks": "edocs_jax.envs.point:FourPeaks",
    "antwall": "edocs_jax.envs.antwall:AntWall",
    "halfcheetah_fwdbwd": "edocs_jax.envs.locomotion:halfcheetah_fwdbwd",
    "halfcheetah_fwd": "edocs_jax.envs.locomotion:halfcheetah_fwd",
    "halfcheetah_bwd": "edocs_jax.envs.locomotion:halfcheetah_bwd",
    "ant_fwdbwd": "edocs_jax.envs.locomotion:ant_fwdbwd",
    "ant_fwd": "edocs_jax.envs.locomotion:ant_fwd",
    "ant_bwd": "edocs_jax.envs.locomotion:ant_bwd",
    "hopper": "edocs_jax.envs.locomotion:hopper",
    "walker2d": "edocs_jax.envs.locomotion:walker2d",
    "ant": "edocs_jax.envs.locomotion:ant",
    "humanoid": "edocs_jax.envs.locomotion:humanoid",
}


def register(name: str, factory: str | Callable[..., Any]) -> None:
    """Adds an env under ``name``; ``factory`` is a callable or a "module:attribute" path."""
    if not name or name != name.lower():
        raise ValueError(f"env names are non-empty and lower case, got {name!r}")
    _REGISTRY[name] = factory  # type: ignore[assignment]


def names() -> tuple[str, ...]:
    """The registered env names, sorted, then Playground's as ``playground/<Name>`` when it is installed."""
    return tuple(sorted(_REGISTRY)) + playground_tasks.names()


def check_name(name: str) -> None:
    """Raises ``ValueError`` listing the known names when ``name`` is not registered (for a
    ``playground/<Name>``: the closest Playground names, or how to install Playground)."""
    if playground_tasks.is_playground(name):
        playground_tasks.check_name(name)
    elif name not in _REGISTRY:
        # Playground's 54 names are left out of the list (one line stays readable) and named by
        # their form; a name spelt as Playground spells its own (CamelCase, or a near miss of the
        # prefix) gets the closest of them.
        hint = f"; Playground's envs are named {playground_tasks.PREFIX}<Name> (envs.names() lists them)"
        bare = name.split("/")[-1] if isinstance(name, str) else ""
        close = playground_tasks.closest(bare) if bare != bare.lower() or "/" in str(name) else []
        if close:
            hint = f"; did you mean {' or '.join(repr(playground_tasks.PREFIX + c) for c in close)}?"
        raise ValueError(f"unknown env {name!r}; known envs: {', '.join(sorted(_REGISTRY))}{hint}")


# The tasks simulated by a physics engine, which take ``backend=`` (the point masses do not).
PHYSICS_TASKS = frozenset(
    name for name, factory in _REGISTRY.items() if not factory.startswith("edocs_jax.envs.point:")
) | frozenset(playground_tasks.names())


def default_backend() -> str:
    """The physics the MJX tasks get when none is named: MJX-JAX ("mjx").

    Measured on one H100 (BENCHMARKS.md, 2026-12-15): MJX-Warp is slower on AntWall at
    every batch the paper runs (0.85x at 200 envs, 0.59x at 1 000, 0.37x at 6 000) and
    8.7x faster on HalfCheetah at 1 000, where its agreement on the GPU is still to be
    measured; so MJX-JAX stays the default and Warp is named per run (``backend="mjx_warp"``).
    """
    return "mjx"


def make(name: str, **options: Any) -> Any:
    """Builds the env registered as ``name`` with the given options.

    ``backend="mjx_warp"`` builds the MJX task and steps it on MJX's Warp implementation
    (:mod:`edocs_jax.envs.warp`); it takes ``max_worlds``, the largest batch stepped at once (default
    1 024), and ``allow_cpu`` (tests). ``"playground/<Name>"`` takes the options of
    :func:`edocs_jax.envs.playground.make` (``config_overrides``: Playground's config keys).
    """
    check_name(name)
    if playground_tasks.is_playground(name):  # its own backends: Playground's impl="jax" or "warp"
        return playground.make(name, **options)
    if options.get("backend") == WARP_BACKEND:
        from edocs_jax.envs import warp

        quiet.want_warp()  # MuJoCo's Warp import messages matter now: let them through
        max_worlds = options.pop("max_worlds", 1024)
        allow_cpu = options.pop("allow_cpu", False)
        warp.check_warp(allow_cpu)  # before the MJX model is built: the error comes at once
        return warp.use_warp(make(name, **{**options, "backend": "mjx"}), max_worlds, allow_cpu)
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        module_name, attribute = factory.split(":")
        factory = getattr(importlib.import_module(module_name), attribute)
    env = factory(**options)
    env.name = name  # the label of runs and results folders (envs.base.label)
    return env


__all__ = [
    "ALL_BEHAVIORS",
    "BEHAVIORS",
    "CONTRACT",
    "FEET_CONTACT",
    "PHYSICS_BACKENDS",
    "PHYSICS_TASKS",
    "WARP_BACKEND",
    "EpisodeMetric",
    "TaskSpec",
    "check_contract",
    "check_name",
    "default_backend",
    "label",
    "make",
    "names",
    "register",
    "task_spec",
]
