"""The paper's experiments at the paper's budget, run piecewise on a GPU: plan, status, run, report.

    python experiments/paper.py status                       # runs done, partial (where they stand), missing
    python experiments/paper.py run --budget-s 540           # run the plan in order for 540 s, then stop
    python experiments/paper.py run --only antwall --budget-s 540
    python experiments/paper.py run --only antwall/qd_rl antwall/dvd_es --concurrent 2   # two programs at once
    python experiments/paper_report.py                       # tables and figures from the finished runs
    python experiments/paper.py pack                         # partial runs' checkpoints -> partial.tgz (commit it)

The plan (``PLAN``), in the order it runs, with the six seeds of §4 (2016-2021) vmapped
in one program per run (:func:`edocs_jax.multi.train_seeds`):

1. AntWall (Figure 2): every algorithm of Table 1 at ``Config.paper("antwall")``;
2. Figure 4: the archive's behaviours of the EDO-CS AntWall run, recorded at every chunk;
3. Table 5 on AntWall: EDO-CS with λ fixed at 0 and at 0.5 instead of the bandit, the two
   runs × six seeds in one program (``Entry.together``, :func:`edocs_jax.multi.train_variants`);
   so, on every task, are Vanilla ES and NSR-ES (:data:`ONE_PARENT`);
4. Table 2: HalfCheetahFwdBwd and AntFwdBwd, EDO-CS, QD-RL and Vanilla ES first;
5. Figure 3: Hopper, Walker2d, Ant, Humanoid, every algorithm but ME-ES (§4.3).

Every run spends the paper's budget (T = 3000 ES generations in all, ``Config.num_generations``)
unless its entry states a fraction of it. GPU time comes in calls of at most ten minutes, so
``run`` works against a wall-clock budget: it checkpoints every run after every chunk of
iterations under ``results/paper/checkpoints/`` (orbax; not committed, carried from one GPU
call to the next), stops a run at the last chunk end that fits (saving a checkpoint there), and
the next ``run`` resumes it with the same result as an uninterrupted run. A finished run writes
``results/paper/<env>/<run>.json`` (committed, small): the config, the budget spent, card and
versions, GPU seconds over all its calls, per-seed per-iteration metrics, the final archives'
rewards, behaviours and task scores, the best policy of each seed (parameters and observation
statistics, float32 in base64), and for EDO-CS the archive's behaviours at every chunk end.
A partial run's ``progress.json`` (GPU seconds and calls so far) sits beside its checkpoint;
``pack`` puts the partial runs into ``results/paper/partial.tgz``, committed so that a later
session, on a fresh checkout, resumes them (every command unpacks it when no checkpoints are
present).
"""

from __future__ import annotations

import argparse
import base64
import concurrent.futures as concurrent_lib
import dataclasses
import os
import shutil
import sys
import tarfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from edocs_jax.__main__ import strip_markup  # noqa: E402
from edocs_jax.checkpoint import CheckpointError  # noqa: E402
from edocs_jax.config import Config  # noqa: E402
from edocs_jax.presets import tasks  # noqa: E402
from edocs_jax.selection import ALGORITHMS, num_iterations  # noqa: E402
from experiments.common import (  # noqa: E402
    PAPER_SEEDS,
    comparable,
    package_versions,
    parse_overrides,
    read_json,
    scalar_metrics,
    write_json,
)

ROOT = Path(__file__).resolve().parents[1] / "results" / "paper"
PARTIAL = "partial.tgz"  # the partial runs' checkpoints, committed between sessions
FIGURE_2 = ("edocs", "qd_rl", "vanilla_es", "nsr_es", "dvd_es", "cvt_es", "me_es")  # EDO-CS, QD-RL, Vanilla ES first
CHUNKS_PER_RUN = 30  # checkpoints per run: a stop loses no work, a chunk is short enough to fit a call's end
START_MARGIN_S = 150.0  # a run is not started with less left: compiling alone takes about a minute
SAVE_MARGIN_S = 15.0  # time kept free after the last chunk, for its checkpoint and the hand-back


@dataclasses.dataclass(frozen=True)
class Entry:
    """One run of the plan: an algorithm on a task, its seeds vmapped together."""

    env: str
    algo: str
    variant: tuple[tuple[str, Any], ...] = ()  # Config fields beyond the paper's (Table 5's fixed λ)
    figure: str = ""
    fraction: float = 1.0  # of the paper's budget; stated in every table that uses the run
    # Entries of one env with the same name here run as one program (multi.train_variants:
    # they may differ only in data, Table 5's fixed λ), with one checkpoint; "" runs alone.
    together: str = ""

    @property
    def label(self) -> str:
        return self.algo + "".join(f"_{k}{v}" for k, v in self.variant)

    @property
    def key(self) -> str:
        return f"{self.env}/{self.label}"


ONE_PARENT = ("vanilla_es", "nsr_es")
"""The one-parent runs, one program per task: NSR-ES's hosts Vanilla ES's runs as data
(``Algorithm.hosts``). They are latency-bound (200 rollouts a generation per seed), so
twelve runs at once take little longer than six, and never longer than the two one after
the other wherever throughput does not fall with the batch (``BENCHMARKS.md``)."""


def figure_entry(env: str, algo: str, figure: str) -> Entry:
    return Entry(env, algo, figure=figure, together="one_parent" if algo in ONE_PARENT else "")


PLAN: tuple[Entry, ...] = (
    *(figure_entry("antwall", algo, "Figure 2") for algo in FIGURE_2),
    Entry("antwall", "edocs", (("fixed_lambda", 0.0),), figure="Table 5", together="table5_fixed_lambda"),
    Entry("antwall", "edocs", (("fixed_lambda", 0.5),), figure="Table 5", together="table5_fixed_lambda"),
    *(figure_entry(env, algo, "Table 2") for env in ("halfcheetah_fwdbwd", "ant_fwdbwd") for algo in FIGURE_2),
    *(
        figure_entry(env, algo, "Figure 3")
        for env in ("hopper", "walker2d", "ant", "humanoid")
        for algo in FIGURE_2
        if algo != "me_es"  # §4.3: ME-ES needs a grid of the behaviour space, which actions do not give
    ),
)


def config_of(entry: Entry, root: Path = ROOT, overrides: dict[str, Any] | None = None) -> Config:
    """The entry's config: the paper's (Tables 3-4) at its budget fraction, checkpointing every
    chunk; ``overrides`` (tests, smoke runs) replace fields, and a task without a preset gets
    ``Config``'s defaults."""
    fields = {"algo": entry.algo, "quiet": True, **dict(entry.variant), **(overrides or {})}
    config = Config.paper(entry.env, **fields) if entry.env in tasks() else Config(env=entry.env, **fields)
    algorithm = ALGORITHMS[entry.algo]
    if entry.fraction != 1.0:
        step = config.generations_per_iteration * config.num_selected
        config = config.replace(num_generations=max(step, round(config.num_generations * entry.fraction / step) * step))
    iterations = num_iterations(algorithm, config)
    chunk = max(1, iterations // CHUNKS_PER_RUN)
    return config.replace(
        log_every=chunk,
        checkpoint_dir=str(checkpoint_dir(entry, root)),
        checkpoint_every=chunk,
        checkpoint_keep=1,
    )


def paper_generations(env: str) -> int:
    """The paper's ES generations per run for ``env`` (§4: 3000), or Config's default off the paper's tasks."""
    return (Config.paper(env) if env in tasks() else Config(env=env)).total_generations


def result_path(entry: Entry, root: Path = ROOT) -> Path:
    return root / entry.env / f"{entry.label}.json"


def checkpoint_dir(entry: Entry, root: Path = ROOT) -> Path:
    """The entry's checkpoints: its own, or its group's (``Entry.together``)."""
    return root / "checkpoints" / entry.env / (entry.together or entry.label)


def group_of(entry: Entry, plan: tuple[Entry, ...] = PLAN) -> list[Entry]:
    """The entries that run in one program with ``entry`` (itself first when alone)."""
    if not entry.together:
        return [entry]
    return [e for e in plan if e.env == entry.env and e.together == entry.together]


def progress_path(entry: Entry, root: Path = ROOT) -> Path:
    """What a partial run has spent, kept beside its checkpoint (they live and go together)."""
    return checkpoint_dir(entry, root) / "progress.json"


def state_of(entry: Entry, root: Path = ROOT) -> tuple[str, dict[str, Any]]:
    """("done" | "partial" | "missing", what is known of the run)."""
    result = read_json(result_path(entry, root))
    if result is not None:
        return "done", {"iterations": result["budget"]["iterations"], "gpu_s": result["gpu_s"]}
    progress = read_json(progress_path(entry, root))
    if progress is not None:
        return "partial", progress
    return "missing", {}


def unpack(root: Path = ROOT) -> None:
    """Restores the committed partial runs (``partial.tgz``) when no checkpoints are here yet."""
    archive = root / PARTIAL
    if archive.exists() and not (root / "checkpoints").exists():
        with tarfile.open(archive) as tar:
            tar.extractall(root, filter="data")


def pack(root: Path = ROOT) -> Path | None:
    """Writes the partial runs' checkpoints to ``partial.tgz`` (committed, so that a later
    session resumes them); removes it when no run is partial."""
    archive = root / PARTIAL
    archive.unlink(missing_ok=True)
    partial = sorted(p.parent for p in (root / "checkpoints").glob("*/*/progress.json"))
    if not partial:
        return None
    with tarfile.open(archive, "w:gz") as tar:
        for folder in partial:
            tar.add(folder, arcname=str(folder.relative_to(root)))
    return archive


def status(root: Path = ROOT, only: tuple[str, ...] = (), plan: tuple[Entry, ...] = PLAN,
           overrides: dict[str, Any] | None = None) -> str:
    """A markdown table: every entry of the plan, done, partial or missing, with its iterations and GPU minutes."""
    lines = ["| run | for | state | iterations | GPU min | at the last checkpoint |", "|---|---|---|---|---|---|"]
    for entry in selected(only, plan):
        state, known = state_of(entry, root)
        done = known.get("iterations_done", known.get("iterations", 0))
        total = known.get("iterations", num_iterations(ALGORITHMS[entry.algo], config_of(entry, root, overrides)))
        gpu = f"{known['gpu_s'] / 60:.1f}" if "gpu_s" in known else ""
        done = done if state != "missing" else 0
        now = so_far(entry, root, plan) if state == "partial" else ""
        lines.append(f"| {entry.key} | {entry.figure} | {state} | {done} / {total} | {gpu} | {now} |")
    return "\n".join(lines)


def so_far(entry: Entry, root: Path = ROOT, plan: tuple[Entry, ...] = PLAN) -> str:
    """Where a partial run stands at its last checkpoint: the archive's best reward (mean ±
    std over seeds) and, for each of the task's yes/no tests (past the wall, at the goal), how
    many seeds' best-reward policy passes it and how many seeds' archives hold any policy that
    does. Progress, not a result: the run has not spent its budget."""
    from edocs_jax.checkpoint import Checkpointer

    try:
        history = Checkpointer(checkpoint_dir(entry, root)).read_history()
    except CheckpointError as error:
        return f"unreadable: {str(error).splitlines()[0][:80]}"
    group = group_of(entry, plan)
    if len(group) > 1:  # rows of a group are (runs of every member's seeds, ...): this member's
        runs = next(iter(history.values())).shape[1] // len(group)
        i = group.index(entry)
        history = {name: rows[:, i * runs:(i + 1) * runs] for name, rows in history.items()}
    best = history["best_reward"][-1]  # (seeds,)
    parts = [f"best reward {np.mean(best):.4g} ± {np.std(best):.2g}"]
    for score in ("past_wall", "reached_goal"):
        words = score.replace("_", " ")
        for name, whose in ((f"best_policy_{score}", "best policy"), (f"archive_any_{score}", "any policy")):
            if name in history:
                rows = history[name][-1]
                # NaN: a checkpoint older than the best-policy metrics, not yet resumed
                told = "?" if np.isnan(rows).any() else str(int(np.sum(rows > 0)))
                parts.append(f"{whose} {words} {told}/{best.size}")
    return "; ".join(parts)


def selected(only: tuple[str, ...], plan: tuple[Entry, ...] = PLAN) -> list[Entry]:
    """The plan's entries whose env, label, key or figure is in ``only`` (all when empty)."""
    return [e for e in plan if not only or {e.env, e.label, e.key, e.figure} & set(only)]


# -- run ---------------------------------------------------------------------------------


def run(
    budget_s: float,
    only: tuple[str, ...] = (),
    seeds: tuple[int, ...] = PAPER_SEEDS,
    root: Path = ROOT,
    plan: tuple[Entry, ...] = PLAN,
    overrides: dict[str, Any] | None = None,
    start_margin_s: float = START_MARGIN_S,
    concurrent: int = 1,
) -> None:
    """Runs the plan's unfinished entries in order until ``budget_s`` seconds have passed.

    ``concurrent``: how many entries (or groups) run at once, each from its own thread (its
    own program and checkpoints). A latency-bound program leaves the GPU idle while the host
    waits on MJX's solver loops, and a second one in flight fills that time; a run that fills
    the GPU (K·2n = 1 000 rollouts × 6 seeds) gains nothing from company.
    """
    if concurrent < 1:
        raise ValueError(f"concurrent = {concurrent} is invalid: the number of runs at once, >= 1")
    deadline = time.monotonic() + budget_s
    queue = [e for e in selected(only, plan) if state_of(e, root)[0] != "done"]
    lock = threading.Lock()

    def next_entries() -> list[Entry] | None:
        with lock:
            if not queue:
                return None
            left = deadline - time.monotonic()
            if left < start_margin_s:
                print(f"{left:.0f} s left: not starting {', '.join(e.key for e in queue)}", flush=True)
                queue.clear()
                return None
            group = group_of(queue[0], plan)  # the whole group, which runs (and finishes) as one
            queue[:] = [e for e in queue if e not in group]
            return group

    def worker() -> None:
        # An entry that stops before its end stopped for the deadline: so does its worker.
        while (entries := next_entries()) is not None and run_entries(entries, deadline, seeds, root, overrides):
            pass

    if concurrent == 1:
        worker()
        return
    with concurrent_lib.ThreadPoolExecutor(concurrent, thread_name_prefix="paper-run") as pool:
        for future in [pool.submit(worker) for _ in range(concurrent)]:
            future.result()


def run_entry(
    entry: Entry, deadline: float, seeds: tuple[int, ...], root: Path, overrides: dict[str, Any] | None = None
) -> bool:
    """Runs (or resumes) one entry alone until it finishes or the deadline nears; True if it finished."""
    return run_entries([entry], deadline, seeds, root, overrides)


def run_entries(
    entries: list[Entry], deadline: float, seeds: tuple[int, ...], root: Path, overrides: dict[str, Any] | None = None
) -> bool:
    """Runs (or resumes) one entry, or one group of entries as one program (``Entry.together``:
    ``train_variants``, one checkpoint), until it finishes or the deadline nears; True if it did."""
    from edocs_jax.multi import train_seeds, train_variants

    first = entries[0]
    name = first.key if len(entries) == 1 else f"{first.env}/{first.together} ({', '.join(e.label for e in entries)})"
    configs = [config_of(entry, root, overrides) for entry in entries]
    ckpt = Path(configs[0].checkpoint_dir)
    snapshots_path = ckpt / "snapshots.json"
    # Figure 4's archives of an EDO-CS run of its own (a group's would mix its members).
    snapshots = read_json(snapshots_path, []) if first.algo == "edocs" and len(entries) == 1 else None
    started = time.monotonic()
    # The first chunk's time also holds building, compiling and the warm-up: an over-estimate,
    # so the stop it predicts comes early, never late.
    chunk_started = [started]
    chunk_s = [0.0]

    def on_rows(rows: dict[str, np.ndarray]) -> None:
        # Figure 4 from the run's own clusters: the first row of a chunk holds the labels its
        # selection gave the archive the previous chunk ended with, the last snapshot's.
        if snapshots and "cluster_labels" in rows and snapshots[-1]["iteration"] == int(rows["iteration"][0][0]) - 1:
            snapshots[-1]["labels"] = np.asarray(rows["cluster_labels"][0]).tolist()

    def on_chunk(done: int, state: Any) -> bool:
        now = time.monotonic()
        chunk_s[0] = now - chunk_started[0]
        chunk_started[0] = now
        if snapshots is not None:
            archive = state.archive
            valid = np.asarray(archive.valid).tolist()
            snapshots.append({"iteration": done, "descriptors": rounded(archive.descriptors), "valid": valid})
            write_json(snapshots_path, snapshots)
        print(f"  {name}: {done} iterations, {chunk_s[0]:.1f} s the last chunk", flush=True)
        return deadline - now < 1.3 * chunk_s[0] + SAVE_MARGIN_S

    def train(resume: bool | str) -> list[Any]:
        if len(configs) == 1:
            return [train_seeds(configs[0], seeds, resume=resume, on_chunk=on_chunk, on_rows=on_rows)]
        return train_variants(configs, seeds, resume=resume, on_chunk=on_chunk)

    iterations = num_iterations(ALGORITHMS[first.algo], configs[0])
    print(f"{name}: {iterations} iterations × {len(seeds)} seeds × {len(entries)} run(s)", flush=True)
    try:
        results = train("auto")
    except CheckpointError as error:
        print(f"  checkpoint of {name} not resumed, starting afresh: {str(error).splitlines()[0]}", flush=True)
        shutil.rmtree(ckpt, ignore_errors=True)
        snapshots = [] if snapshots is not None else None
        results = train(False)
    result = results[0]
    if snapshots is not None and result.resumed_from is not None:
        snapshots[:] = sorted({s["iteration"]: s for s in snapshots}.values(), key=lambda s: s["iteration"])
    spent = time.monotonic() - started
    print(f"  {name}: timings {format_timings(result.timings)}", flush=True)
    known = read_json(progress_path(first, root), {"gpu_s": 0.0, "calls": 0})
    known.update(
        gpu_s=known["gpu_s"] + spent,
        calls=known["calls"] + 1,
        iterations_done=int(result.state.iteration[0]),
        iterations=iterations,
        device=device_name(),
    )
    if len(entries) > 1:
        known["runs_in_program"] = [e.label for e in entries]  # GPU seconds are the program's, shared
    known.setdefault("call_log", []).append(call_summary(result, spent))
    share = known["call_log"][-1]["chunk_share"]
    print(f"  {name}: {share:.0%} of the call's {spent:.0f} s in chunks", flush=True)
    if not result.finished:
        write_json(progress_path(first, root), known)
        print(f"  {name}: stopped at {known['iterations_done']} iterations, checkpoint kept", flush=True)
        return False
    for entry, config, result in zip(entries, configs, results, strict=True):
        write_json(result_path(entry, root), record(entry, config, result, known, snapshots))
    shutil.rmtree(ckpt, ignore_errors=True)
    print(f"  {name}: finished in {known['gpu_s'] / 60:.1f} GPU min over {known['calls']} call(s)", flush=True)
    return True


def call_summary(result: Any, spent_s: float) -> dict[str, Any]:
    """What one call of a run spent its time on: its wall seconds, the share of them in the
    compiled chunks (the loop; the rest is building, restoring, compiling, the warm-up and
    the final save), the iterations it ran, its card and its timings (``train_seeds``')."""
    timings = result.timings
    first = result.resumed_from or 0
    return {
        "device": device_name(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "wall_s": round(spent_s, 2),
        "chunk_share": round(timings.get("loop_s", 0.0) / max(spent_s, 1e-9), 4),
        "iterations": [first, int(result.state.iteration[0])],
        "timings": {k: round(v, 2) for k, v in sorted(timings.items())},
    }


def format_timings(timings: dict[str, float]) -> str:
    """``train_seeds``' timings, one line: where a call's seconds before its first chunk went
    (restore, warm-up, compile) and the loop's."""
    return ", ".join(f"{k} {v:.1f} s" for k, v in sorted(timings.items()))


def rounded(x: Any, digits: int = 6) -> Any:
    """A nested list of ``x`` with floats to ``digits`` significant digits (small JSON)."""
    array = np.asarray(x, np.float64)
    return np.vectorize(lambda v: float(f"{v:.{digits}g}"), otypes=[float])(array).tolist() if array.size else []


def device_name() -> str:
    import jax

    device = jax.devices()[0]
    return f"{device.platform}: {device.device_kind}"


def best_policies(result: Any) -> list[dict[str, Any]]:
    """Each seed's best archived policy: parameters and observation statistics (float32, base64)."""
    out = []
    archive, stats = result.archive, result.state.obs_stats

    def b64(x: Any) -> str:
        return base64.b64encode(np.asarray(x, np.float32).tobytes()).decode()

    for i, seed in enumerate(result.seeds):
        rewards = np.where(archive.valid[i], archive.rewards[i], -np.inf)
        best = int(np.argmax(rewards))
        out.append(
            {
                "seed": seed,
                "slot": best,
                "reward": float(rewards[best]),
                "params": b64(archive.params[i, best]),
                "obs_count": float(np.asarray(stats.count[i])),
                "obs_mean": b64(stats.mean[i]),
                "obs_sq_dev": b64(stats.sq_dev[i]),
            }
        )
    return out


def record(entry: Entry, config: Config, result: Any, known: dict[str, Any], snapshots: list | None) -> dict:
    from edocs_jax import envs

    spec = envs.task_spec(envs.make(entry.env))
    per_seed = [scalar_metrics({k: v[i] for k, v in result.metrics.items()}) for i in range(len(result.seeds))]
    archive = result.archive
    return {
        "env": entry.env,
        "algo": entry.algo,
        "label": entry.label,
        "figure": entry.figure,
        "variant": dict(entry.variant),
        "seeds": list(result.seeds),
        "budget": {
            # of the paper's generations for the task (a --set override shows here too)
            "fraction": config.total_generations / paper_generations(entry.env),
            "num_generations": config.num_generations,
            "total_generations": config.total_generations,
            "iterations": known["iterations"],
            "env_steps_per_seed": [float(m["env_steps"][-1]) for m in per_seed],
        },
        "config": comparable(config),
        "device": known["device"],
        "versions": package_versions(),
        "gpu_s": known["gpu_s"],
        "calls": known["calls"],
        "call_log": known.get("call_log", []),  # per call: wall time, share in chunks, timings
        "date": time.strftime("%Y-%m-%d"),
        "metrics": {k: [rounded(m[k]) for m in per_seed] for k in per_seed[0]},
        "archive": {
            "rewards": rounded(archive.rewards),
            "descriptors": rounded(archive.descriptors),
            "valid": np.asarray(archive.valid).tolist(),
            "extras": rounded(archive.extras),
            "extra_names": [m.name for m in spec.eval_metrics],
        },
        "best_policies": best_policies(result),
        "snapshots": snapshots,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python experiments/paper.py", description=strip_markup(__doc__.splitlines()[0])
    )
    parser.add_argument("command", choices=("status", "run", "pack"))
    parser.add_argument("--budget-s", type=float, default=540.0, help="wall-clock seconds for run (default 540)")
    parser.add_argument("--only", nargs="*", default=(), help="envs, run labels, env/label keys or figures to keep")
    parser.add_argument("--seeds", type=int, nargs="*", default=PAPER_SEEDS, help="seeds (default: 2016-2021)")
    parser.add_argument("--concurrent", type=int, default=1,
                        help="runs at once, each in its own thread (default 1; for latency-bound one-parent runs)")
    parser.add_argument("--root", type=Path, default=ROOT, help="results folder (default results/paper)")
    parser.add_argument("--set", nargs="*", default=(), metavar="FIELD=VALUE",
                        help="Config fields over the paper's (smoke runs; use another --root)")
    args = parser.parse_args(argv)
    only = tuple(args.only)
    overrides = parse_overrides(tuple(args.set))
    unpack(args.root)
    if args.command == "pack":
        print(pack(args.root) or "no partial run: nothing to pack")
    elif args.command == "status":
        print(status(args.root, only, overrides=overrides))
    else:
        run(args.budget_s, only, tuple(args.seeds), args.root, overrides=overrides, concurrent=args.concurrent)
        print(status(args.root, only, overrides=overrides))


if __name__ == "__main__":
    main()
