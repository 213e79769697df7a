"""Shared test set-up: CPU only, float32 as in production, compiled programs shared.

The tests are a package whose folders follow the code's: ``selection/test_<algo>.py`` for each
algorithm (``selection/test_contract.py`` for what every algorithm keeps), ``containers/``,
``bandits/``, ``run/`` (train, driver, checkpoints, command line, devices), ``envs/``,
``interop/`` (evosax, QDax, MuJoCo Playground) and ``experiments/``; package-wide tests sit at
the top. Test files import no other test file: what several share is in helper modules
(``tests/tiny.py``, ``tests/helpers.py``, ``tests/published.py`` and those of ``selection/``).
This file, at the top, sets up every folder's session.

Most of the suite's time is XLA compiling small programs, so:

- XLA's CPU backend optimises less (``--xla_backend_optimization_level=1``): it compiles the
  point-maze trainer in about half the time and runs its loops as fast (level 0 would
  compile faster still but run loops 3-4x slower); every comparison in the tests is between
  runs under the same flags;
- XLA's CPU fusion emitters are off (``--xla_cpu_use_fusion_emitters=false``): the loop
  compiles faster and runs about as fast, and most tests compile more than they run;
- JAX's persistent compilation cache is on for the session, in ``.pytest_cache/jax`` (git
  ignores it): a program compiled by one test (or one xdist worker) is loaded by the next
  test that builds the same one, and a second session starts warm. Set
  ``EDOCS_TEST_COMPILATION_CACHE`` to another folder, or to "" for none.

Subprocesses started by tests inherit both through the environment. The deceptive-maze
tests run under the user's own flags instead (``EDOCS_USER_XLA_FLAGS``, in a subprocess):
their claim is a count of seeds that escape, and the last float bits that these flags
change send single seeds elsewhere.
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The user's own flags, for the tests that check what a user's run does (the deceptive maze).
os.environ.setdefault("EDOCS_USER_XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
os.environ["XLA_FLAGS"] = " ".join(
    [os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=1", "--xla_cpu_use_fusion_emitters=false"]
).strip()
_default_cache = Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax"
_cache = os.environ.get("EDOCS_TEST_COMPILATION_CACHE", str(_default_cache))
if _cache:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _cache)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

from edocs_jax import envs  # noqa: E402, F401 - first, so that MuJoCo's Warp import lines stay quiet in tests too

ROOT = Path(__file__).resolve().parents[1]
WRITABLE = {".pytest_cache", ".hypothesis", "__pycache__"}  # caches git ignores


def _root_files() -> dict[str, int]:
    """The root's entries; a file's modification time (a folder's changes with its caches)."""
    return {p.name: p.stat().st_mtime_ns if p.is_file() else 0 for p in ROOT.iterdir() if p.name not in WRITABLE}


@pytest.fixture(scope="session", autouse=True)
def nothing_is_written_into_the_repository():
    """Tests write only into temporary folders: no file of the repository's root is made or
    changed by a test session (MuJoCo, for one, appends its warnings to MUJOCO_LOG.TXT in the
    working folder unless edocs_jax.envs.quiet routes them)."""
    before = _root_files()
    yield
    after = _root_files()
    written = sorted(name for name, mtime in after.items() if before.get(name) != mtime)
    assert not written, f"the tests wrote {written} into {ROOT}"
