"""Helpers shared by test files of several folders: the repository's root, bit-for-bit run
equality, and experiments/sweep.py loaded as a module."""

from __future__ import annotations

import functools
import importlib.util
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def leaves(tree):
    """Host arrays of every leaf, typed keys as their key data."""
    out = []
    for leaf in jax.tree.leaves(tree):
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        out.append(np.asarray(leaf))
    return out


def assert_same_run(a, b):
    """Bit-for-bit equality of archives, metrics and final states."""
    for x, y in zip(leaves(a.archive), leaves(b.archive), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.metrics.keys() == b.metrics.keys()
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name], err_msg=name)
    for x, y in zip(leaves(a.state), leaves(b.state), strict=True):
        np.testing.assert_array_equal(x, y)


def assert_stopped_and_resumed_is_the_run_through(config, folder: Path, stop_at: int) -> None:
    """A run of ``config`` stopped after ``stop_at`` iterations and resumed from its checkpoint
    equals the run made through, bit for bit (:func:`assert_same_run`)."""
    import edocs_jax as e

    through = e.train(config.replace(checkpoint_dir=str(folder / "through")))
    stop = lambda done, state: done >= stop_at  # noqa: E731
    stopped = e.train(config.replace(checkpoint_dir=str(folder / "stopped")), on_chunk=stop)
    assert not stopped.finished and stopped.metrics["iteration"][-1] == stop_at
    resumed = e.train(config.replace(checkpoint_dir=str(folder / "stopped")), resume=True)
    assert resumed.resumed_from == stop_at
    assert_same_run(through, resumed)


@functools.cache
def load_sweep():
    """experiments/sweep.py as the module ``sweep``, loaded once: the same module object for every
    test that asks for it."""
    spec = importlib.util.spec_from_file_location("sweep", ROOT / "experiments" / "sweep.py")
    sweep = importlib.util.module_from_spec(spec)
    sys.modules["sweep"] = sweep  # dataclasses look their module up there
    spec.loader.exec_module(sweep)
    return sweep
