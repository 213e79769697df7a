"""How much of a run's loop the device spends computing: the host loop's overhead, measured.

    .venv/bin/python experiments/bench/bench_host_loop.py --out experiments/results/host_loop_cpu.json [--label after]

One EDO-CS run of the point maze, 100 iterations, run by ``edocs_jax.train`` with a checkpoint
after every chunk (the command line's default saves every chunk as well), at two chunk lengths
(``log_every`` 10 and 2). For each:

- ``loop_s``: the run's own ``timings["loop_s"]``, from its first chunk's dispatch to the end of
  the host's work after the last chunk (checkpoints, JSONL, progress);
- ``chunks_alone_s``: the same compiled chunk run back to back on the same state, as many times,
  with nothing on the host between them (the device's time for the loop, at best);
- ``compute_share``: ``chunks_alone_s / loop_s``, the share of the loop's wall time the device
  computes; what is left is the host's work that the device waited for;
- ``host_gap_s`` where the trainer records it: the host's time between a chunk's end and the
  next chunk's dispatch; ``dispatch_s``: the time inside the chunk calls (near 0 where a call
  returns at once; on the H100 most of the loop, since a call there returns only once its chunk
  is about done, and the host's work after it does not overlap the device).

Each setting runs ``--repeats`` times (the median is kept, the raw figures too). On the CPU
the host's work and XLA's threads share the same cores, and ``chunks_alone_s`` measured on a
busy machine is noise (it can exceed ``loop_s``); the figure that stays readable there is the
host's time on the loop's path: ``host_gap_s`` for a loop that overlaps the device, and at least
``checkpoint_s`` for one that saves between chunks (the code before the overlap, run with this
script copied into its checkout under another ``--label``). Run the same command on a GPU for
the device's share of the loop.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import edocs_jax  # noqa: E402
from edocs_jax import Config  # noqa: E402
from edocs_jax.loop import warm_up  # noqa: E402
from edocs_jax.program import build, make_chunk  # noqa: E402

ITERATIONS = 100


def config_of(log_every: int, folder: str) -> Config:
    """The point maze's EDO-CS run of 100 iterations, saving after every chunk."""
    base = Config(env="point_maze", quiet=True)
    generations = ITERATIONS * base.generations_per_iteration * base.num_selected
    return base.replace(
        num_generations=generations,
        log_every=log_every,
        checkpoint_dir=folder,
        checkpoint_every=log_every,
        metrics_path=f"{folder}/metrics.jsonl",
    )


def chunks_alone_s(config: Config) -> float:
    """Seconds for the run's compiled chunk, back to back, as many times as the run has chunks."""
    ctx, algorithm = build(config.replace(checkpoint_dir=None, metrics_path=None))
    state = jax.jit(lambda key: warm_up(ctx, algorithm, key))(jax.random.key(config.seed))
    chunk = jax.jit(make_chunk(ctx, algorithm))
    jax.block_until_ready(chunk(state))  # compiled, and run once
    start = time.perf_counter()
    for _ in range(-(-ITERATIONS // config.log_every)):
        state, metrics = chunk(state)
    jax.block_until_ready((state, metrics))
    return time.perf_counter() - start


def measure(log_every: int, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as folder:
            config = config_of(log_every, folder)
            timings = edocs_jax.train(config).timings
        alone = chunks_alone_s(config)
        runs.append({
            "loop_s": timings["loop_s"],
            "chunks_alone_s": alone,
            "compute_share": alone / timings["loop_s"],
            "checkpoint_s": timings.get("checkpoint_s"),
            "host_gap_s": timings.get("host_gap_s"),
            "dispatch_s": timings.get("dispatch_s"),
        })
    median = {k: statistics.median(r[k] for r in runs) for k in ("loop_s", "chunks_alone_s", "compute_share")}
    return {"log_every": log_every, "chunks": -(-ITERATIONS // log_every), **median, "runs": runs}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python experiments/bench/bench_host_loop.py",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="the JSON file to write (a label's entry is replaced)")
    parser.add_argument("--label", default="current", help="this code's entry in the file (default current)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each setting (default 3)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats} is invalid: at least 1")
    out = json.loads(args.out.read_text()) if args.out.exists() else {}
    out[args.label] = {
        "meta": {
            "date": datetime.date.today().isoformat(),
            "backend": jax.default_backend(),
            "device": str(jax.devices()[0].device_kind),
            "cpus": os.cpu_count(),
            "jax": jax.__version__,
            "iterations": ITERATIONS,
            "env": "point_maze",
            "algo": "edocs",
        },
        "settings": [measure(every, args.repeats) for every in (10, 2)],
    }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for setting in out[args.label]["settings"]:
        print(f"{args.label}: log_every {setting['log_every']}: loop {setting['loop_s']:.2f} s, "
              f"chunks alone {setting['chunks_alone_s']:.2f} s, compute share {setting['compute_share']:.3f}")


if __name__ == "__main__":
    main()
