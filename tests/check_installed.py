"""Checks an installed edocs-jax the way a user meets it after ``pip install edocs-jax``.

Run by CI with the interpreter of a fresh virtual environment into which the built wheel
(not the checkout) was installed, from a folder outside the checkout::

    python tests/check_installed.py [--extras warp ...]

It imports the package (and fails if the import comes from a checkout), runs the console
script's ``--help``, builds every env of the registry with its assets and checks its
contract, and trains one tiny run through ``python -m edocs_jax``. ``--extras`` checks
that each named optional extra works too. Exits non-zero, saying what failed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

# The tiny budget of the tests (tests/run/test_cli.py's TINY_FLAGS).
TINY_FLAGS = ["--num-generations", "60", "--generations-per-iteration", "5", "--num-pairs", "8",
              "--archive-size", "8", "--novelty-k", "3", "--num-selected", "3", "--episode-length", "20",
              "--hidden-sizes", "8", "--log-every", "2", "--quiet", "--compare", "none"]


def check_import_is_installed() -> None:
    """``edocs_jax`` and ``edocs_jax.envs`` come from this interpreter's site-packages."""
    import edocs_jax
    from edocs_jax import envs

    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    for module in (edocs_jax, envs):
        where = Path(module.__file__).resolve()
        assert site in where.parents, f"{module.__name__} imports from {where}, not from the install in {site}"
    print(f"import edocs_jax: {Path(edocs_jax.__file__).parent}")


def check_console_script() -> None:
    script = Path(sys.executable).parent / "edocs-train"
    done = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"edocs-train --help exited {done.returncode}: {done.stderr[-2000:]}"
    assert done.stdout.startswith("usage: edocs-train"), done.stdout[:300]
    print("edocs-train --help: ok")


def check_every_env() -> None:
    """Each registered env builds (its XML assets found in the install) and keeps the contract."""
    from edocs_jax import envs

    for name in envs.names():
        sizes = envs.check_contract(envs.make(name))
        print(f"env {name}: observation, action, descriptor sizes {sizes}")


def start_a_tiny_run(results: str) -> tuple[list[str], subprocess.Popen]:
    """``python -m edocs_jax`` on a tiny budget, started in the background (it compiles for
    half a minute, while the other checks run)."""
    command = [sys.executable, "-m", "edocs_jax", "--results-dir", results, "--name", "tiny", *TINY_FLAGS]
    return command, subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def check_the_tiny_run(results: str, command: list[str], process: subprocess.Popen) -> None:
    out, err = process.communicate(timeout=600)
    assert process.returncode == 0, f"{' '.join(command)} exited {process.returncode}: {err[-3000:]}"
    written = sorted(p.name for p in (Path(results) / "tiny").iterdir())
    for name in ("archive.json", "metrics.json", "metrics.jsonl", "checkpoints"):
        assert name in written, f"the tiny run wrote {written}, without {name}"
    assert "results in" in out, out[-2000:]
    print("python -m edocs_jax (a tiny run): ok")


def check_warp_extra() -> None:
    """warp-lang imports and MJX-Warp builds a physics task (on the CPU: ``allow_cpu``)."""
    from edocs_jax import envs

    env = envs.make("halfcheetah_fwdbwd", backend="mjx_warp", allow_cpu=True, max_worlds=4)
    print(f"extra warp: halfcheetah_fwdbwd on MJX-Warp, sizes {envs.check_contract(env)}")


EXTRAS = {"warp": check_warp_extra}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extras", nargs="*", default=[], choices=sorted(EXTRAS))
    args = parser.parse_args()
    checkout = Path(__file__).resolve().parents[1]
    assert checkout not in (Path.cwd().resolve(), *Path.cwd().resolve().parents), (
        f"run this from a folder outside the checkout {checkout}, not from {Path.cwd()}"
    )
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    check_import_is_installed()
    with tempfile.TemporaryDirectory() as results:
        command, run = start_a_tiny_run(results)
        check_console_script()
        check_every_env()
        check_the_tiny_run(results, command, run)
    for extra in args.extras:
        EXTRAS[extra]()
    print("the installed package works")


if __name__ == "__main__":
    main()
