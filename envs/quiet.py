"""Keeps the physics libraries' noise off the user's screen and out of the working folder.

- MuJoCo's ``mujoco.mjx.warp`` prints "Failed to import warp: ..." and "Failed to import
  mujoco_warp: ..." on stdout whenever ``mujoco.mjx`` is imported without a working
  warp-lang, which happens on every Brax import, the point maze's included. The lines
  matter only to MuJoCo's Warp implementation; :func:`show_warp_import_messages` decides
  whether they are shown, and what was held back stays readable through
  :func:`held_warp_messages` (for a backend that needs Warp, to say why it cannot run).
  They are held back from any module of ``mujoco.mjx`` that prints them, so that a user who
  imports ``edocs_jax`` first and then Brax or MJX for an env of their own sees none either.
- MuJoCo's C library appends each of its warnings to ``MUJOCO_LOG.TXT`` in the working
  folder (and prints it) unless a handler is set: when ``mujoco`` is imported, its warnings
  become Python warnings of :class:`MujocoWarning` instead (:func:`route_mujoco_warnings`),
  which can be filtered and which write no file.
- Brax's ``mjcf.load`` warns that Brax's pipelines "are not actively being maintained", and
  Brax's own HalfCheetah asset uses a compiler attribute that MuJoCo calls deprecated;
  :func:`brax_loading` silences those two warnings around our own loads.

Each acts on those messages only; anything else the libraries print or warn passes through.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import io
import os
import sys
import warnings
from collections.abc import Iterator
from typing import Any

MJX_PACKAGE = "mujoco.mjx"  # its modules may print the Warp lines (mujoco.mjx.warp does today)
WARP_MESSAGES = ("Failed to import warp:", "Failed to import mujoco_warp:")
WARP_ENV_VAR = "EDOCS_MJX_WARP"
"""Set to 1 to see MuJoCo's Warp import messages (the MJX-Warp backend sets it)."""

_held: list[str] = []
_warp_wanted = False


def want_warp() -> None:
    """Called by the MJX-Warp backend (``edocs_jax.envs.make(..., backend="mjx_warp")``): from now on
    MuJoCo's Warp import messages reach the screen (if ``mujoco.mjx`` is not imported yet)."""
    global _warp_wanted
    _warp_wanted = True


def show_warp_import_messages() -> bool:
    """Whether MuJoCo's "Failed to import warp" lines reach the screen: only when the Warp
    implementation was asked for, by the MJX-Warp backend (:func:`want_warp`) or by
    ``EDOCS_MJX_WARP=1`` in the environment, before MuJoCo is first imported. The one switch
    for them."""
    return _warp_wanted or os.environ.get(WARP_ENV_VAR, "") not in ("", "0")


def held_warp_messages() -> str:
    """What MuJoCo printed about Warp while it was held back ("" if nothing was)."""
    return "".join(_held)


class MujocoWarning(UserWarning):
    """A warning of MuJoCo's C library (a model's compiler, a simulation's instability)."""


def _warn(message: str) -> None:
    warnings.warn(f"MuJoCo: {message.strip()}", MujocoWarning, stacklevel=2)


def route_mujoco_warnings(mujoco: Any) -> None:
    """MuJoCo's warnings as Python warnings, instead of lines on stdout and in
    ``MUJOCO_LOG.TXT`` of the working folder; a handler set before is kept."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_warn)


class _QuietLoader(importlib.abc.Loader):
    """Runs the wrapped loader; with ``hold_warp``, stdout is captured and every line but
    Warp's re-printed; ``after`` is called with the module once it has run."""

    def __init__(self, loader: importlib.abc.Loader, hold_warp: bool, after: Any = None):
        self.loader, self.hold_warp, self.after = loader, hold_warp, after

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        if not self.hold_warp:
            self.loader.exec_module(module)
        else:
            captured = io.StringIO()
            try:
                with contextlib.redirect_stdout(captured):
                    self.loader.exec_module(module)
            finally:
                for line in captured.getvalue().splitlines(keepends=True):
                    if line.startswith(WARP_MESSAGES):
                        _held.append(line)
                    else:
                        sys.stdout.write(line)
        if self.after is not None:
            self.after(module)


class _QuietWarpFinder(importlib.abc.MetaPathFinder):
    """Finds ``mujoco`` and the modules of ``mujoco.mjx`` as usual and wraps their loaders
    in :class:`_QuietLoader`."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        in_mjx = name == MJX_PACKAGE or name.startswith(MJX_PACKAGE + ".")
        hold_warp = in_mjx and not show_warp_import_messages()
        if name != "mujoco" and not hold_warp:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            after = route_mujoco_warnings if name == "mujoco" else None
            spec.loader = _QuietLoader(spec.loader, hold_warp, after)
        return spec


def install() -> None:
    """Holds back MuJoCo's Warp import messages and routes its warnings from now on
    (idempotent, no import done).

    Acts when ``mujoco`` and ``mujoco.mjx`` are first imported, so it must run before anything
    imports Brax or MuJoCo: ``envs/__init__.py`` calls it first. Where ``mujoco`` was imported
    already, its warnings are routed at once.
    """
    if not any(isinstance(finder, _QuietWarpFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, _QuietWarpFinder())
    if "mujoco" in sys.modules:
        route_mujoco_warnings(sys.modules["mujoco"])


@contextlib.contextmanager
def brax_loading() -> Iterator[None]:
    """Silences Brax's "not actively being maintained" warning of ``mjcf.load``, and MuJoCo's
    deprecation of the ``settotalmass`` attribute of Brax's own assets (only those two)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Brax System, piplines and environments are not actively")
        warnings.filterwarnings("ignore", message=r"MuJoCo: compiler attribute 'settotalmass' is deprecated")
        yield
