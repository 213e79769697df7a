"""MJX-Warp against MJX-JAX, side by side on one card: agreement, rollout speed, EDO-CS iterations.

    python experiments/bench/bench_warp.py --out DIR [--budget-s 480] [--sections a,b] [--cpu-smoke]

Sections (each row skipped when the time budget would be passed; the JSON and a markdown
table are rewritten after every row, so a run cut short still reports):

- ``speed``: the bare rollout (policy in the loop, as ``bench.py``'s ceiling) of both
  implementations, env steps/s and their ratio: at 1 000 envs on AntWall, HalfCheetah and
  Humanoid (episodes cut to 200 steps but on AntWall), and on the Ant without AntWall's
  walls (400 steps), then at 200 (the one-parent batch),
  6 000 (six seeds) and 5 envs on AntWall and at 200 on HalfCheetah.
- ``agreement``: 64 random policies (32×32 tanh MLP, fresh observation statistics) rolled
  out once with each implementation from the same reset keys, ``rollout.run_episodes``:
  the mean and worst relative difference of the returns, their correlation, the mean
  returns and how many standard errors apart they are, and the mean and worst distance
  between final behaviours. At each task's own solver settings (one Newton iteration on
  the Ant and Humanoid, four on HalfCheetah: the implementations take different
  approximate steps, so trajectories part and only the statistics can agree) and, on
  AntWall, with the solver converged (50 iterations). Beside them, the task's own floor:
  the same comparison between MJX-JAX and MJX-JAX with every policy's parameters moved by
  one part in a million (``floor_*``). A chaotic task parts that much from itself, so a
  Warp difference at or under the floor is no physics difference that these policies show.
- ``profile``: where a Warp AntWall episode's time goes (1 000 envs): with graph capture
  off (``graph_mode=NONE``) every kernel launch is timed (``wp.timing_begin``); the sum of
  kernel times against the episode's wall time separates GPU work from host time (each
  Warp call from XLA runs a Python handler), and the costliest kernels are listed. GPU only.
- ``edocs``: whole EDO-CS iterations at ``Config.paper(task)`` on each implementation
  (``measure.time_iterations``; HalfCheetah episodes cut to 200 steps), HalfCheetah first.
- ``curve``: the bare rollout of each of ``--curve-tasks`` at each of ``--curve-batches``
  (the envs of one generation of the paper runner's programs: 2 400 for the one-parent pair,
  6 000 for a six-seed K = 5 run, 12 000 for Table 5's fixed-lambda pair), on both
  implementations, episodes cut to ``--curve-length`` steps (the time of a step does not depend
  on how many came before it, so seconds per step carry over to 1 000-step episodes); then
  ``agreement`` rows for the curve's tasks that lack one. What the paper runner's price model
  (``experiments/paper/rates.py``) reads in place of a line through one point. Largest batches
  last within a task, so a call cut short keeps every task's small end.

The order puts first what decides the default implementation of each task.
Needs warp-lang and an NVIDIA GPU (``--cpu-smoke`` runs tiny sizes on the CPU, Warp included).
``--agreement-tasks a,b --allow-cpu`` runs only the agreement rows, at full size, on the CPU too.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from edocs_jax import Config, envs  # noqa: E402
from edocs_jax.envs import warp  # noqa: E402
from edocs_jax.rollout import run_episodes  # noqa: E402
from experiments.bench.bench_measures import bare_rollout, measure_rollout, random_policies  # noqa: E402
from experiments.bench.measure import time_iterations  # noqa: E402

SECTIONS = ("agreement", "speed", "profile", "edocs")  # "curve" runs only when named
TASKS = ("antwall", "halfcheetah_fwdbwd", "humanoid")
FULL = dict(policies=64, batches=(200, 6000, 5), other_batch=1000, other_length=200, reps=3, seeds=1)
SMOKE = dict(policies=4, batches=(4, 8), other_batch=4, other_length=5, reps=1, seeds=1)


def make(task: str, impl: str, max_worlds: int, allow_cpu: bool, converged: bool = False) -> Any:
    env = envs.make(task)
    if converged:
        inner = warp.pipeline_env(env)
        inner.sys = inner.sys.tree_replace({"opt.iterations": 50, "opt.ls_iterations": 20})
    return warp.use_warp(env, max_worlds, allow_cpu) if impl == "warp" else env


FLOOR_PERTURBATION = 1e-6
"""The floor's relative move of every policy parameter (:func:`agreement`)."""


def agreement(task: str, policies: int, length: int, allow_cpu: bool, converged: bool = False) -> dict[str, Any]:
    """Returns and final behaviours of the same random policies on both implementations, and
    the task's floor: MJX-JAX against itself with the parameters moved by :data:`FLOOR_PERTURBATION`."""
    out: dict[str, Any] = {"task": task, "policies": policies, "episode_length": length, "converged": converged,
                           "floor_perturbation": FLOOR_PERTURBATION}
    results = {}
    for impl, moved in (("jax", False), ("warp", False), ("floor", True)):
        env = make(task, "jax" if impl == "floor" else impl, policies, allow_cpu, converged)
        policy, params, stats, keys = random_policies(env, (32, 32), policies)
        if moved:
            params = params * (1.0 + FLOOR_PERTURBATION * jax.random.normal(jax.random.key(3), params.shape))
        fn = jax.jit(lambda p, s, k, env=env, policy=policy: run_episodes(env, policy, p, s, k, length))
        start = time.perf_counter()
        episodes = jax.block_until_ready(fn(params, stats, keys))
        out[f"{impl}_compile_and_run_s"] = time.perf_counter() - start
        results[impl] = (np.asarray(episodes.returns, np.float64), np.asarray(episodes.descriptors, np.float64))
    out.update(compare(results["jax"], results["warp"], "warp"))
    out.update({f"floor_{k}": v for k, v in compare(results["jax"], results["floor"], "floor").items()})
    return out


def compare(reference: tuple[np.ndarray, np.ndarray], other: tuple[np.ndarray, np.ndarray],
            name: str) -> dict[str, float]:
    """How far ``other``'s (returns, final behaviours) are from ``reference``'s, policy by policy and in the mean."""
    (rj, dj), (rw, dw) = reference, other
    policies = len(rj)
    rel = np.abs(rw - rj) / np.maximum(np.abs(rj), 1e-6)
    # How far apart the two mean returns are in standard errors of their difference (Welch):
    # within about 2, the two are indistinguishable on these policies.
    se = np.sqrt((np.var(rj, ddof=1) + np.var(rw, ddof=1)) / policies) if policies > 1 else np.nan
    dist = np.linalg.norm(dw - dj, axis=-1)
    return {
        "return_rel_diff_mean": float(np.mean(rel)),
        "return_rel_diff_worst": float(np.max(rel)),
        "return_correlation": float(np.corrcoef(rj, rw)[0, 1]) if policies > 2 else float("nan"),
        "mean_return_jax": float(np.mean(rj)),
        f"mean_return_{name}": float(np.mean(rw)),
        "std_return_jax": float(np.std(rj, ddof=1)) if policies > 1 else float("nan"),
        f"std_return_{name}": float(np.std(rw, ddof=1)) if policies > 1 else float("nan"),
        "mean_return_gap_se": float((np.mean(rw) - np.mean(rj)) / se),
        "behavior_distance_mean": float(np.mean(dist)),
        "behavior_distance_worst": float(np.max(dist)),
    }


def kernel_profile(task: str, batch: int, length: int, top: int = 12) -> dict[str, Any]:
    """Warp's kernel times over one episode batch (graph capture off), against its wall time."""
    import warp as wp

    env = warp.use_warp(envs.make(task), batch, graph_mode=wp.JaxCallableGraphMode.NONE)
    policy, params, stats, keys = random_policies(env, (32, 32), batch)
    fn = jax.jit(bare_rollout(env, policy, length))
    jax.block_until_ready(fn(params, stats, keys))  # compiles, loads Warp's modules
    start = time.perf_counter()
    jax.block_until_ready(fn(params, stats, keys))
    uncaptured_s = time.perf_counter() - start
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    start = time.perf_counter()
    jax.block_until_ready(fn(params, stats, keys))
    timed_s = time.perf_counter() - start
    results = wp.timing_end()
    kernels: dict[str, list[float]] = {}
    for r in results:
        kernels.setdefault(r.name, []).append(r.elapsed)
    ranked = sorted(kernels.items(), key=lambda kv: -sum(kv[1]))
    kernel_ms = sum(sum(v) for v in kernels.values())
    return {
        "task": task,
        "batch": batch,
        "episode_length": length,
        "episode_s_uncaptured": uncaptured_s,
        "episode_s_timed": timed_s,
        "kernel_s": kernel_ms / 1e3,
        "kernel_share": kernel_ms / 1e3 / timed_s,
        "launches": len(results),
        "kernels": [{"name": n, "launches": len(v), "ms": sum(v)} for n, v in ranked[:top]],
    }


def speed(task: str, batch: int, length: int, reps: int, allow_cpu: bool) -> dict[str, Any]:
    row: dict[str, Any] = {"task": task, "batch": batch, "episode_length": length}
    for impl in ("jax", "warp"):
        m = measure_rollout(make(task, impl, batch, allow_cpu), (32, 32), batch, length, reps)
        row[impl] = {k: m[k] for k in ("compile_s", "seconds", "steps_per_s")}
    row["warp_over_jax"] = row["warp"]["steps_per_s"] / row["jax"]["steps_per_s"]
    return row


def table(columns: list[str], rows: list[dict[str, Any]], cells: Any) -> list[str]:
    """Markdown lines of ``rows`` under ``columns``; a row that failed shows its error instead."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        values = [f"error: {r['error'][:200]}"] + [""] * (len(columns) - 1) if "error" in r else cells(r)
        lines.append("| " + " | ".join(values) + " |")
    return [*lines, ""]


def markdown(report: dict[str, Any]) -> str:
    lines = [f"MJX-Warp vs MJX-JAX on {report['device']} ({report['date']}; {report['versions']})", ""]
    lines += table(
        [
            "task",
            "solver",
            "policies",
            "return rel. diff mean / worst",
            "corr.",
            "mean return JAX / Warp (gap in s.e.)",
            "behaviour dist. mean / worst",
            "floor: rel. diff mean / corr.",
        ],
        report["agreement"],
        lambda r: [
            r["task"],
            "converged (50 it.)" if r["converged"] else "task's own",
            str(r["policies"]),
            f"{r['return_rel_diff_mean']:.3g} / {r['return_rel_diff_worst']:.3g}",
            f"{r['return_correlation']:.3f}",
            f"{r['mean_return_jax']:.4g} / {r['mean_return_warp']:.4g} ({r.get('mean_return_gap_se', np.nan):+.2f})",
            f"{r['behavior_distance_mean']:.3g} / {r['behavior_distance_worst']:.3g}",
            (f"{r['floor_return_rel_diff_mean']:.3g} / {r['floor_return_correlation']:.3f}"
             if "floor_return_rel_diff_mean" in r else "not measured"),
        ],
    )
    lines += table(
        ["task", "envs", "L", "MJX-JAX steps/s", "MJX-Warp steps/s", "Warp / JAX", "compile JAX / Warp (s)"],
        report["speed"] + report["curve"],
        lambda r: [
            r["task"],
            str(r["batch"]),
            str(r["episode_length"]),
            f"{r['jax']['steps_per_s']:,.0f}",
            f"{r['warp']['steps_per_s']:,.0f}",
            f"**{r['warp_over_jax']:.2f}×**",
            f"{r['jax']['compile_s']:.1f} / {r['warp']['compile_s']:.1f}",
        ],
    )
    lines += table(
        [
            "task",
            "envs",
            "episode (s), captured off / timed",
            "kernel time (s)",
            "kernel share",
            "launches",
            "costliest kernels (ms)",
        ],
        report.get("profile", []),
        lambda r: [
            r["task"],
            str(r["batch"]),
            f"{r['episode_s_uncaptured']:.2f} / {r['episode_s_timed']:.2f}",
            f"{r['kernel_s']:.2f}",
            f"{r['kernel_share']:.2f}",
            str(r["launches"]),
            ", ".join(f"{k['name']} {k['ms']:.0f}" for k in r["kernels"][:4]),
        ],
    )
    lines += table(
        ["task", "implementation", "L", "EDO-CS env steps/s", "s / iteration", "to the first iteration (s)"],
        report["edocs"],
        lambda r: [
            r.get("task", "antwall"),
            r["impl"],
            str(r.get("episode_length", "")),
            f"{r['steps_per_s']:,.0f}",
            f"{r['iteration_s']:.2f}",
            f"{r['to_first_iteration_s']:.1f}",
        ],
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    import argparse
    from importlib.metadata import version

    parser = argparse.ArgumentParser(prog="python experiments/bench/bench_warp.py")
    parser.add_argument("--out", type=Path, default=Path("bench_warp_out"))
    parser.add_argument("--budget-s", type=float, default=480.0)
    parser.add_argument("--sections", default=",".join(SECTIONS))
    parser.add_argument("--cpu-smoke", action="store_true")
    parser.add_argument("--curve-tasks", default="halfcheetah_fwdbwd,hopper,walker2d")
    parser.add_argument("--curve-batches", default="2400,6000,12000")
    parser.add_argument("--curve-length", type=int, default=100)
    parser.add_argument("--curve-reps", type=int, default=2)
    parser.add_argument("--agreement-tasks", default="",
                        help="only the agreement of these tasks (comma-separated), at --agreement-length steps")
    parser.add_argument("--agreement-length", type=int, default=200)
    parser.add_argument("--allow-cpu", action="store_true",
                        help="run Warp on the CPU at full sizes (an agreement check needs no GPU)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    left = lambda: args.budget_s - (time.perf_counter() - start)  # noqa: E731
    sizes = SMOKE if args.cpu_smoke else FULL
    wanted = args.sections.split(",")
    device = jax.devices()[0]
    report: dict[str, Any] = {
        "device": f"{device.platform}: {device.device_kind}",
        "date": time.strftime("%Y-%m-%d"),
        "versions": {n: version(n) for n in ("jax", "brax", "mujoco-mjx", "warp-lang")},
        "sizes": sizes,
        "agreement": [],
        "speed": [],
        "profile": [],
        "edocs": [],
        "curve": [],
    }
    args.out.mkdir(parents=True, exist_ok=True)

    def write() -> None:
        (args.out / "bench_warp.json").write_text(json.dumps(report, indent=1, default=str))
        (args.out / "bench_warp.md").write_text(markdown(report))

    def attempt(section: str, need_s: float, fn: Any, named: bool = False) -> None:
        if (section not in wanted and not named) or left() < need_s:
            return
        try:
            row = fn()
        except Exception as error:  # noqa: BLE001 - a failed row is reported, the rest still runs
            row = {"error": f"{type(error).__name__}: {error}"[:800]}
        report[section].append(row)
        print(f"[{time.perf_counter() - start:6.1f}s] {section}: {json.dumps(row, default=str)[:400]}", flush=True)
        write()

    smoke = args.cpu_smoke
    if args.agreement_tasks:
        for task in args.agreement_tasks.split(","):
            attempt("agreement", 0, lambda t=task: agreement(t, sizes["policies"], args.agreement_length,
                                                             smoke or args.allow_cpu), named=True)
        report["total_s"] = time.perf_counter() - start
        write()
        print(markdown(report), flush=True)
        return report
    if "curve" in wanted:
        curve(args, sizes, attempt, smoke)
    aw_length = 5 if smoke else 400
    other_length = sizes["other_length"]
    length_of = {"antwall": aw_length, "halfcheetah_fwdbwd": other_length, "humanoid": other_length}
    big, small = sizes["other_batch"], sizes["batches"][0]
    for task in TASKS:
        attempt("speed", 50, lambda t=task: speed(t, big, length_of[t], sizes["reps"], smoke))
    # The same Ant without AntWall's wall boxes: whether the walls' collisions are what
    # Warp pays for on AntWall.
    attempt("speed", 50, lambda: speed("ant", big, aw_length, sizes["reps"], smoke))
    for task in TASKS:
        attempt("agreement", 60, lambda t=task: agreement(t, sizes["policies"], length_of[t], smoke))
    if not smoke:
        attempt("profile", 60, lambda: kernel_profile("antwall", big, aw_length))
        for task in ("halfcheetah_fwdbwd", "antwall"):
            for impl in ("jax", "warp"):
                attempt("edocs", 150, lambda t=task, i=impl: edocs_row(t, i, None if t == "antwall" else other_length))
    for batch in sizes["batches"]:
        attempt("speed", 50, lambda b=batch: speed("antwall", b, aw_length, sizes["reps"], smoke))
    attempt("speed", 50, lambda: speed("halfcheetah_fwdbwd", small, other_length, sizes["reps"], smoke))
    attempt("agreement", 60, lambda: agreement("antwall", sizes["policies"], aw_length, smoke, converged=True))
    report["total_s"] = time.perf_counter() - start
    write()
    print(markdown(report), flush=True)
    return report


def curve(args: Any, sizes: dict[str, Any], attempt: Any, smoke: bool) -> None:
    """The ``curve`` section: plan-batch throughput per task, then the agreement it needs."""
    tasks = [t for t in args.curve_tasks.split(",") if t]
    batches = sorted(int(b) for b in args.curve_batches.split(",") if b)
    length = 5 if smoke else args.curve_length
    for batch in batches:
        for task in tasks:
            attempt("curve", 40, lambda t=task, b=batch: speed(t, b, length, args.curve_reps, smoke))
    for task in tasks:
        attempt("agreement", 60, lambda t=task: agreement(t, sizes["policies"], 2 * length, smoke), named=True)


def edocs_row(task: str, impl: str, episode_length: int | None) -> dict[str, Any]:
    """Whole EDO-CS iterations at the paper's settings of ``task`` on one implementation."""
    lengths = {} if episode_length is None else {"episode_length": episode_length}
    config = Config.paper(task, backend="mjx_warp" if impl == "warp" else "mjx", **lengths)
    m = time_iterations(config, 1, 2)
    return {"task": task, "impl": impl, **{k: v for k, v in m.items() if isinstance(v, (int, float, str))}}


if __name__ == "__main__":
    main()
