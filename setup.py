"""Package discovery, the one part of the build that pyproject.toml cannot declare.

The environments live in the repository's top-level ``envs/`` folder and install as the
sub-package ``edocs_jax.envs``, so that an install claims no generic top-level name (run
from a checkout without an install, ``edocs_jax/__init__.py`` mounts the folder under the
same name). setuptools' ``find`` cannot map a folder under another package, so the
packages are found here: every package under ``edocs_jax/`` and under ``envs/``, the
latter renamed, so that a new sub-package is never left out of the wheel.
"""

from setuptools import find_packages, setup

ENVS = "edocs_jax.envs"

setup(
    packages=[
        *find_packages(include=["edocs_jax", "edocs_jax.*"]),
        ENVS,
        *(f"{ENVS}.{name}" for name in find_packages("envs")),
    ],
    package_dir={ENVS: "envs"},
)
