"""The package's import names: the envs/ folder is ``edocs_jax.envs``, with or without an install."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Drops the editable install's finder and path entries, so that imports come from sys.path only.
WITHOUT_INSTALL = """
import importlib.util, sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in getattr(f, "__module__", "").lower()
                    and "editable" not in getattr(f, "__name__", "").lower()]
sys.path[:] = [p for p in sys.path if "__editable__" not in p]
import edocs_jax
from edocs_jax.envs.point import PointMaze
assert edocs_jax.envs.make("point_maze").__class__ is PointMaze
print(edocs_jax.envs.__file__)
"""


def test_a_checkout_without_install_imports_envs_as_a_sub_package():
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_INSTALL],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert Path(done.stdout.strip().splitlines()[-1]) == ROOT / "envs" / "__init__.py"


def test_an_install_maps_the_envs_folder_into_the_package_and_claims_no_top_level_envs():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"] == {"edocs_jax.envs": "envs"}
    assert all(p == "edocs_jax" or p.startswith("edocs_jax.") for p in setuptools["packages"])
    assert "edocs_jax.envs" in setuptools["packages"]
    assert "assets/*.xml" in setuptools["package-data"]["edocs_jax.envs"]
