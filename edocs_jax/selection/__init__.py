"""Every algorithm of the paper (Table 1) as an :class:`Algorithm` over the one loop.

See :mod:`edocs_jax.selection.base` for what an algorithm is. Names are lower case.
"""

from __future__ import annotations

from collections.abc import Iterable

from edocs_jax.config import ALGORITHM_ABLATIONS
from edocs_jax.selection import cvt_es, dos, dvd_es, edocs, me_es, nsr_es, qd_rl, vanilla_es
from edocs_jax.selection.base import Algorithm, num_iterations

IMPLEMENTATIONS: tuple[Algorithm, ...] = (
    edocs.ALGORITHM,
    vanilla_es.ALGORITHM,
    nsr_es.ALGORITHM,
    cvt_es.ALGORITHM,
    me_es.ALGORITHM,
    dvd_es.ALGORITHM,
    qd_rl.ALGORITHM,
    dos.PAIR,
    dos.DET,
)


def registry(names: Iterable[str], implementations: Iterable[Algorithm]) -> dict[str, Algorithm]:
    """``names`` (in their order) to the implementation of each; every name must have one
    implementation, and every implementation a name, or the error says which do not."""
    by_name: dict[str, Algorithm] = {}
    for algorithm in implementations:
        if algorithm.name in by_name:
            raise ValueError(f"two implementations of the algorithm {algorithm.name!r}")
        by_name[algorithm.name] = algorithm
    names = tuple(names)
    unimplemented = [n for n in names if n not in by_name]
    unlisted = [n for n in by_name if n not in names]
    if unimplemented or unlisted:
        raise ValueError(
            "edocs_jax.config.ALGORITHM_ABLATIONS and edocs_jax.selection.IMPLEMENTATIONS disagree: "
            f"listed without an implementation: {unimplemented or 'none'}; implemented but not listed: "
            f"{unlisted or 'none'}"
        )
    return {name: by_name[name] for name in names}


ALGORITHMS: dict[str, Algorithm] = registry(ALGORITHM_ABLATIONS, IMPLEMENTATIONS)
"""Every algorithm by name, in the order of ``edocs_jax.config.ALGORITHM_ABLATIONS``, the one
list of the valid names (``Config`` checks ``algo`` against it without importing the
algorithms, which read a Config)."""


def get(name: str) -> Algorithm:
    """The algorithm registered as ``name``; ``ValueError`` listing the known ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {', '.join(sorted(ALGORITHMS))}")
    return ALGORITHMS[name]


__all__ = ["ALGORITHMS", "IMPLEMENTATIONS", "Algorithm", "get", "num_iterations", "registry"]
