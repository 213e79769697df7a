"""Keeps two import-time messages of the physics libraries off the user's screen.

- MuJoCo's ``mujoco.mjx.warp`` prints "Failed to import warp: ..." and "Failed to import
  mujoco_warp: ..." on stdout whenever ``mujoco.mjx`` is imported without warp-lang
  installed, which happens on every Brax import, the point maze's included. The lines
  matter only to MuJoCo's Warp implementation; :func:`show_warp_import_messages` decides
  whether they are shown, and what was held back stays readable through
  :func:`held_warp_messages` (for a backend that needs Warp, to say why it cannot run).
- Brax's ``mjcf.load`` warns that Brax's pipelines "are not actively being maintained";
  :func:`brax_loading` silences that one warning around our own loads.

Both act on those messages only; anything else the libraries print or warn passes through.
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

WARP_MODULE = "mujoco.mjx.warp"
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


class _QuietLoader(importlib.abc.Loader):
    """Runs the wrapped loader with stdout captured; re-prints every line but Warp's."""

    def __init__(self, loader: importlib.abc.Loader):
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> Any:
        return self.loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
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


class _QuietWarpFinder(importlib.abc.MetaPathFinder):
    """Finds ``mujoco.mjx.warp`` as usual and wraps its loader in :class:`_QuietLoader`."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if name != WARP_MODULE or show_warp_import_messages():
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


def install() -> None:
    """Holds back MuJoCo's Warp import messages from now on (idempotent, no import done).

    Acts when ``mujoco.mjx.warp`` is first imported, so it must run before anything imports
    Brax or ``mujoco.mjx``: ``envs/__init__.py`` calls it first.
    """
    if not any(isinstance(finder, _QuietWarpFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, _QuietWarpFinder())


@contextlib.contextmanager
def brax_loading() -> Iterator[None]:
    """Silences Brax's "not actively being maintained" warning of ``mjcf.load`` (only that one)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Brax System, piplines and environments are not actively")
        yield
