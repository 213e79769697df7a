"""The survivors of a mutation sample, checked again against today's tests.

``results/mutation/survivors.json`` lists each mutant that survived the sample
(``summary.json``), with its verdict:

- ``"killed"``: a test was written for it; the entry gives the mutation as it reads in
  today's tree (``path``, the ``original`` text and its ``mutant``, which must occur once)
  and the ``tests`` that must now fail on it;
- ``"equivalent"``: no test can tell it from the original, for the ``why`` given.

This script applies every ``killed`` entry's mutation to a copy of the committed tree, runs
its tests there, and writes each outcome into the file (``recheck``: ``killed`` or
``survived``), with the commit and the date; then ``summary.json``'s ``verdicts``: the
non-equivalent mutants (those run, less the survivors found equivalent), the share of them
killed at the sample's commit, and the share after the recheck, against the target:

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
SUMMARY = ROOT / "results" / "mutation" / "summary.json"
TARGET = 0.90  # of the non-equivalent mutants, killed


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
    summary = json.loads(SUMMARY.read_text())
    summary["verdicts"] = verdicts(summary, data)
    SUMMARY.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary["verdicts"], indent=1))


def verdicts(summary: dict, survivors: dict) -> dict:
    """The target's arithmetic: of the mutants run, those found equivalent are set aside."""
    entries = survivors["survivors"]
    if len(entries) != summary["survived"]:
        raise SystemExit(f"survivors.json has {len(entries)} survivors, summary.json {summary['survived']}")
    equivalent = sum(e["verdict"] == "equivalent" for e in entries)
    rechecked = sum(e.get("recheck") == "killed" for e in entries)
    non_equivalent = summary["killed"] + summary["timeout"] + summary["survived"] - equivalent
    return {
        "survivors_equivalent": equivalent,
        "non_equivalent": non_equivalent,
        "killed_at_the_sample": summary["killed"] + summary["timeout"],
        "share_at_the_sample": round((summary["killed"] + summary["timeout"]) / non_equivalent, 3),
        "killed_after_recheck": summary["killed"] + summary["timeout"] + rechecked,
        "share_after_recheck": round((summary["killed"] + summary["timeout"] + rechecked) / non_equivalent, 3),
        "recheck_commit": survivors["recheck"]["commit"],
        "target": TARGET,
    }


if __name__ == "__main__":
    main()
