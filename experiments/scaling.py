"""Throughput of EDO-CS on 1, 2, 4 and 8 devices, and its scaling efficiency.

    python experiments/scaling.py --out DIR [--cpu-smoke] [--devices 1,2,4,8] [--envs antwall,humanoid]
                                  [--modes weak,strong] [--budget-s 540] [--reps 3]

For each env and device count N (counts above ``jax.device_count()`` are skipped), whole
EDO-CS iterations run with ``Config.devices = N`` (:mod:`edocs_jax.sharding`: the K·2n
perturbation rollouts of each generation split over N devices): the program of
:func:`edocs_jax.train.make_chunk`, one iteration per compiled chunk, the loop state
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
import datetime
import json
import os
import platform
import statistics
import sys
import time
from typing import Any

if "--cpu-smoke" in sys.argv:  # before JAX starts: the forced host devices
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8").strip()

import jax  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from edocs_jax import sharding  # noqa: E402
from edocs_jax.config import Config  # noqa: E402
from edocs_jax.loop import total_steps, warm_up  # noqa: E402
from edocs_jax.train import build, make_chunk  # noqa: E402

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


def measure(config: Config, reps: int) -> dict[str, Any]:
    """Build, warm up, compile one iteration and time ``reps`` more; env steps/s and the rest."""
    t0 = time.perf_counter()
    ctx, algorithm = build(config)
    key = jax.random.key(config.seed)
    state = jax.jit(lambda key: warm_up(ctx, algorithm, key))(key)
    state = jax.block_until_ready(sharding.place(ctx.mesh, state))
    setup_s = time.perf_counter() - t0
    donate = () if jax.default_backend() == "cpu" else (0,)
    t0 = time.perf_counter()
    chunk = jax.jit(make_chunk(ctx, algorithm), donate_argnums=donate).lower(state).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(chunk(state))
    first_s = time.perf_counter() - t0
    times, steps = [], []
    for _ in range(reps):
        before = float(total_steps(state.env_steps))
        t0 = time.perf_counter()
        state, metrics = jax.block_until_ready(chunk(state))
        times.append(time.perf_counter() - t0)
        steps.append(float(total_steps(state.env_steps)) - before)
    seconds = statistics.median(times)
    c = ctx.config
    batch = ctx.num_parents * 2 * c.num_pairs
    devices = sharding.num_devices(ctx.mesh)
    return {
        "env": c.env,
        "devices": devices,
        "num_pairs": c.num_pairs,
        "batch": batch,
        "batch_per_device": batch // devices,
        "episode_length": c.episode_length,
        "generations_per_iteration": c.generations_per_iteration,
        "num_params": ctx.policy.num_params,
        "setup_s": setup_s,
        "compile_s": compile_s,
        "first_iteration_s": first_s,
        "iteration_s": seconds,
        "iteration_times": times,
        "env_steps_per_iteration": statistics.median(steps),
        "steps_per_s": statistics.median(steps) / seconds,
        "best_reward": float(metrics["best_reward"][-1]),
    }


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
    }
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--cpu-smoke":
            args["cpu_smoke"] = True
        elif a in ("--out", "--budget-s", "--devices", "--envs", "--modes", "--reps") and i + 1 < len(argv):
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
            else:
                modes = tuple(value.split(","))
                if set(modes) - set(MODES):
                    raise SystemExit(f"unknown modes {sorted(set(modes) - set(MODES))}; known: {', '.join(MODES)}")
                args["modes"] = modes
        else:
            raise SystemExit(__doc__)
        i += 1
    return args


def main(argv: list[str]) -> dict[str, Any]:
    args = parse(argv)
    sizes = smoke_sizes() if args["cpu_smoke"] else Sizes()
    start = time.perf_counter()
    sharding.initialize_distributed()
    device = jax.devices()[0]
    meta = {
        "device": f"{device.platform.upper()} {getattr(device, 'device_kind', '')}".strip(),
        "device_count": jax.device_count(),
        "date": datetime.date.today().isoformat(),
        "command": "python " + " ".join(["experiments/scaling.py", *argv]),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "sizes": dataclasses.asdict(sizes),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "cpu_smoke": args["cpu_smoke"],
    }
    data: dict[str, Any] = {"meta": meta, "rows": []}
    os.makedirs(args["out"], exist_ok=True)
    print(json.dumps(meta), flush=True)

    def write() -> None:
        efficiencies(data["rows"])
        with open(os.path.join(args["out"], "scaling.json"), "w") as f:
            json.dump(data, f, indent=1)
        with open(os.path.join(args["out"], "scaling.md"), "w") as f:
            f.write(markdown(data))

    # Priority: weak scaling of every env first, then strong; within each, N ascending.
    for mode in args["modes"]:
        for env in args["envs"]:
            for n in args["devices"]:
                row: dict[str, Any] = {"env": env, "mode": mode, "devices": n}
                left = args["budget_s"] - (time.perf_counter() - start)
                if n > jax.device_count():
                    row["skipped"] = f"{jax.device_count()} device(s) visible"
                elif left < 30:
                    row["skipped"] = f"time budget ({left:.0f}s left)"
                else:
                    try:
                        row.update(measure(config_for(env, n, mode, sizes), args["reps"]))
                        row["mode"] = mode
                    except Exception as error:  # noqa: BLE001 - reported in the table, the sweep goes on
                        row["error"] = f"{type(error).__name__}: {str(error)[:300]}"
                data["rows"].append(row)
                write()
                print(f"[{time.perf_counter() - start:7.1f}s] {json.dumps(row)[:400]}", flush=True)
    return data


if __name__ == "__main__":
    main(sys.argv[1:])
