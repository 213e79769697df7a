"""Every algorithm of the paper (Table 1) as an :class:`Algorithm` over the one loop, and the
registry that names them.

See :mod:`edocs_jax.selection.base` for what an algorithm is. Each module of this package
that implements algorithms declares them as ``ALGORITHMS``, a tuple; importing the package
finds those modules and registers their algorithms, so a new algorithm is its module (and
its tests) and nothing else. An algorithm defined elsewhere (a user's own) joins with
:func:`register`. ``Config`` checks ``algo`` and the ablations against the registry, the
command line offers its names, and results name each algorithm by its ``display_name``.
"""

from __future__ import annotations

import importlib
import pkgutil
import re

from edocs_jax.config import ABLATIONS
from edocs_jax.registry import ALGORITHMS, display_name
from edocs_jax.selection.base import Algorithm, num_iterations

_NAME = re.compile(r"[a-z][a-z0-9_]*")
_SHARED_MODULES = ("base", "common")  # the package's modules that implement no algorithm


def register(algorithm: Algorithm) -> Algorithm:
    """Adds ``algorithm`` to :data:`ALGORITHMS` under its ``name``, so that
    ``Config(algo=name)``, ``train``, the command line and the sweep run it; returns it.

    The name must be new (lower case: letters, digits, ``_``) and the ablations among
    ``edocs_jax.config.ABLATIONS``, or a ValueError says what is wrong.
    """
    if not isinstance(algorithm, Algorithm):
        raise ValueError(f"register: {algorithm!r} is not an edocs_jax.selection.Algorithm")
    name = algorithm.name
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"register: algorithm name {name!r} is invalid; use lower case letters, digits and _")
    if name in ALGORITHMS:
        raise ValueError(f"register: an algorithm named {name!r} is registered already")
    unknown = [field for field in algorithm.ablations if field not in ABLATIONS]
    if unknown:
        raise ValueError(
            f"register: {name!r} names ablations {unknown}, which are not Config ablations; "
            f"known: {', '.join(ABLATIONS)}"
        )
    ALGORITHMS[name] = algorithm
    return algorithm


def get(name: str) -> Algorithm:
    """The algorithm registered as ``name``; ``ValueError`` listing the known ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(sorted(ALGORITHMS))}")
    return ALGORITHMS[name]


def _register_own() -> None:
    for module in pkgutil.iter_modules(__path__):
        if module.name not in _SHARED_MODULES:
            for algorithm in getattr(importlib.import_module(f"{__name__}.{module.name}"), "ALGORITHMS", ()):
                register(algorithm)


_register_own()

__all__ = ["ABLATIONS", "ALGORITHMS", "Algorithm", "display_name", "get", "num_iterations", "register"]
