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


def recheck(entry: dict, tree: Path) -> str:
    """``killed`` if the entry's tests fail on its mutation, ``survived`` if they pass."""
    path = tree / entry["path"]
    original = path.read_text()
    if original.count(entry["original"]) != 1:
        raise SystemExit(f"{entry['path']}: {entry['original']!r} does not occur exactly once")
    path.write_text(original.replace(entry["original"], entry["mutant"]))
    try:
        run = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *entry["tests"]],
                             cwd=tree, capture_output=True, text=True,
                             env={**os.environ, "PYTHONPATH": str(tree), "JAX_PLATFORMS": "cpu"})
    finally:
        path.write_text(original)
    return "survived" if run.returncode == 0 else "killed"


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
