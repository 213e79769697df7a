"""MJX's Warp implementation as the physics of the MJX tasks: ``edocs_jax.envs.make(name, backend="mjx_warp")``.

mujoco-mjx ships two implementations of the same physics behind one API: MJX-JAX (XLA
kernels; Brax's ``backend="mjx"``) and MJX-Warp (``mjx.put_model(m, impl="warp")``), written
in Warp for NVIDIA GPUs and called from XLA as FFI custom calls under ``jit``, ``vmap`` and
``scan``, with CUDA-graph capture. Brax steps its MJX envs through ``brax.mjx.pipeline``;
:func:`use_warp` swaps that module for :class:`WarpPhysics` in an env's innermost
``PipelineEnv``, so the task (rewards, observations, descriptors) is unchanged and reads the
same fields of the physics state.

What differs, and why:

- Warp keeps the contacts of all worlds (the envs of one vmapped batch) in one pool of
  ``naconmax`` slots, and each world's constraint rows in ``njmax`` slots; a step that
  needs more drops contacts (MuJoCo-Warp prints an overflow warning) and so changes the
  physics. The pool is therefore sized from the model and the batch: MJX-JAX's fixed
  contact and constraint counts per world (every candidate pair, the most a world can
  have) times the largest batch the trainer steps at once (``max_worlds``), times a margin.
- The solver options an env sets on its Brax ``System`` (Brax's Ant, Humanoid and our
  AntWall: Newton, 1 iteration, 4 line-search steps, no Euler damping) are copied onto the
  ``MjModel`` Warp is built from, which Brax leaves at the XML's values.
- With that single solver iteration the two implementations take different approximate
  steps (their Newton initialisations differ), so trajectories of the same policy part
  within a few steps, as two runs of a chaotic system do; with a converged solver they agree
  to float32 rounding (``tests/envs/test_warp.py``; the GPU bench's agreement section reports
  both at the tasks' own settings).
- MuJoCo-Warp prints a warning from inside the step whenever the solver or its line search
  stops at its iteration limit. With the tasks' few iterations (one on the Ant) that is
  every step, and MJX-JAX stops at the same limit silently, so those two warnings are
  turned off (:func:`quiet_overflows`); the capacity overflows (contacts, constraint
  rows), which change the physics, still print.
- Warp needs ``warp-lang`` (``pip install "edocs-jax[warp]"``) and an NVIDIA GPU. MuJoCo-Warp
  also runs on the CPU, far slower than MJX-JAX there, so the CPU is refused unless asked for
  (``allow_cpu=True``, for tests).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
from typing import Any

import jax
import numpy as np

from edocs_jax.envs.base import WARP_BACKEND

# mujoco.mjx and brax are imported where used: importing mujoco.mjx without warp-lang prints
# an import error of its own, and check_warp must be the one to speak.

INSTALL_HINT = 'pip install "edocs-jax[warp]" (warp-lang 1.18, for mujoco-mjx 3.17)'
CONTACT_MARGIN = 2.0  # pool slots per MJX-JAX contact slot: room for worlds with more active contacts
SOLVER_OPTIONS = (
    "timestep",
    "iterations",
    "ls_iterations",
    "solver",
    "disableflags",
    "enableflags",
    "cone",
    "integrator",
    "tolerance",
    "ls_tolerance",
    "impratio",
)


def quiet_overflows() -> int:
    """MuJoCo-Warp's overflow-warning mask without the solver's iteration limits (module docstring)."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    return int(OverflowType.ALL & ~(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS))


def with_overflow_warnings(model: Any, mask: int) -> Any:
    """``model`` (an MJX-Warp ``mjx.Model``) printing only the overflows of ``mask`` (``OverflowType`` bits)."""
    return model.replace(opt=model.opt.replace(_impl=model.opt._impl.replace(warn_overflow=mask)))


def warp_installed() -> bool:
    """Whether ``warp-lang`` can be imported (without importing it)."""
    return importlib.util.find_spec("warp") is not None


def cuda_available() -> bool:
    """Whether JAX sees an NVIDIA GPU."""
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


def check_warp(allow_cpu: bool = False) -> None:
    """Raises ``RuntimeError`` saying what to install or where to run when MJX-Warp cannot run here."""
    if not warp_installed():
        raise RuntimeError(f"backend {WARP_BACKEND!r} needs warp-lang, which is not installed: {INSTALL_HINT}")
    if not (allow_cpu or cuda_available()):
        raise RuntimeError(
            f"backend {WARP_BACKEND!r} runs on NVIDIA GPUs, and JAX sees none ({jax.devices()}); "
            "use backend='mjx' (MJX-JAX, faster on a CPU)"
        )


def solver_model(sys: Any) -> Any:
    """A copy of ``sys.mj_model`` with the solver options the env set on the Brax System."""
    model = copy.deepcopy(sys.mj_model)
    for name in SOLVER_OPTIONS:
        if hasattr(model.opt, name) and hasattr(sys.opt, name):
            setattr(model.opt, name, np.asarray(getattr(sys.opt, name)).item())
    return model


def capacity_per_world(mj_model: Any) -> tuple[int, int]:
    """(contacts, constraint rows) of one world in MJX-JAX, which allocates every candidate."""
    from mujoco import mjx

    data = jax.eval_shape(lambda: mjx.make_data(mj_model, impl="jax"))
    return int(data._impl.contact.dist.shape[0]), int(data._impl.efc_J.shape[0])


class WarpPhysics:
    """The ``init`` / ``step`` of ``brax.mjx.pipeline``, on MJX-Warp (module docstring)."""

    def __init__(self, sys: Any, max_worlds: int, margin: float = CONTACT_MARGIN, graph_mode: Any = None):
        """``graph_mode``: MJX's CUDA-graph capture mode (``warp.JaxCallableGraphMode``; None: MJX's
        default, Warp capturing each call's graph); ``NONE`` launches every kernel, to time them."""
        from mujoco import mjx

        if max_worlds < 1:
            raise ValueError(f"max_worlds = {max_worlds} is invalid: the largest batch stepped at once, >= 1")
        self.mj_model = solver_model(sys)
        contacts, rows = capacity_per_world(self.mj_model)
        self.naconmax = max(1, int(np.ceil(margin * contacts * max_worlds)))
        self.njmax = max(1, int(np.ceil(margin * rows)))
        model = mjx.put_model(self.mj_model, impl="warp", graph_mode=graph_mode)
        self.model = with_overflow_warnings(model, quiet_overflows())
        self._data = mjx.make_data(self.mj_model, impl="warp", naconmax=self.naconmax, njmax=self.njmax)
        self._fields = [f.name for f in dataclasses.fields(mjx.Data)]

    def init(self, sys: Any, q: jax.Array, qd: jax.Array, act: Any = None, ctrl: Any = None, debug: bool = False):
        from mujoco import mjx

        data = self._data.replace(qpos=q, qvel=qd)
        if act is not None:
            data = data.replace(act=act)
        if ctrl is not None:
            data = data.replace(ctrl=ctrl)
        return self._brax_state(sys, mjx.forward(self.model, data))

    def step(self, sys: Any, state: Any, act: jax.Array, debug: bool = False):
        from mujoco import mjx

        data = mjx.Data(**{name: getattr(state, name) for name in self._fields}).replace(ctrl=act)
        return self._brax_state(sys, mjx.step(self.model, data))

    def _brax_state(self, sys: Any, data: Any) -> Any:
        """Brax's MJX state of ``data``: body transforms and velocities as ``brax.mjx.pipeline`` makes them."""
        from brax.base import Motion, Transform
        from brax.mjx.base import State

        x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
        cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
        offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[sys.body_rootid[1:]])
        xd = offset.vmap().do(cvel)
        # Brax's contact view reads MJX-JAX's fixed contact layout; no task of ours uses it.
        fields = {name: getattr(data, name) for name in self._fields}
        return State(q=data.qpos, qd=data.qvel, x=x, xd=xd, contact=None, **fields)


def pipeline_env(env: Any) -> Any:
    """The innermost Brax ``PipelineEnv`` under ``env``'s wrappers."""
    # Brax's wrappers forward attribute reads to the env they wrap, so walk down explicitly:
    # setting the pipeline on a wrapper would leave the wrapped env stepping on MJX-JAX.
    while not hasattr(type(env), "pipeline_init") and hasattr(env, "env"):
        env = env.env
    if not hasattr(type(env), "pipeline_init") or getattr(env, "backend", None) != "mjx":
        raise ValueError(f"{type(env).__name__} is not a Brax MJX env: MJX-Warp replaces the MJX pipeline only")
    return env


def use_warp(
    env: Any, max_worlds: int, allow_cpu: bool = False, margin: float = CONTACT_MARGIN, graph_mode: Any = None
) -> Any:
    """Steps ``env`` (built with ``backend="mjx"``) on MJX-Warp from now on; returns ``env``.

    ``max_worlds``: the largest number of envs stepped at once (one vmapped batch, all seeds
    together), which sizes the shared contact pool. ``graph_mode``: see :class:`WarpPhysics`.
    """
    check_warp(allow_cpu)
    inner = pipeline_env(env)
    inner._pipeline = WarpPhysics(inner.sys, max_worlds, margin, graph_mode)
    return env
