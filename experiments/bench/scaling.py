"""Throughput of EDO-CS on 1, 2, 4 and 8 devices, and its scaling efficiency.

    python experiments/bench/scaling.py --out DIR [--cpu-smoke] [--devices 1,2,4,8] [--envs antwall,humanoid]
                                  [--modes weak,strong] [--budget-s 540] [--reps 3] [--size name=value]

For each env and device count N (counts above ``jax.device_count()`` are skipped), whole
EDO-CS iterations run with ``Config.devices = N`` (:mod:`edocs_jax.sharding`: the K·2n
perturbation rollouts of each generation split over N devices): the program of
:func:`edocs_jax.program.make_chunk`, one iteration per compiled chunk, the loop state
replicated on the mesh. Throughput is live env steps per second of an iteration (from
``LoopState.env_steps``), median of ``--reps`` iterations after the compiling one; it
counts the T' generations' perturbation rollouts and the offspring's evaluation.

Two ways to grow N:

- ``weak``: n = ``num_pairs`` × N, so every device rolls out the same K·2n/N·N = K·2n
  episodes per generation as one device does (users add devices when n grows);
- ``strong``: n fixed, the same batch split N ways (a device gets K·2n/N).

Scaling efficiency = throughput on N ÷ (N × throughput on 1), per env and mode (the
issue's target: >= 0.9 at the largest N, on GPUs).

``--cpu-smoke`` runs tiny sizes on 8 forced host devices of the CPU
(``--xla_force_host_platform_device_count=8``, set before JAX starts): it checks the
script end to end; its throughputs mean nothing (8 "devices" share the CPU's cores).
Writes ``scaling.json`` (every number) and ``scaling.md`` (the table) after every
measurement, so a run cut short still reports.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Any

if "--cpu-smoke" in sys.argv:  # before JAX starts: the forced host devices
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8").strip()

import jax  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from edocs_jax import distributed  # noqa: E402
from edocs_jax.cli.helptext import strip_markup  # noqa: E402
from edocs_jax.config import Config  # noqa: E402
from experiments.bench import measure  # noqa: E402

MODES = ("weak", "strong")


@dataclasses.dataclass(frozen=True)
class Sizes:
    """The sizes of one scaling run (GPU defaults; :func:`smoke_sizes` for the CPU check)."""

    num_pairs: int = 100  # n on one device (weak: n = num_pairs × N)
    num_selected: int = 5  # K
    generations_per_iteration: int = 2  # T' cut from the paper's 10 to fit the device time
    archive_size: int = 20
    novelty_k: int = 10
    hidden: tuple[int, ...] = (32, 32)
    lengths: tuple[tuple[str, int], ...] = (("antwall", 400), ("humanoid", 1000))


def smoke_sizes() -> Sizes:
    """Tiny sizes that compile and run every device count on a CPU in minutes."""
    return Sizes(
        num_pairs=4,
        num_selected=2,
        generations_per_iteration=1,
        archive_size=4,
        novelty_k=2,
        hidden=(8,),
        lengths=(("antwall", 10), ("humanoid", 10)),
    )


def config_for(env: str, devices: int, mode: str, sizes: Sizes) -> Config:
    """``Config.paper(env)`` at ``sizes``, on ``devices`` devices, n grown for weak scaling."""
    pairs = sizes.num_pairs * devices if mode == "weak" else sizes.num_pairs
    tprime = sizes.generations_per_iteration
    return Config.paper(
        env,
        num_pairs=pairs,
        num_selected=sizes.num_selected,
        generations_per_iteration=tprime,
        num_generations=tprime * sizes.num_selected * 1000,  # 1000 iterations
        archive_size=sizes.archive_size,
        novelty_k=sizes.novelty_k,
        episode_length=dict(sizes.lengths)[env],
        hidden_sizes=sizes.hidden,
        log_every=1,
        quiet=True,
        devices=devices,
    )


def measure_row(config: Config, reps: int) -> dict[str, Any]:
    """One row of the table: :func:`experiments.bench.measure.time_iterations` of ``config``."""
    r = measure.time_iterations(config, 1, reps)
    keep = (
        "env", "devices", "num_pairs", "batch", "batch_per_device", "episode_length", "generations_per_iteration",
        "num_params", "first_iteration_s", "iteration_s", "iteration_times", "env_steps_per_iteration",
        "steps_per_s", "best_reward",
    )  # fmt: skip
    row = {k: r[k] for k in keep}
    row["setup_s"] = r["build_s"] + r["warm_up_compile_s"] + r["warm_up_run_s"]
    row["compile_s"] = r["chunk_compile_s"]
    return row


def efficiencies(rows: list[dict[str, Any]]) -> None:
    """Adds ``efficiency`` = steps/s on N ÷ (N × steps/s on 1) to each row with a 1-device peer."""
    ones = {(r["env"], r["mode"]): r["steps_per_s"] for r in rows if r["devices"] == 1 and "steps_per_s" in r}
    for r in rows:
        one = ones.get((r["env"], r["mode"]))
        if one and "steps_per_s" in r:
            r["speedup"] = r["steps_per_s"] / one
            r["efficiency"] = r["steps_per_s"] / (r["devices"] * one)


def _f(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e6 else f"{x:.3e}"
    return str(x)


def markdown(data: dict[str, Any]) -> str:
    meta = data["meta"]
    lines = [
        f"Device: {meta['device']} × {meta['device_count']} visible; jax {meta['jax']}; {meta['date']}; "
        f"`{meta['command']}`",
        "",
        "| env | mode | N | n | batch (per device) | L | T' | env steps / iteration | s / iteration "
        "| env steps/s | speed-up | efficiency | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        if "error" in r or "skipped" in r:
            lines.append(f"| {r['env']} | {r['mode']} | {r['devices']} | {r.get('error') or r.get('skipped')} |")
            continue
        lines.append(
            f"| {r['env']} | {r['mode']} | {r['devices']} | {r['num_pairs']} | {r['batch']} ({r['batch_per_device']}) "
            f"| {r['episode_length']} | {r['generations_per_iteration']} | {_f(r['env_steps_per_iteration'])} "
            f"| {_f(r['iteration_s'])} | {_f(r['steps_per_s'])} | {_f(r.get('speedup'))} | {_f(r.get('efficiency'))} "
            f"| {_f(r['compile_s'])} |"
        )
    return "\n".join(lines) + "\n"


def parse(argv: list[str]) -> dict[str, Any]:
    args: dict[str, Any] = {
        "out": "scaling_out",
        "cpu_smoke": False,
        "budget_s": 540.0,
        "devices": (1, 2, 4, 8),
        "envs": ("antwall", "humanoid"),
        "modes": MODES,
        "reps": 3,
        "sizes": {},
    }
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--cpu-smoke":
            args["cpu_smoke"] = True
        elif a in ("--out", "--budget-s", "--devices", "--envs", "--modes", "--reps", "--size") and i + 1 < len(argv):
            value = argv[i + 1]
            i += 1
            if a == "--out":
                args["out"] = value
            elif a == "--budget-s":
                args["budget_s"] = float(value)
            elif a == "--devices":
                args["devices"] = tuple(int(v) for v in value.split(","))
            elif a == "--envs":
                args["envs"] = tuple(value.split(","))
            elif a == "--reps":
                args["reps"] = int(value)
            elif a == "--size":  # e.g. --size num_pairs=50: one field of Sizes
                name, size = measure.parse_size(value, Sizes)
                args["sizes"][name] = size
            else:
                modes = tuple(value.split(","))
                if set(modes) - set(MODES):
                    raise SystemExit(f"unknown modes {sorted(set(modes) - set(MODES))}; known: {', '.join(MODES)}")
                args["modes"] = modes
        else:
            measure.help_or_unknown(a, strip_markup(__doc__), "experiments/bench/scaling.py")
        i += 1
    return args


def measure_one(env: str, devices: int, mode: str, sizes: Sizes, reps: int, left: float) -> dict[str, Any]:
    """The row of ``env`` on ``devices`` devices in ``mode``: measured, skipped, or its error."""
    row: dict[str, Any] = {"env": env, "mode": mode, "devices": devices}
    if devices > jax.device_count():
        row["skipped"] = f"{jax.device_count()} device(s) visible"
    elif left < 30:
        row["skipped"] = f"time budget ({left:.0f}s left)"
    else:
        try:
            row.update(measure_row(config_for(env, devices, mode, sizes), reps))
            row["mode"] = mode
        except Exception as error:  # noqa: BLE001 - reported in the table, the sweep goes on
            row["error"] = f"{type(error).__name__}: {str(error)[:300]}"
    return row


def main(argv: list[str]) -> dict[str, Any]:
    args = parse(argv)
    sizes = measure.choose_sizes(Sizes(), smoke_sizes(), args["cpu_smoke"], args["sizes"])
    start = time.perf_counter()
    distributed.initialize_distributed()
    meta = measure.run_meta("scaling.py", argv, sizes, cpu_smoke=args["cpu_smoke"])
    results = measure.Results(args["out"], "scaling", meta, markdown)
    rows: list[dict[str, Any]] = []
    print(json.dumps(meta), flush=True)
    # Priority: weak scaling of every env first, then strong; within each, N ascending.
    for mode in args["modes"]:
        for env in args["envs"]:
            for n in args["devices"]:
                left = args["budget_s"] - (time.perf_counter() - start)
                row = measure_one(env, n, mode, sizes, args["reps"], left)
                rows.append(row)
                efficiencies(rows)
                results.put("rows", rows)
                print(f"[{time.perf_counter() - start:7.1f}s] {json.dumps(row)[:400]}", flush=True)
    return results.data


if __name__ == "__main__":
    main(sys.argv[1:])
