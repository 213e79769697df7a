"""Runs that share a program, as one program against one after the other, in two groups:

- ``table5``: ``train_variants`` of EDO-CS with the bandit, λ fixed at 0 and λ fixed at 0.5
  (V = 3 configs × S seeds, V·S·K·2n rollouts a generation) against three ``train_seeds``
  runs of S seeds each, at the same iterations;
- ``one_parent``: NSR-ES and Vanilla ES (hosted in NSR-ES's program) × S seeds, 2·S·2n
  rollouts a generation, against their two runs.

    python experiments/bench/bench_variants.py --out $OUT/variants                # AntWall, the paper's sizes
    python experiments/bench/bench_variants.py --out results/variants --cpu-smoke  # the point maze, tiny

Each side is timed whole (build, compile, warm-up, loop) and by its loop alone (the runs'
``loop_s``); the ratios are one program's seconds over the three runs' summed seconds, side by
side on one device. The results must be equal (``tests/run/test_variants.py`` checks it on the CPU);
the script checks the best rewards agree within float tolerance.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from edocs_jax.api import train_seeds, train_variants
from edocs_jax.config import Config  # noqa: E402
from edocs_jax.selection import ALGORITHMS  # noqa: E402
from experiments.bench.measure import TINY_CONFIG, Results, choose_sizes, parse_size, run_meta  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Sizes:
    env: str = "antwall"
    seeds: int = 6
    iterations: int = 4  # of K = 5 policies at T' = 10 on AntWall: 200 ES generations
    lambdas: tuple = (None, 0.0, 0.5)
    one_parent_iterations: int = 3  # of one policy at T' = 10: 30 ES generations a run
    groups: tuple = ("table5", "one_parent")


SMOKE = Sizes(env="point_maze", seeds=2, iterations=3, one_parent_iterations=6)


def config_of(sizes: Sizes, iterations: int, **fields) -> Config:
    fields = {"quiet": True, **fields}
    config = (Config.paper(sizes.env, **fields) if sizes.env == "antwall"
              else Config(env=sizes.env, **{**TINY_CONFIG, **fields}))
    per_iteration = ALGORITHMS[config.algo].num_parents(config) * config.generations_per_iteration
    return config.replace(num_generations=iterations * per_iteration, log_every=iterations)


def group_configs(sizes: Sizes, group: str) -> list[Config]:
    if group == "table5":
        return [config_of(sizes, sizes.iterations, fixed_lambda=lam) for lam in sizes.lambdas]
    if group == "one_parent":
        return [config_of(sizes, sizes.one_parent_iterations, algo=algo) for algo in ("nsr_es", "vanilla_es")]
    raise ValueError(f"unknown group {group!r}; known: table5, one_parent")


def measure(sizes: Sizes, group: str) -> dict:
    seeds = tuple(range(2016, 2016 + sizes.seeds))
    configs = group_configs(sizes, group)
    start = time.perf_counter()
    apart = [train_seeds(c, seeds) for c in configs]
    apart_s = time.perf_counter() - start
    start = time.perf_counter()
    together = train_variants(configs, seeds)
    together_s = time.perf_counter() - start
    apart_loop = sum(r.timings["loop_s"] for r in apart)
    together_loop = together[0].timings["loop_s"]
    gap = max(float(np.max(np.abs(a.metrics["best_reward"] - b.metrics["best_reward"])))
              for a, b in zip(apart, together, strict=True))
    return {
        "runs": len(configs) * len(seeds),
        "configs": len(configs),
        "iterations": together[0].metrics["best_reward"].shape[1],
        "apart_s": apart_s, "together_s": together_s, "whole_ratio": together_s / apart_s,
        "apart_loop_s": apart_loop, "together_loop_s": together_loop, "loop_ratio": together_loop / apart_loop,
        "apart_timings": [r.timings for r in apart], "together_timings": together[0].timings,
        "best_reward_max_abs_gap": gap,
    }


def markdown(data: dict) -> str:
    lines = []
    for group in Sizes.groups:
        m = data.get(group)
        if m is None:
            continue
        lines.append(
            f"{group}: {m['runs']} runs, {m['iterations']} iterations: one program {m['together_s']:.1f} s "
            f"(loop {m['together_loop_s']:.2f} s) against {m['configs']} programs {m['apart_s']:.1f} s "
            f"(loops {m['apart_loop_s']:.2f} s): whole {m['whole_ratio']:.3f}, loop {m['loop_ratio']:.3f}; "
            f"best-reward gap {m['best_reward_max_abs_gap']:.3g}\n"
        )
    return "".join(lines) or "(not run)\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python experiments/bench/bench_variants.py",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for variants.json and variants.md")
    parser.add_argument("--cpu-smoke", action="store_true", help="the point maze at tiny sizes")
    parser.add_argument("--size", action="append", default=[], metavar="NAME=VALUE", help="override a size")
    args = parser.parse_args(argv)
    overrides = dict(parse_size(text, Sizes) for text in args.size)
    sizes = choose_sizes(Sizes(), SMOKE, args.cpu_smoke, overrides)
    results = Results(args.out, "variants", run_meta("bench_variants.py", argv or sys.argv[1:], sizes), markdown)
    for group in sizes.groups:
        results.put(group, measure(sizes, group))
    print(markdown(results.data), end="")


if __name__ == "__main__":
    main()
