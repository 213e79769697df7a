"""GPU benchmark of edocs-jax: every figure of BENCHMARKS.md's tables from one run on one card.

    python experiments/bench.py --out DIR [--cpu-smoke] [--budget-s 540] [--sections a,b,...] [--size name=value]

Sections, in the order they run (each is skipped when the time budget would be
exceeded; results are written after every section, so a run cut short still reports):

- ``ceiling``: a bare vmapped rollout (reset, then policy + env.step in a ``lax.scan``,
  summing the reward, nothing else) of the same env, batch, episode length and policy
  network as the trainer; also :func:`edocs_jax.rollout.run_episodes` on the same batch,
  to separate the rollout's bookkeeping from the rest of an iteration.
- ``edocs``: whole EDO-CS iterations (selection, T' ES generations of K policies,
  evaluation, archive and bandit update) on AntWall and HalfCheetahFwdBwd at the paper's
  settings; env steps/s and the ratio to the ceiling at the same batch (K·2n).
- ``peer``: Brax's ES trainer (``brax.training.agents.es.train``) against our
  ``vanilla_es`` at the same population (Brax's ``population_size`` = our n, 2n
  rollouts), episode length, network (32×32 tanh) and observation normalisation; both
  counted as Brax's ``training/sps`` counts: perturbation rollouts' env steps over the
  wall time of training (ours includes the per-iteration evaluation and archive update).
- ``seeds``: EDO-CS on AntWall for S seeds vmapped in one program (as
  ``edocs_jax.multi.train_seeds`` builds it), and the paper budget extrapolated from
  the measured iterations against S sequential Brax ES runs.
- ``selection``: one EDO-CS selection call (K-means, picks, bandit) at archive sizes
  20 ... 100 000, as a jitted call on device-resident state (its time includes one
  dispatch, so it is an upper bound on its cost inside the loop).
- ``halfcheetah``: the bare HalfCheetah rollout at Brax's MJX settings and at the Ant's
  (Newton, 1 solver iteration, 4 line-search iterations, no Euler damping), and how far
  the returns of the same policies move between the two.
- ``scale``: ceiling throughput against batch (n pairs, S seeds, K = 5: B = S·K·2n).
- ``memory``: device memory per compiled program (XLA's memory analysis), bytes per env
  from the scale sweep, and the largest K·n predicted to fit; optionally checked by
  compiling (not running) an EDO-CS iteration at that size.

``--cpu-smoke`` runs every section at tiny sizes on whatever device there is (for
checking the script itself; its numbers mean nothing).
"""

from __future__ import annotations

import ast
import dataclasses
import datetime
import functools
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from edocs_jax import archive as archive_lib  # noqa: E402
from edocs_jax import envs  # noqa: E402
from edocs_jax.config import Config  # noqa: E402
from edocs_jax.loop import total_steps, warm_up  # noqa: E402
from edocs_jax.policy import ObsStats, make_policy  # noqa: E402
from edocs_jax.rollout import run_episodes  # noqa: E402
from edocs_jax.train import build, make_chunk  # noqa: E402

SECTIONS = ("ceiling", "edocs", "peer", "seeds", "selection", "flags", "halfcheetah", "scale", "memory")
# XLA flags tried by the ``flags`` section: CUDA-graph (command buffer) capture of while
# loops and conditionals, so that a small batch's step is not a chain of host round trips.
COMMAND_BUFFER_FLAGS = "--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL"


@dataclasses.dataclass(frozen=True)
class Sizes:
    """The sizes of one benchmark run (GPU defaults; :func:`smoke_sizes` for the CPU check)."""

    antwall_length: int = 400
    cheetah_length: int = 100  # HalfCheetah episodes cut from 1000 to fit the device time
    num_pairs: int = 100
    num_selected: int = 5
    antwall_tprime: int = 10
    cheetah_tprime: int = 5
    antwall_archive: int = 20
    cheetah_archive: int = 100
    seeds: int = 6
    rollout_reps: int = 3
    iteration_reps: int = 2  # timed iterations after the first (compiling) one
    cheetah_iteration_reps: int = 1
    brax_generations: int = 8
    selection_sizes: tuple[int, ...] = (20, 100, 1000, 10000, 100000)
    selection_reps: int = 50
    scale_pairs: tuple[int, ...] = (50, 100, 200, 500)
    scale_seeds: tuple[int, ...] = (1, 6)
    hidden: tuple[int, ...] = (32, 32)
    # paper budget (per seed): 3000 generations x 200 rollouts x 400 steps
    paper_generations: int = 3000
    paper_rollouts: int = 200
    paper_length: int = 400
    memory_check: bool = True


def smoke_sizes() -> Sizes:
    """Tiny sizes that run every section on a CPU in minutes."""
    return Sizes(
        antwall_length=5,
        cheetah_length=5,
        num_pairs=2,
        antwall_tprime=2,
        cheetah_tprime=2,
        antwall_archive=20,
        cheetah_archive=20,
        seeds=2,
        rollout_reps=2,
        iteration_reps=1,
        brax_generations=3,
        selection_sizes=(20, 100, 1000),
        selection_reps=3,
        scale_pairs=(2, 4),
        scale_seeds=(1, 2),
        memory_check=False,
    )


# -- helpers ----------------------------------------------------------------------------------


class Report:
    """Results so far, written to ``out/bench.json`` and ``out/bench.md`` after every section."""

    def __init__(self, out: str, meta: dict[str, Any]):
        self.out = out
        self.data: dict[str, Any] = {"meta": meta}
        os.makedirs(out, exist_ok=True)

    def put(self, section: str, value: Any) -> None:
        self.data[section] = value
        self.write()

    def write(self) -> None:
        with open(os.path.join(self.out, "bench.json"), "w") as f:
            json.dump(self.data, f, indent=1, default=_jsonable)
        with open(os.path.join(self.out, "bench.md"), "w") as f:
            f.write(markdown(self.data))


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def block(x: Any) -> Any:
    return jax.block_until_ready(x)


def compile_fn(fn: Callable, *args: Any, donate: tuple[int, ...] = ()) -> tuple[Any, float, dict[str, float]]:
    """AOT-compiles ``jit(fn)`` for ``args``: (compiled, seconds, memory analysis in bytes)."""
    start = time.perf_counter()
    compiled = jax.jit(fn, donate_argnums=donate).lower(*args).compile()
    seconds = time.perf_counter() - start
    return compiled, seconds, memory_of(compiled)


def memory_of(compiled: Any) -> dict[str, float]:
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        return {}
    if m is None:
        return {}
    fields = ("argument_size_in_bytes", "output_size_in_bytes", "alias_size_in_bytes", "temp_size_in_bytes")
    values = {f: float(getattr(m, f, 0) or 0) for f in fields}
    values["peak_estimate_bytes"] = (
        values["argument_size_in_bytes"]
        + values["output_size_in_bytes"]
        - values["alias_size_in_bytes"]
        + values["temp_size_in_bytes"]
    )
    return values


def device_memory() -> dict[str, float]:
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001
        stats = {}
    return {k: float(stats[k]) for k in ("peak_bytes_in_use", "bytes_in_use", "bytes_limit") if k in stats}


def timed(fn: Callable[[], Any], reps: int) -> list[float]:
    """Wall seconds of ``reps`` blocking calls of ``fn``."""
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        block(fn())
        times.append(time.perf_counter() - start)
    return times


def median(xs: list[float]) -> float:
    return float(np.median(np.asarray(xs))) if xs else float("nan")


def make_env(name: str, solver: dict[str, Any] | None = None) -> Any:
    """The registered env; ``solver`` replaces fields of its MJX model's options."""
    env = envs.make(name)
    if solver:
        inner = env.unwrapped
        inner.sys = inner.sys.tree_replace(solver)
    return env


ANT_SOLVER = {
    "opt.iterations": 1,
    "opt.ls_iterations": 4,
}


def ant_solver() -> dict[str, Any]:
    """The MJX solver settings of Brax's Ant (and our AntWall)."""
    import mujoco

    return {
        "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
        "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
        **ANT_SOLVER,
    }


def obs_size_of(env: Any) -> int:
    return int(jax.eval_shape(env.reset, jax.random.key(0)).obs.shape[-1])


# -- (1) ceiling ------------------------------------------------------------------------------


def bare_rollout(env: Any, policy: Any, length: int) -> Callable[[jax.Array, ObsStats, jax.Array], jax.Array]:
    """Episodes of a batch of policies with nothing around them: (B, P), stats, keys -> returns."""

    def episode(flat, stats, key):
        state = env.reset(key)

        def step(carry, _):
            state, total = carry
            state = env.step(state, policy.act(flat, state.obs, stats))
            return (state, total + state.reward), None

        (_, total), _ = jax.lax.scan(step, (state, jnp.zeros(())), None, length=length)
        return total

    return jax.vmap(episode, in_axes=(0, None, 0))


def measure_rollout(
    env: Any, hidden: tuple[int, ...], batch: int, length: int, reps: int, which: str = "bare"
) -> dict[str, Any]:
    """Env steps/s of one batch of episodes, bare or through :func:`run_episodes`."""
    obs, act = obs_size_of(env), env.action_size
    policy = make_policy(obs, act, hidden, True)
    params = jax.vmap(policy.init_flat)(jax.random.split(jax.random.key(1), batch))
    stats = ObsStats.create(obs)
    keys = jax.random.split(jax.random.key(2), batch)
    if which == "bare":
        fn = bare_rollout(env, policy, length)
    else:

        def fn(params, stats, keys):
            return run_episodes(env, policy, params, stats, keys, length).returns

    compiled, compile_s, memory = compile_fn(fn, params, stats, keys)
    returns = block(compiled(params, stats, keys))  # warm
    times = timed(lambda: compiled(params, stats, keys), reps)
    t = median(times)
    return {
        "which": which,
        "batch": batch,
        "episode_length": length,
        "compile_s": compile_s,
        "seconds": t,
        "times": times,
        "steps_per_s": batch * length / t,
        "memory": memory,
        "mean_return": float(jnp.nanmean(returns)),
        "returns": np.asarray(returns),
    }


# -- (2) whole iterations ---------------------------------------------------------------------


def measure_training(config: Config, seeds: int, reps: int) -> dict[str, Any]:
    """Compile and run whole iterations (one per compiled chunk) of ``config``, 1 or S seeds vmapped.

    The program is :func:`edocs_jax.train.make_chunk` (vmapped over seed keys for S > 1,
    as :func:`edocs_jax.multi.train_seeds` does), with the loop state donated.
    """
    config = config.replace(log_every=1, quiet=True)
    t0 = time.perf_counter()
    ctx, algorithm = build(config)
    build_s = time.perf_counter() - t0
    donate = () if jax.default_backend() == "cpu" else (0,)
    if seeds == 1:
        keys = jax.random.key(config.seed)
        warm_fn = lambda key: warm_up(ctx, algorithm, key)  # noqa: E731
        chunk_fn = make_chunk(ctx, algorithm)
    else:
        keys = jax.random.wrap_key_data(jnp.stack([jax.random.key_data(jax.random.key(s)) for s in range(seeds)]))
        warm_fn = jax.vmap(lambda key: warm_up(ctx, algorithm, key))
        chunk_fn = jax.vmap(make_chunk(ctx, algorithm))
    warm, warm_compile_s, warm_memory = compile_fn(warm_fn, keys)
    t0 = time.perf_counter()
    state = block(warm(keys))
    warm_run_s = time.perf_counter() - t0
    chunk, chunk_compile_s, chunk_memory = compile_fn(chunk_fn, state, donate=donate)
    t0 = time.perf_counter()
    state, _ = block(chunk(state))
    first_s = time.perf_counter() - t0
    times, steps = [], []
    for _ in range(reps):
        before = float(jnp.sum(total_steps(state.env_steps)))
        t0 = time.perf_counter()
        state, metrics = block(chunk(state))
        times.append(time.perf_counter() - t0)
        steps.append(float(jnp.sum(total_steps(state.env_steps))) - before)
    t = median(times)
    c = ctx.config
    n_parents = ctx.num_parents
    per_generation = seeds * n_parents * 2 * c.num_pairs * c.episode_length
    training_steps = per_generation * c.generations_per_iteration
    eval_steps = seeds * n_parents * c.eval_episodes * c.episode_length
    return {
        "env": c.env,
        "algo": c.algo,
        "seeds": seeds,
        "num_parents": n_parents,
        "num_pairs": c.num_pairs,
        "generations_per_iteration": c.generations_per_iteration,
        "archive_size": c.archive_size,
        "episode_length": c.episode_length,
        "batch": seeds * n_parents * 2 * c.num_pairs,
        "num_params": ctx.policy.num_params,
        "build_s": build_s,
        "warm_up_compile_s": warm_compile_s,
        "warm_up_run_s": warm_run_s,
        "chunk_compile_s": chunk_compile_s,
        "first_iteration_s": first_s,
        "to_first_iteration_s": build_s + warm_compile_s + warm_run_s + chunk_compile_s + first_s,
        "iteration_s": t,
        "iteration_times": times,
        "env_steps_per_iteration": median(steps),
        "expected_steps_per_iteration": training_steps + eval_steps,
        "steps_per_s": median(steps) / t,
        "training_steps_per_s": training_steps / t,
        "generation_equivalent_s": t / c.generations_per_iteration,
        "memory_warm_up": warm_memory,
        "memory_chunk": chunk_memory,
        "device_memory_after": device_memory(),
        "best_reward": float(np.nanmax(np.asarray(metrics["best_reward"]))),
        "num_iterations": ctx.num_iterations,
    }


# -- (3) Brax's ES ----------------------------------------------------------------------------


def measure_brax_es(
    env_name: str, population: int, length: int, generations: int, hidden: tuple[int, ...], config: Config
) -> dict[str, Any]:
    """Brax's ES trainer on the same env: per-generation ``training/sps`` (first one, with its
    compile, left out) and wall time of the whole call."""
    import flax.linen as nn
    from brax.training.agents.es import networks as es_networks
    from brax.training.agents.es import train as es_train

    env = envs.make(env_name)
    sps: list[float] = []
    walltimes: list[float] = []

    def progress(step: int, metrics: dict[str, Any]) -> None:
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))
            walltimes.append(float(metrics["training/walltime"]))

    network = functools.partial(es_networks.make_es_networks, hidden_layer_sizes=hidden, activation=nn.tanh)
    t0 = time.perf_counter()
    es_train.train(
        environment=env,
        num_timesteps=generations * 2 * population * length,
        episode_length=length,
        population_size=population,
        learning_rate=config.learning_rate,
        perturbation_std=config.sigma,
        fitness_shaping=es_train.FitnessShaping.CENTERED_RANK,
        normalize_observations=True,
        num_evals=generations + 1,
        num_eval_envs=8,
        network_factory=network,
        progress_fn=progress,
        seed=0,
    )
    wall = time.perf_counter() - t0
    steady = sps[1:] if len(sps) > 1 else sps
    first_epoch_s = walltimes[0] if walltimes else float("nan")
    epoch_s = 2 * population * length / median(steady)
    return {
        "population_size": population,
        "num_envs": 2 * population,
        "episode_length": length,
        "generations": generations,
        "training_sps_per_generation": sps,
        "training_sps": median(steady),
        "first_generation_s": first_epoch_s,
        "compile_estimate_s": first_epoch_s - epoch_s,
        "generation_s": epoch_s,
        "wall_s": wall,
        "network": f"{hidden} tanh, NormalTanh (stochastic) actions, running obs normalisation",
    }


# -- (5) selection ----------------------------------------------------------------------------


def _placeholder(s: jax.ShapeDtypeStruct) -> jax.Array:
    if jnp.issubdtype(s.dtype, jax.dtypes.prng_key):
        return jax.random.key(0)
    return jnp.zeros(s.shape, s.dtype)


def measure_selection(
    config: Config, sizes: tuple[int, ...], reps: int, budget: Callable[[], float]
) -> list[dict[str, Any]]:
    """One EDO-CS selection call on a random full archive of each size."""
    rows = []
    for l in sizes:
        if budget() < 15:
            rows.append({"archive_size": l, "skipped": "time budget"})
            continue
        ctx, algorithm = build(config.replace(archive_size=l, quiet=True))
        k1, k2, k3, k4 = jax.random.split(jax.random.key(l), 4)
        archive = archive_lib.init(l, ctx.policy.num_params, ctx.descriptor_size, len(ctx.spec.eval_metrics))
        archive = archive.replace(
            params=0.1 * jax.random.normal(k1, archive.params.shape),
            rewards=jax.random.normal(k2, (l,)),
            descriptors=5 * jax.random.normal(k3, archive.descriptors.shape),
            valid=jnp.ones((l,), bool),
            order=jnp.arange(l, dtype=jnp.int32),
            next_order=jnp.asarray(l, jnp.int32),
        )
        state_shape = jax.eval_shape(lambda key: warm_up(ctx, algorithm, key), jax.random.key(0))
        state = jax.tree.map(_placeholder, state_shape)
        state = state.replace(archive=archive, bandit=state.bandit.replace(arms=jnp.asarray(config.lambda_arms)))
        fn = lambda state, key: algorithm.select(ctx, state, key).indices  # noqa: E731
        compiled, compile_s, _ = compile_fn(fn, state, k4)
        block(compiled(state, k4))
        keys = list(jax.random.split(k4, reps))
        times = []
        for key in keys:
            t0 = time.perf_counter()
            block(compiled(state, key))
            times.append(time.perf_counter() - t0)
        rows.append({"archive_size": l, "compile_s": compile_s, "seconds": median(times), "min_s": min(times)})
    return rows


# -- markdown -----------------------------------------------------------------------------------


def _f(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, (int, np.integer)):
        return f"{x:,}"
    x = float(x)
    if abs(x) >= 1e5:
        return f"{x / 1e6:.3g}M" if abs(x) >= 1e6 else f"{x / 1e3:.4g}K"
    return f"{x:.{digits}g}"


def markdown(data: dict[str, Any]) -> str:
    """The tables of BENCHMARKS.md from the results so far."""
    meta = data["meta"]
    lines = [
        f"Device: {meta['device']} · jax {meta['jax']} · brax {meta.get('brax')} · mujoco {meta.get('mujoco')}"
        f" · {meta['date']} · `{meta['command']}`",
        "",
    ]
    ceil = data.get("ceiling", {})
    if ceil:
        lines += ["| rollout | env | batch | L | compile s | s | env steps/s |", "|---|---|---|---|---|---|---|"]
        for name, r in ceil.items():
            if "steps_per_s" in r:
                lines.append(
                    f"| {name} | {r.get('env', '')} | {r['batch']:,} | {r['episode_length']} | "
                    f"{_f(r['compile_s'])} | {_f(r['seconds'])} | {_f(r['steps_per_s'])} |"
                )
        lines.append("")
    train_rows = [
        (k, v)
        for s in ("edocs", "peer", "seeds")
        for k, v in data.get(s, {}).items()
        if isinstance(v, dict) and "iteration_s" in v
    ]
    if train_rows:
        lines += [
            "| run | algo | env | seeds | K·2n | T' | L | compile s (warm-up + iteration) | to 1st iteration s | "
            "s / iteration | env steps/s | ceiling | ratio | peak memory (XLA) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name, r in train_rows:
            mem = max(
                r["memory_warm_up"].get("peak_estimate_bytes", 0), r["memory_chunk"].get("peak_estimate_bytes", 0)
            )
            lines.append(
                f"| {name} | {r['algo']} | {r['env']} | {r['seeds']} | {r['batch']:,} | "
                f"{r['generations_per_iteration']} | "
                f"{r['episode_length']} | {_f(r['warm_up_compile_s'])} + {_f(r['chunk_compile_s'])} | "
                f"{_f(r['to_first_iteration_s'])} | {_f(r['iteration_s'])} | {_f(r['steps_per_s'])} | "
                f"{_f(r.get('ceiling_steps_per_s'))} | {_f(r.get('ceiling_ratio'))} | {mem / 2**30:.3g} GiB |"
            )
        lines.append("")
    peer = data.get("peer", {})
    if "brax_es" in peer and "ratio" in peer:
        b, v = peer["brax_es"], peer["vanilla_es"]
        lines += [
            f"| peer (AntWall, population n = {b['population_size']}, 2n envs, L = {b['episode_length']}) "
            "| training env steps/s | compile s |",
            "|---|---|---|",
            f"| Brax ES `training/sps` (median of generations 2..{b['generations']}) | {_f(b['training_sps'])} | "
            f"{_f(b['compile_estimate_s'])} |",
            f"| our vanilla_es, counted the same way | {_f(v['training_steps_per_s'])} | "
            f"{_f(v['warm_up_compile_s'] + v['chunk_compile_s'])} |",
            f"| ratio ours / Brax | {_f(peer['ratio'])} | |",
            "",
        ]
    seeds = data.get("seeds", {})
    if "budget" in seeds:
        lines += [
            "| paper AntWall budget, extrapolated from measured iterations | steps / seed | wall (min) |",
            "|---|---|---|",
        ]
        for row in seeds["budget"]:
            lines.append(f"| {row['what']} | {_f(row['steps_per_seed'])} | {_f(row['minutes'])} |")
        lines.append("")
    sel = data.get("selection", {})
    if sel.get("rows"):
        lines += [
            "| archive size l | selection ms (median) | min ms | share of an AntWall iteration |",
            "|---|---|---|---|",
        ]
        for r in sel["rows"]:
            if "seconds" in r:
                lines.append(
                    f"| {r['archive_size']:,} | {_f(r['seconds'] * 1e3)} | {_f(r['min_s'] * 1e3)} | "
                    f"{_f(r.get('share_of_iteration'))} |"
                )
        lines.append("")
    hc = data.get("halfcheetah", {})
    if hc.get("rows"):
        lines += [
            "| HalfCheetah MJX settings | batch | L | env steps/s | vs Brax default | mean return | return shift |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in hc["rows"]:
            lines.append(
                f"| {r['settings']} | {r['batch']:,} | {r['episode_length']} | {_f(r['steps_per_s'])} | "
                f"{_f(r.get('speedup'))} | {_f(r['mean_return'])} | {_f(r.get('return_shift'))} |"
            )
        lines.append("")
    scale = data.get("scale", {})
    if scale.get("rows"):
        lines += [
            "| n pairs | seeds | batch S·K·2n | ceiling env steps/s | peak memory (XLA) |",
            "|---|---|---|---|---|",
        ]
        for r in scale["rows"]:
            if "steps_per_s" in r:
                lines.append(
                    f"| {r['num_pairs']} | {r['seeds']} | {r['batch']:,} | {_f(r['steps_per_s'])} | "
                    f"{r['memory'].get('peak_estimate_bytes', 0) / 2**20:.4g} MiB |"
                )
        lines.append("")
    mem = data.get("memory", {})
    if mem:
        lines += [
            "Memory: " + "; ".join(f"{k} = {_f(v) if not isinstance(v, dict) else v}" for k, v in mem.items()),
            "",
        ]
    return "\n".join(lines)


# -- main -----------------------------------------------------------------------------------------


def parse(argv: list[str]) -> dict[str, Any]:
    args: dict[str, Any] = {"out": "bench_out", "cpu_smoke": False, "budget_s": 540.0, "sections": SECTIONS}
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--cpu-smoke":
            args["cpu_smoke"] = True
        elif a == "--size":  # e.g. --size iteration_reps=1: one field of Sizes, for a short call
            name, _, value = argv[i + 1].partition("=")
            known = [f.name for f in dataclasses.fields(Sizes)]
            if name not in known:
                raise SystemExit(f"unknown size {name!r}; known: {', '.join(known)}")
            args.setdefault("sizes", {})[name] = ast.literal_eval(value)
            i += 1
        elif a == "--probe-rollouts":  # internal: the flags section's subprocess
            args["probe"] = [int(b) for b in argv[i + 1].split(",")]
            i += 1
        elif a in ("--out", "--budget-s", "--sections"):
            value = argv[i + 1]
            i += 1
            if a == "--out":
                args["out"] = value
            elif a == "--budget-s":
                args["budget_s"] = float(value)
            else:
                unknown = set(value.split(",")) - set(SECTIONS)
                if unknown:
                    raise SystemExit(f"unknown sections {sorted(unknown)}; known: {', '.join(SECTIONS)}")
                args["sections"] = tuple(value.split(","))
        else:
            raise SystemExit(__doc__)
        i += 1
    return args


def versions() -> dict[str, str]:
    out = {"jax": jax.__version__, "python": platform.python_version()}
    for name in ("jaxlib", "brax", "mujoco", "mujoco.mjx", "flax", "optax"):
        try:
            module = __import__(name, fromlist=["_"])
            out[name] = getattr(module, "__version__", "?")
        except Exception:  # noqa: BLE001
            out[name] = "absent"
    return out


def probe_rollouts(batches: list[int], sizes: Sizes) -> None:
    """The bare AntWall rollout at each batch, one JSON line each (run under other XLA flags)."""
    env = make_env("antwall")
    for B in batches:
        r = measure_rollout(env, sizes.hidden, B, sizes.antwall_length, max(1, sizes.rollout_reps - 1))
        r.pop("returns")
        print("PROBE " + json.dumps({k: r[k] for k in ("batch", "steps_per_s", "seconds", "compile_s")}), flush=True)


def run_probe(batches: list[int], flags: str, cpu_smoke: bool, timeout: float) -> list[dict[str, Any]]:
    """:func:`probe_rollouts` in a fresh process with ``flags`` added to XLA_FLAGS."""
    import subprocess

    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip()}
    cmd = [sys.executable, os.path.abspath(__file__), "--probe-rollouts", ",".join(map(str, batches))]
    if cpu_smoke:
        cmd.append("--cpu-smoke")
    rows = lambda out: [json.loads(line[6:]) for line in out.splitlines() if line.startswith("PROBE ")]  # noqa: E731
    try:
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:  # its stdout is bytes even with text=True
        out = e.stdout if isinstance(e.stdout, str) else (e.stdout or b"").decode()
        return rows(out) + [{"error": f"timed out after {timeout:.0f}s"}]
    return rows(done.stdout) + ([{"error": done.stderr[-800:]}] if done.returncode != 0 else [])


def main(argv: list[str]) -> None:
    args = parse(argv)
    sizes = dataclasses.replace(smoke_sizes() if args["cpu_smoke"] else Sizes(), **args.get("sizes", {}))
    if args.get("probe"):
        probe_rollouts(args["probe"], sizes)
        return
    start = time.perf_counter()
    budget = lambda: args["budget_s"] - (time.perf_counter() - start)  # noqa: E731
    device = jax.devices()[0]
    meta = {
        "device": f"{device.platform.upper()} {getattr(device, 'device_kind', '')}",
        "date": datetime.date.today().isoformat(),
        "command": "python " + " ".join(["experiments/bench.py", *argv]),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "sizes": dataclasses.asdict(sizes),
        **versions(),
    }
    report = Report(args["out"], meta)
    print(json.dumps(meta), flush=True)
    wanted = args["sections"]

    def log(section: str, value: Any) -> None:
        print(
            f"[{time.perf_counter() - start:7.1f}s] {section}: {json.dumps(value, default=_jsonable)[:600]}", flush=True
        )

    aw_cfg = Config.paper(
        "antwall",
        num_pairs=sizes.num_pairs,
        generations_per_iteration=sizes.antwall_tprime,
        num_generations=sizes.antwall_tprime * 100,
        archive_size=sizes.antwall_archive,
        episode_length=sizes.antwall_length,
        hidden_sizes=sizes.hidden,
    )
    hc_cfg = Config.paper(
        "halfcheetah_fwdbwd",
        num_pairs=sizes.num_pairs,
        generations_per_iteration=sizes.cheetah_tprime,
        num_generations=sizes.cheetah_tprime * 100,
        archive_size=sizes.cheetah_archive,
        episode_length=sizes.cheetah_length,
        hidden_sizes=sizes.hidden,
    )
    K = sizes.num_selected
    B1 = K * 2 * sizes.num_pairs
    ceiling: dict[str, Any] = {}
    results: dict[str, Any] = {}

    def run(section: str, need_s: float, fn: Callable[[], Any]) -> Any:
        """Runs ``fn`` if the section is wanted and ``need_s`` seconds are left; logs errors."""
        if section not in wanted:
            return None
        if budget() < need_s:
            print(f"skip {section}: {budget():.0f}s left, needs ~{need_s:.0f}s", flush=True)
            return {"skipped": f"time budget ({budget():.0f}s left)"}
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - a failed section must not lose the others
            import traceback

            traceback.print_exc()
            return {"error": f"{type(e).__name__}: {e}"[:2000]}

    # (1) ceiling at the EDO-CS batch, AntWall (bare and through run_episodes)
    def section_ceiling():
        aw = make_env("antwall")
        for name, batch, which in (("antwall_bare", B1, "bare"), ("antwall_run_episodes", B1, "run_episodes")):
            r = measure_rollout(aw, sizes.hidden, batch, sizes.antwall_length, sizes.rollout_reps, which)
            r["env"] = "antwall"
            r.pop("returns")
            ceiling[name] = r
            log(name, r)
            report.put("ceiling", ceiling)
        return ceiling

    run("ceiling", 40, section_ceiling)

    # (2) EDO-CS whole iterations, AntWall
    def section_edocs_antwall():
        r = measure_training(aw_cfg, 1, sizes.iteration_reps)
        if "antwall_bare" in ceiling:
            r["ceiling_steps_per_s"] = ceiling["antwall_bare"]["steps_per_s"]
            r["ceiling_ratio"] = r["steps_per_s"] / r["ceiling_steps_per_s"]
        results["antwall"] = r
        log("edocs antwall", r)
        report.put("edocs", results)

    run("edocs", 90, section_edocs_antwall)

    # (3) peer: Brax ES against vanilla_es
    peer: dict[str, Any] = {}

    def section_peer():
        brax = measure_brax_es(
            "antwall", sizes.num_pairs, sizes.antwall_length, sizes.brax_generations, sizes.hidden, aw_cfg
        )
        peer["brax_es"] = brax
        log("brax_es", brax)
        report.put("peer", peer)
        ours = measure_training(aw_cfg.replace(algo="vanilla_es"), 1, sizes.iteration_reps)
        peer["vanilla_es"] = ours
        peer["ratio"] = ours["training_steps_per_s"] / brax["training_sps"]
        log("vanilla_es", ours)
        report.put("peer", peer)

    run("peer", 100, section_peer)

    # (4) S seeds vmapped, and the paper budget
    seeds_out: dict[str, Any] = {}

    def section_seeds():
        S = sizes.seeds
        bare = measure_rollout(make_env("antwall"), sizes.hidden, S * B1, sizes.antwall_length, sizes.rollout_reps)
        bare.pop("returns")
        bare["env"] = "antwall"
        ceiling[f"antwall_bare_{S}seeds"] = bare
        report.put("ceiling", ceiling)
        r = measure_training(aw_cfg, S, sizes.iteration_reps)
        r["ceiling_steps_per_s"] = bare["steps_per_s"]
        r["ceiling_ratio"] = r["steps_per_s"] / bare["steps_per_s"]
        seeds_out[f"antwall_{S}seeds"] = r
        log("seeds", r)
        seeds_out["budget"] = paper_budget(r, peer.get("brax_es"), sizes)
        report.put("seeds", seeds_out)

    run("seeds", 120, section_seeds)

    # (5) selection
    def section_selection():
        rows = measure_selection(aw_cfg, sizes.selection_sizes, sizes.selection_reps, budget)
        iteration_s = results.get("antwall", {}).get("iteration_s")
        for r in rows:
            if "seconds" in r and iteration_s:
                r["share_of_iteration"] = r["seconds"] / iteration_s
        log("selection", rows)
        report.put("selection", {"rows": rows, "antwall_iteration_s": iteration_s})

    run("selection", 30, section_selection)

    # XLA flags: the bare rollout at the evaluation's, the peer's and EDO-CS's batch with
    # while loops captured as CUDA graphs, against the same batches under the default flags
    flags_out: dict[str, Any] = {"flags": COMMAND_BUFFER_FLAGS}

    def section_flags():
        batches = [K, 2 * sizes.num_pairs, B1]
        flags_out["rows"] = run_probe(batches, COMMAND_BUFFER_FLAGS, args["cpu_smoke"], max(budget() - 5, 10))
        log("flags", flags_out)
        report.put("flags", flags_out)

    run("flags", 60, section_flags)

    # (2b) + HalfCheetah: ceiling at Brax's and at the Ant's MJX settings, then EDO-CS iterations
    hc: dict[str, Any] = {"rows": []}

    def section_halfcheetah():
        base = None
        for label, solver in (
            ("Brax default (Newton, 4 iterations, 50 line search, Euler damping)", None),
            ("Ant's (Newton, 1 iteration, 4 line search, no Euler damping)", ant_solver()),
        ):
            r = measure_rollout(
                make_env("halfcheetah_fwdbwd", solver), sizes.hidden, B1, sizes.cheetah_length, sizes.rollout_reps
            )
            r["settings"] = label
            returns = r.pop("returns")
            if base is None:
                base = (r, returns)
                ceiling["halfcheetah_bare"] = {**r, "env": "halfcheetah_fwdbwd"}
            else:
                r["speedup"] = r["steps_per_s"] / base[0]["steps_per_s"]
                r["return_shift"] = float(np.nanmean(np.abs(returns - base[1])) / (np.nanmean(np.abs(base[1])) + 1e-9))
            hc["rows"].append(r)
            log("halfcheetah " + label, r)
            report.put("halfcheetah", hc)
            report.put("ceiling", ceiling)
        if budget() > 100:
            r = measure_training(hc_cfg, 1, sizes.cheetah_iteration_reps)
            r["ceiling_steps_per_s"] = ceiling["halfcheetah_bare"]["steps_per_s"]
            r["ceiling_ratio"] = r["steps_per_s"] / r["ceiling_steps_per_s"]
            results["halfcheetah_fwdbwd"] = r
            log("edocs halfcheetah", r)
            report.put("edocs", results)

    run("halfcheetah", 60, section_halfcheetah)

    # (8) scale: ceiling throughput against batch
    scale: dict[str, Any] = {"rows": []}

    def section_scale():
        aw = make_env("antwall")
        known = {r["batch"]: r for r in ceiling.values() if r.get("env") == "antwall" and r.get("which") == "bare"}
        fields = ("steps_per_s", "seconds", "compile_s", "memory")

        def add(row: dict[str, Any]) -> None:
            B = row["batch"]
            if B in known:
                row.update({k: known[B][k] for k in fields})
            elif budget() < 25 + B * sizes.antwall_length / 2e6 * (sizes.rollout_reps + 1):
                row["skipped"] = "time budget"
            else:
                r = measure_rollout(aw, sizes.hidden, B, sizes.antwall_length, max(1, sizes.rollout_reps - 1))
                row.update({k: r[k] for k in fields})
            scale["rows"].append(row)
            log("scale", row)
            report.put("scale", scale)

        # Small batches first: the K offspring's evaluation (B = K) and the peer's 2n rollouts
        # (B = 200) show whether a step costs latency rather than throughput there.
        for B in (K, 2 * sizes.num_pairs):
            add({"num_pairs": None, "seeds": 1, "batch": B})
        for S in sizes.scale_seeds:
            for n in sizes.scale_pairs:
                add({"num_pairs": n, "seeds": S, "batch": S * K * 2 * n})

    run("scale", 30, section_scale)

    # (7) memory: bytes per env and the largest K·n predicted to fit
    def section_memory():
        mem = memory_fit(
            scale["rows"], [r for r in (results.get("antwall"), seeds_out.get(f"antwall_{sizes.seeds}seeds")) if r], K
        )
        if sizes.memory_check and mem.get("predicted_max_pairs") and budget() > 60:
            n = int(mem["predicted_max_pairs"] * 0.8)
            try:
                ctx, algorithm = build(aw_cfg.replace(num_pairs=n, log_every=1, quiet=True))
                shape = jax.eval_shape(lambda key: warm_up(ctx, algorithm, key), jax.random.key(0))
                t0 = time.perf_counter()
                compiled = jax.jit(make_chunk(ctx, algorithm), donate_argnums=(0,)).lower(shape).compile()
                mem["check_pairs"] = n
                mem["check_compile_s"] = time.perf_counter() - t0
                mem["check_peak_estimate_bytes"] = memory_of(compiled).get("peak_estimate_bytes")
            except Exception as e:  # noqa: BLE001
                mem["check_error"] = f"{type(e).__name__}: {e}"[:500]
        mem["device_memory"] = device_memory()
        log("memory", mem)
        report.put("memory", mem)

    run("memory", 5, section_memory)
    meta["total_s"] = time.perf_counter() - start
    report.write()
    print(markdown(report.data), flush=True)


def paper_budget(seeds_run: dict[str, Any], brax: dict[str, Any] | None, sizes: Sizes) -> list[dict[str, Any]]:
    """Wall time of the paper's AntWall budget, extrapolated from measured iterations."""
    S = seeds_run["seeds"]
    per_seed = sizes.paper_generations * sizes.paper_rollouts * sizes.paper_length  # 240M
    fixed = seeds_run["to_first_iteration_s"] - seeds_run["first_iteration_s"]
    rows = []
    # EDO-CS at the paper's per-seed budget (240M env steps: T = 3000 generations in all,
    # 60 iterations of K = 5, T' = 10; Config.paper("antwall"))
    iterations = per_seed / (seeds_run["expected_steps_per_iteration"] / S)
    rows.append(
        {
            "what": f"EDO-CS, {S} seeds vmapped, {per_seed / 1e6:.0f}M steps/seed ({iterations:.0f} iterations)",
            "steps_per_seed": per_seed,
            "minutes": (fixed + iterations * seeds_run["iteration_s"]) / 60,
        }
    )
    if brax and "generation_s" in brax:
        generations = per_seed / (brax["num_envs"] * brax["episode_length"])
        one = brax["compile_estimate_s"] + generations * brax["generation_s"]
        rows.append(
            {
                "what": f"Brax ES, {S} runs one after another (population {brax['population_size']})",
                "steps_per_seed": per_seed,
                "minutes": S * one / 60,
            }
        )
        rows.append(
            {
                "what": "speed-up, 240M steps/seed",
                "steps_per_seed": per_seed,
                "minutes": rows[1]["minutes"] / rows[0]["minutes"],
            }
        )
    return rows


def memory_fit(scale_rows: list[dict[str, Any]], train_rows: list[dict[str, Any]], K: int) -> dict[str, Any]:
    """Bytes per env from the compiled programs' memory analysis, and the largest K·n that fits."""
    out: dict[str, Any] = {}
    points = [
        (r["batch"], r["memory"].get("peak_estimate_bytes"))
        for r in scale_rows
        if r.get("memory", {}).get("peak_estimate_bytes")
    ]
    if len(points) >= 2:
        b, m = np.asarray(points, float).T
        slope, intercept = np.polyfit(b, m, 1)
        out["rollout_bytes_per_env"] = float(slope)
    train = [
        (r["batch"], r["memory_chunk"].get("peak_estimate_bytes"))
        for r in train_rows
        if r.get("memory_chunk", {}).get("peak_estimate_bytes")
    ]
    limit = device_memory().get("bytes_limit")
    if len(train) >= 2:
        b, m = np.asarray(train, float).T
        slope, intercept = np.polyfit(b, m, 1)
        out["iteration_bytes_per_env"] = float(slope)
        out["iteration_fixed_bytes"] = float(intercept)
    elif train and "rollout_bytes_per_env" in out:
        slope, intercept = out["rollout_bytes_per_env"], train[0][1] - out["rollout_bytes_per_env"] * train[0][0]
    else:
        return out
    if limit:
        out["bytes_limit"] = limit
        max_batch = (0.9 * limit - max(intercept, 0)) / slope
        out["predicted_max_batch"] = float(max_batch)
        out["predicted_max_pairs"] = float(max_batch / (2 * K))
        out["predicted_max_K_times_n"] = float(max_batch / 2)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
