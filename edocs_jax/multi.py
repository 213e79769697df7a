"""Many seeds in one compiled program: ``train_seeds(config, seeds)``.

The run of :func:`edocs_jax.train` is a pure function of its PRNG key, so vmapping it
over keys runs several seeds side by side for the price of one compilation (as
PureJaxRL does): the warm-up (:func:`edocs_jax.loop.warm_up`) and the compiled chunk of
iterations (:func:`edocs_jax.train.make_chunk`) are vmapped over the keys
``jax.random.key(seed)``, the keys ``train`` itself uses. Seed i of the result therefore
equals ``train(config.replace(seed=seeds[i]))`` up to floating-point reassociation in
the batched kernels.

Every seed runs the same number of iterations (the budget is static), so the chunks stay
in step. Under vmap the chunk's ``lax.cond`` that skips iterations past the budget has a
batched predicate and so computes both branches: a skipped iteration would cost a whole
one. The chunk length is therefore the largest divisor of the number of iterations not
above ``config.log_every``, so that no chunk reaches past the budget. Rollouts of all
seeds share one vmap: on an accelerator this widens the batch from K·2n episodes to
seeds·K·2n, which is what fills it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax import sharding as sharding_lib
from edocs_jax.archive import Archive
from edocs_jax.config import Config
from edocs_jax.loop import LoopState, warm_up
from edocs_jax.selection import get, num_iterations
from edocs_jax.train import TrainResult, build, compile_in_background, make_chunk


@dataclasses.dataclass
class SeedsResult:
    """Results of :func:`train_seeds`, every array with a leading axis over ``seeds``.

    ``metrics``: a dict of arrays (S, iterations, ...); ``archive``: the final archives
    (NumPy, stacked); ``state``: the final loop states (device arrays, stacked);
    ``config``: the resolved config (its ``seed`` is the first seed's, its ``log_every``
    the chunk length used); ``timings``:
    warm-up and loop seconds for the whole batch.
    """

    seeds: tuple[int, ...]
    metrics: dict[str, np.ndarray]
    archive: Archive
    state: LoopState
    config: Config
    timings: dict[str, float]

    def __len__(self) -> int:
        return len(self.seeds)

    def run(self, i: int) -> TrainResult:
        """Seed ``seeds[i]``'s run as a :class:`~edocs_jax.train.TrainResult`."""
        pick = lambda x: x[i]  # noqa: E731
        return TrainResult(
            archive=jax.tree.map(pick, self.archive),
            metrics={k: v[i] for k, v in self.metrics.items()},
            state=jax.tree.map(pick, self.state),
            config=self.config.replace(seed=self.seeds[i]),
            timings=dict(self.timings),
        )


def chunk_length(iterations: int, log_every: int) -> int:
    """The largest divisor of ``iterations`` that is at most ``log_every``."""
    return max(d for d in range(1, max(min(log_every, iterations), 1) + 1) if iterations % d == 0)


def train_seeds(config: Config, seeds: Sequence[int], env: Any = None) -> SeedsResult:
    """Runs ``config`` once per seed of ``seeds`` (``config.seed`` is ignored), vmapped."""
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_seeds needs at least one seed")
    iterations = num_iterations(get(config.algo), config)
    config = config.replace(seed=seeds[0], log_every=chunk_length(iterations, config.log_every))
    ctx, algorithm = build(config, env)
    # Exactly the keys train() makes from each seed.
    keys = jax.random.wrap_key_data(jnp.stack([jax.random.key_data(jax.random.key(s)) for s in seeds]))
    timings: dict[str, float] = {}
    start = time.perf_counter()
    # As in train(): the loop compiles in a second thread while the warm-up compiles and runs.
    warm = jax.jit(jax.vmap(lambda key: warm_up(ctx, algorithm, key))).lower(keys)
    compiling = compile_in_background(ctx, jax.vmap(make_chunk(ctx, algorithm)), warm.out_info)
    state = sharding_lib.place(ctx.mesh, warm.compile()(keys))
    jax.block_until_ready(state)
    timings["warm_up_s"] = time.perf_counter() - start
    chunk = compiling.result()
    timings["to_compiled_loop_s"] = time.perf_counter() - start
    rows: list[dict[str, np.ndarray]] = []
    start = time.perf_counter()
    while (before := int(state.iteration[0])) < ctx.num_iterations:
        state, metrics = chunk(state)
        metrics = jax.device_get(metrics)
        kept = int(state.iteration[0]) - before  # rows past the budget were skipped
        rows.append({k: v[:, :kept] for k, v in metrics.items()})
        timings.setdefault("first_chunk_s", time.perf_counter() - start)
    timings["loop_s"] = time.perf_counter() - start
    merged = {k: np.concatenate([r[k] for r in rows], axis=1) for k in rows[0]} if rows else {}
    return SeedsResult(
        seeds=seeds,
        metrics=merged,
        archive=jax.device_get(state.archive),
        state=state,
        config=ctx.config,
        timings=timings,
    )


__all__ = ["SeedsResult", "train_seeds"]
