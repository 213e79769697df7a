"""Mutation testing of the trainer's core with cosmic-ray: every mutant (or a random sample of
them, ``--sample N --seed S``) against the tests that cover its module, in a copy of the
repository; writes ``results/mutation/summary.json``.

    .venv/bin/python experiments/mutation/run.py --sample 150 --seed 27
    .venv/bin/python experiments/mutation/run.py            # every mutant (hours on a CPU)

The modules and their tests are listed in ``experiments/mutation/cosmic-ray.toml``. The copy
is the committed tree (``git archive HEAD``), so uncommitted edits are not mutated, and the
checkout is never written to; JAX's compilation cache of the tests (``.pytest_cache/jax``)
is copied along, so programs a mutant leaves unchanged load instead of compiling.
"""

from __future__ import annotations

import argparse
import ast
import datetime
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from importlib.metadata import version
from pathlib import Path

from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

ROOT = Path(__file__).resolve().parents[2]
CONFIG = Path(__file__).with_name("cosmic-ray.toml")
COSMIC_RAY = str(Path(sys.executable).with_name("cosmic-ray"))  # beside the venv's python


ANNOTATION = "equivalent: inside an annotation, which `from __future__ import annotations` leaves unevaluated"


def annotation_spans(path: Path) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """(start, end) (line, column) of every annotation in a module that postpones their
    evaluation (PEP 563); none for a module that does not."""
    tree = ast.parse(path.read_text())
    postponed = any(isinstance(node, ast.ImportFrom) and node.module == "__future__"
                    and any(alias.name == "annotations" for alias in node.names) for node in tree.body)
    if not postponed:
        return []
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns is not None:
            found.append(node.returns)
        elif isinstance(node, ast.arg) and node.annotation is not None:
            found.append(node.annotation)
        elif isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
    return [((a.lineno, a.col_offset), (a.end_lineno, a.end_col_offset)) for a in found]


def in_annotation(mutation, root: Path, cache: dict) -> bool:
    path = root / mutation.module_path
    if path not in cache:
        cache[path] = annotation_spans(path)
    start = tuple(mutation.start_pos)
    return any(low <= start < high for low, high in cache[path])


def session_config(base: dict, module: str, tests: list[str], python: str) -> str:
    """One module's cosmic-ray config, as TOML text."""
    lines = ["[cosmic-ray]", f'module-path = "{module}"', f"timeout = {float(base['timeout'])}",
             "excluded-modules = []",
             f'test-command = "{python} -m pytest -x -q -p no:cacheprovider {" ".join(tests)}"',
             "", "[cosmic-ray.distributor]", f'name = "{base["distributor"]["name"]}"']
    return "\n".join(lines) + "\n"


def copy_repository(into: Path) -> None:
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "x", "-C", str(into)], input=archive, check=True)
    cache = ROOT / ".pytest_cache" / "jax"
    if cache.is_dir():
        shutil.copytree(cache, into / ".pytest_cache" / "jax")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=None, help="mutants drawn at random (default: all)")
    parser.add_argument("--seed", type=int, default=27, help="seed of the sample")
    parser.add_argument("--output", type=Path, default=ROOT / "results" / "mutation" / "summary.json")
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the copy and sessions in")
    parser.add_argument("--summarize", action="store_true",
                        help="only write the summary of the sessions in --keep (a run stopped part way)")
    args = parser.parse_args(argv)
    config = tomllib.loads(CONFIG.read_text())
    base, modules = config["cosmic-ray"], config["modules"]
    work = args.keep or Path(tempfile.mkdtemp(prefix="edocs-mutation-"))
    work.mkdir(parents=True, exist_ok=True)
    copy = work / "repo"
    if not copy.exists():
        copy.mkdir()
        copy_repository(copy)
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, check=True, capture_output=True, text=True)
        (work / "commit").write_text(commit.stdout)
    sessions = {}
    for module, tests in modules.items():
        name = module.replace("/", "_").removesuffix(".py")
        cfg, db = work / f"{name}.toml", work / f"{name}.sqlite"
        cfg.write_text(session_config(base, module, tests, sys.executable))
        if not db.exists():
            subprocess.run([COSMIC_RAY, "init", str(cfg), str(db)], cwd=copy, check=True)
        sessions[module] = (cfg, db)
    started = work / "started"  # when the first session began, for --summarize's seconds
    if not started.exists():
        started.write_text(f"{time.time()}\n")
    jobs = []
    for module, (_, db) in sessions.items():
        with use_db(str(db), WorkDB.Mode.open) as work_db:
            # In the order of the mutants' places, not of cosmic-ray's random job ids: the same
            # tree and seed give the same sample.
            items = sorted(work_db.work_items, key=lambda item: (
                tuple(item.mutations[0].start_pos), item.mutations[0].operator_name, item.mutations[0].occurrence))
            jobs += [(module, item.job_id) for item in items]
    chosen = set(random.Random(args.seed).sample(jobs, args.sample)) if args.sample else set(jobs)
    spans: dict = {}
    for module, (_, db) in sessions.items():
        with use_db(str(db), WorkDB.Mode.open) as work_db:
            done = {job for job, _ in work_db.results}
            for item in work_db.work_items:
                if item.job_id in done:
                    continue
                if (module, item.job_id) not in chosen:
                    work_db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
                elif in_annotation(item.mutations[0], copy, spans):  # equivalent: not run
                    work_db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output=ANNOTATION))
    seconds = {}
    for module, (cfg, db) in sessions.items():
        if args.summarize:
            break
        start = time.time()
        subprocess.run([COSMIC_RAY, "exec", str(cfg), str(db)], cwd=copy, check=True,
                       env={**os.environ, "PYTHONPATH": str(copy), "JAX_PLATFORMS": "cpu"})
        seconds[module] = time.time() - start
    write_summary(args, work, sessions, chosen, len(jobs), seconds, copy)


def session_seconds(work: Path, sessions) -> dict[str, float]:
    """For a summary of sessions run earlier (cosmic-ray keeps no timings): all of them as one,
    from the first session's start (``started``, written once) to the last result's."""
    start = float((work / "started").read_text())
    end = max(db.stat().st_mtime for _, db in sessions.values())
    return {"all modules": end - start}


def write_summary(args, work: Path, sessions, chosen, total, seconds, copy: Path) -> None:
    counts = dict(killed=0, survived=0, timeout=0, equivalent=0, incompetent=0)
    survivors, equivalent, per_module, spans = [], [], {}, {}
    for module, (_, db) in sessions.items():
        with use_db(str(db), WorkDB.Mode.open) as work_db:
            items = {item.job_id: item for item in work_db.work_items}
            ran = 0
            for job, result in work_db.results:
                if (module, job) not in chosen:
                    continue
                mutation = items[job].mutations[0]
                where = dict(job=job, module=str(mutation.module_path), line=mutation.start_pos[0],
                             operator=mutation.operator_name, occurrence=mutation.occurrence)
                if in_annotation(mutation, copy, spans):
                    counts["equivalent"] += 1
                    equivalent.append({**where, "why": ANNOTATION, "diff": result.diff})
                    continue
                if result.worker_outcome == WorkerOutcome.SKIPPED:
                    continue
                ran += 1
                if result.test_outcome == TestOutcome.SURVIVED:
                    counts["survived"] += 1
                    survivors.append({**where, "diff": result.diff})
                elif result.test_outcome == TestOutcome.KILLED:
                    counts["timeout" if result.output == "timeout" else "killed"] += 1
                else:
                    counts["incompetent"] += 1
        per_module[module] = dict(mutants=ran, seconds=round(seconds[module]) if module in seconds else None)
    mutants = sum(counts.values())
    run_count = mutants - counts["equivalent"]
    if not seconds:  # --summarize: the time the sessions recorded, from each mutant's start and end
        seconds = session_seconds(work, sessions)
    summary = dict(
        tool="cosmic-ray", version=version("cosmic-ray"),
        date=datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        commit=(work / "commit").read_text().strip(), modules=list(sessions), all_mutants=total,
        sample=dict(n=len(chosen), seed=args.seed, run=run_count) if args.sample else None,
        mutants=mutants, **counts, equivalent_mutants=equivalent,
        seconds=round(sum(seconds.values())), seconds_per_mutant=round(sum(seconds.values()) / max(run_count, 1), 1),
        per_module=per_module, survivors=survivors,
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "survivors"}, indent=1))


if __name__ == "__main__":
    main()
