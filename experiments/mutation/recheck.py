"""The survivors of a mutation sample, checked again against today's tests.

``results/mutation/survivors.json`` lists each mutant that survived the sample
(``summary.json``), with its verdict:

- ``"killed"``: a test was written for it; the entry gives the mutation as it reads in
  today's tree (``path``, the ``original`` text and its ``mutant``, which must occur once)
  and the ``tests`` that must now fail on it;
- ``"equivalent"``: no test can tell it from the original, for the ``why`` given.

This script applies every ``killed`` entry's mutation to a copy of the committed tree, runs
its tests there, and writes each outcome into the file (``recheck``: ``killed`` or
``survived``), with the commit and the date:

    .venv/bin/python experiments/mutation/recheck.py
"""

from __future__ import annotations

import datetime
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SURVIVORS = ROOT / "results" / "mutation" / "survivors.json"


def copy_tree(into: Path) -> str:
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "x", "-C", str(into)], input=archive, check=True)
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, check=True, capture_output=True,
                          text=True).stdout.strip()


def run_tests(tests: list[str], tree: Path) -> int:
    """pytest's exit status for ``tests`` in ``tree``: 0 passed, 1 failed; anything else (a test
    id not found, an error collecting) stops the recheck, which could not tell."""
    run = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                         cwd=tree, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(tree), "JAX_PLATFORMS": "cpu"})
    if run.returncode not in (0, 1):
        raise SystemExit(f"pytest {' '.join(tests)} ended with status {run.returncode}:\n{run.stdout[-2000:]}")
    return run.returncode


def recheck(entry: dict, tree: Path) -> str:
    """``killed`` if the entry's tests, which pass on the tree as it is, fail on its mutation;
    ``survived`` if they pass."""
    if run_tests(entry["tests"], tree) != 0:
        raise SystemExit(f"{entry['tests']} fail without the mutation")
    path = tree / entry["path"]
    original = path.read_text()
    if original.count(entry["original"]) != 1:
        raise SystemExit(f"{entry['path']}: {entry['original']!r} does not occur exactly once")
    path.write_text(original.replace(entry["original"], entry["mutant"]))
    try:
        status = run_tests(entry["tests"], tree)
    finally:
        path.write_text(original)
    return "survived" if status == 0 else "killed"


def main() -> None:
    data = json.loads(SURVIVORS.read_text())
    with tempfile.TemporaryDirectory(prefix="edocs-recheck-") as folder:
        tree = Path(folder)
        commit = copy_tree(tree)
        for entry in data["survivors"]:
            if entry["verdict"] == "killed":
                entry["recheck"] = recheck(entry, tree)
                print(f"{entry['recheck']:8} {entry['module']}:{entry['line']} {entry['operator']}", flush=True)
    data["recheck"] = {"commit": commit, "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
    SURVIVORS.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main()
