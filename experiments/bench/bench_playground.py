"""MuJoCo Playground tasks: our rollouts and EDO-CS iterations beside Playground's own PPO rollout.

    PYTHONPATH=$PWD python experiments/bench/bench_playground.py --out $OUT [--cpu-smoke]
        [--size "envs=('CheetahRun',)" --size batch=2048 ...]

For each env of ``--size envs`` (Playground names; the DeepMind Control Suite ones load without
network), on the same env object (``edocs_jax.envs.make("playground/<Name>")``, its
``unwrapped`` Playground env, MJX-JAX physics) and the same batch of envs, side by side in one
process:

- ``playground_ppo``: the rollout of Playground's own PPO training: its env wrapped by
  ``mujoco_playground.wrapper.wrap_for_brax_training`` (episode and auto-reset wrappers, vmapped),
  unrolled by ``brax.training.acting.generate_unroll`` with the stochastic policy of
  ``brax.training.agents.ppo.networks`` (one parameter set for every env, as PPO acts), for one
  episode's steps;
- ``ours_bare``: our rollout of the same envs through the task's edocs contract, one random MLP
  policy per env (as an ES generation evaluates its perturbations), nothing around it
  (``bench_measures.bare_rollout``);
- ``ours_edocs``: whole EDO-CS iterations on the task (``measure.time_iterations``: rollouts of
  the T' generations, the offspring's evaluation, the archive, the selection), live env steps
  per second, with the batch of 2·n·K envs set to ``batch``.

Env steps per second are episode steps over wall time (compile excluded; the median of
``reps`` calls). Both rollouts step the same physics; what differs is around it: PPO's
auto-reset and transition records against our per-env parameters and observation
normalisation. The JSON and Markdown under ``--out`` are rewritten after every measurement.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from edocs_jax import Config, envs  # noqa: E402
from experiments.bench import bench_measures, measure  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Sizes:
    envs: tuple[str, ...] = ("CheetahRun", "SwimmerSwimmer6", "HumanoidWalk")
    batch: int = 2048  # Playground's PPO num_envs of the DM Control Suite; 2·n·K for ours
    episode_length: int = 1000  # the DM Control Suite's
    hidden: tuple[int, ...] = (32, 32, 32, 32)  # Playground's PPO policy for these envs
    reps: int = 3
    iterations: int = 2  # EDO-CS iterations timed after the compiling one
    generations_per_iteration: int = 2


SMOKE = Sizes(envs=("PointMass",), batch=8, episode_length=20, hidden=(8,), reps=2, iterations=2,
              generations_per_iteration=1)


def playground_ppo_rollout(task: Any, sizes: Sizes) -> dict[str, Any]:
    """Env steps/s of Playground's PPO rollout of ``task``'s env: ``batch`` envs, one episode."""
    from brax.training import acting
    from brax.training.agents.ppo import networks as ppo_networks
    from mujoco_playground import wrapper

    env = wrapper.wrap_for_brax_training(task.unwrapped, episode_length=sizes.episode_length, action_repeat=1)
    obs_size = task.unwrapped.observation_size
    networks = ppo_networks.make_ppo_networks(obs_size, task.unwrapped.action_size,
                                              policy_hidden_layer_sizes=sizes.hidden)
    key_policy, key_value = jax.random.split(jax.random.key(0))
    params = (
        (),  # identity observation preprocessing: no normaliser parameters
        networks.policy_network.init(key_policy),
        networks.value_network.init(key_value),
    )
    policy = ppo_networks.make_inference_fn(networks)(params)

    def unroll(keys: jax.Array, key: jax.Array) -> jax.Array:
        state = env.reset(keys)
        final, data = acting.generate_unroll(env, state, policy, key, sizes.episode_length)
        return jnp.sum(data.reward, axis=0)

    # Brax's training wrappers take raw uint32 keys (their episode counters are shaped from them).
    keys, key = jax.random.split(jax.random.PRNGKey(2), sizes.batch), jax.random.PRNGKey(3)
    compiled, compile_s, memory = measure.compile_fn(unroll, keys, key)
    returns = measure.block(compiled(keys, key))
    times = measure.timed(lambda: compiled(keys, key), sizes.reps)
    t = measure.median(times)
    return {"which": "playground_ppo", "batch": sizes.batch, "episode_length": sizes.episode_length,
            "compile_s": compile_s, "seconds": t, "times": times,
            "steps_per_s": sizes.batch * sizes.episode_length / t, "memory": memory,
            "mean_return": float(jnp.mean(returns))}


def ours_bare_rollout(task: Any, sizes: Sizes) -> dict[str, Any]:
    row = bench_measures.measure_rollout(task, sizes.hidden, sizes.batch, sizes.episode_length, sizes.reps)
    row.pop("returns")
    return {**row, "which": "ours_bare"}


def ours_edocs_iterations(name: str, sizes: Sizes) -> dict[str, Any]:
    """Whole EDO-CS iterations on ``playground/<name>`` with 2·n·K = ``batch`` envs."""
    num_selected = 4 if sizes.batch >= 16 else 2
    config = Config(env=f"playground/{name}", algo="edocs", num_selected=num_selected,
                    num_pairs=max(1, sizes.batch // (2 * num_selected)), episode_length=sizes.episode_length,
                    hidden_sizes=sizes.hidden, generations_per_iteration=sizes.generations_per_iteration,
                    num_generations=10 * sizes.generations_per_iteration * num_selected, quiet=True)
    row = measure.time_iterations(config, seeds=1, reps=sizes.iterations)
    keep = ("batch", "episode_length", "chunk_compile_s", "iteration_s", "iteration_times", "steps_per_s",
            "training_steps_per_s", "env_steps_per_iteration", "num_params")
    return {"which": "ours_edocs", **{k: row[k] for k in keep}}


def markdown(data: dict[str, Any]) -> str:
    meta = data["meta"]
    lines = [f"Playground tasks, {meta['device']} ({meta['date']}; jax {meta['jax']}, brax {meta['brax']}, "
             f"mujoco {meta['mujoco']})", "",
             "| env | envs | L | Playground PPO rollout, steps/s | ours, bare rollout, steps/s (× PPO) "
             "| ours, EDO-CS iterations, steps/s (× PPO) | compile PPO / ours bare (s) |",
             "|---|---|---|---|---|---|---|"]
    for name, rows in data.get("envs", {}).items():
        if "error" in rows:
            lines.append(f"| {name} | error: {rows['error']} |  |  |  |  |  |")
            continue
        ppo, bare, edocs = rows.get("playground_ppo"), rows.get("ours_bare"), rows.get("ours_edocs")

        def rate(row: dict[str, Any] | None) -> str:
            if row is None:
                return "owed"
            ratio = f" ({row['steps_per_s'] / ppo['steps_per_s']:.2f}×)" if ppo and row is not ppo else ""
            return f"{row['steps_per_s']:.3g}{ratio}"

        compile_s = (f"{ppo['compile_s']:.1f} / {bare['compile_s']:.1f}" if ppo and bare else "")
        first = ppo or bare or {}
        lines.append(f"| {name} | {first.get('batch', '')} | {first.get('episode_length', '')} | {rate(ppo)} | "
                     f"{rate(bare)} | {rate(edocs)} | {compile_s} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="folder for bench_playground.json and .md")
    parser.add_argument("--cpu-smoke", action="store_true", help="tiny sizes (PointMass, 8 envs, 20 steps)")
    parser.add_argument("--size", action="append", default=[], metavar="NAME=VALUE", help="a Sizes field")
    args = parser.parse_args(argv)
    overrides = dict(measure.parse_size(text, Sizes) for text in args.size)
    sizes = measure.choose_sizes(Sizes(), SMOKE, args.cpu_smoke, overrides)
    results = measure.Results(args.out, "bench_playground",
                              measure.run_meta("bench_playground.py", argv or sys.argv[1:], sizes), markdown)
    rows: dict[str, dict[str, Any]] = {}
    for name in sizes.envs:
        rows[name] = {}
        try:
            start = time.perf_counter()
            task = envs.make(f"playground/{name}", config_overrides={"episode_length": sizes.episode_length},
                             verbose=False)
            rows[name]["build_s"] = time.perf_counter() - start
            for key, fn in (("playground_ppo", lambda: playground_ppo_rollout(task, sizes)),
                            ("ours_bare", lambda: ours_bare_rollout(task, sizes)),
                            ("ours_edocs", lambda: ours_edocs_iterations(name, sizes))):
                rows[name][key] = fn()
                print(f"{name} {key}: {rows[name][key]['steps_per_s']:.4g} env steps/s", flush=True)
                results.put("envs", rows)
        except Exception as error:  # noqa: BLE001 - record it and go on with the next env
            rows[name]["error"] = " ".join(f"{type(error).__name__}: {error}".split())[:300]
            print(f"{name}: {rows[name]['error']}", flush=True)
            results.put("envs", rows)
    return results.data


if __name__ == "__main__":
    main()
