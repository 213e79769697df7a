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

Checkpoints (``Config.checkpoint_dir``) hold the stacked state of all seeds and their
metrics, with the seeds in the run's signature, so ``train_seeds(..., resume=True)``
continues a run of the same config and seeds (bit for bit on CPU) and refuses any other.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax import checkpoint as checkpoint_lib
from edocs_jax.archive import Archive
from edocs_jax.config import Config
from edocs_jax.loop import LoopState, warm_up
from edocs_jax.selection import get, num_iterations
from edocs_jax.train import (
    TrainResult,
    build,
    check_resume,
    make_chunk,
    restore_run,
    save_if_due,
    start_run,
)


@dataclasses.dataclass
class SeedsResult:
    """Results of :func:`train_seeds`, every array with a leading axis over ``seeds``.

    ``metrics``: a dict of arrays (S, iterations, ...); ``archive``: the final archives
    (NumPy, stacked); ``state``: the final loop states (device arrays, stacked);
    ``config``: the resolved config (its ``seed`` is the first seed's, its ``log_every``
    the chunk length used); ``timings``: warm-up, compile, loop and checkpoint seconds for
    the whole batch.
    """

    seeds: tuple[int, ...]
    metrics: dict[str, np.ndarray]
    archive: Archive
    state: LoopState
    config: Config
    timings: dict[str, float]
    resumed_from: int | None = None  # the checkpoint's iteration, when resumed
    finished: bool = True  # False when ``on_chunk`` stopped the run before its budget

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
            resumed_from=self.resumed_from,
        )


def chunk_length(iterations: int, log_every: int) -> int:
    """The largest divisor of ``iterations`` that is at most ``log_every``."""
    return max(d for d in range(1, max(min(log_every, iterations), 1) + 1) if iterations % d == 0)


def seeds_signature(ctx: Any, seeds: Sequence[int]) -> dict[str, Any]:
    """:func:`~edocs_jax.checkpoint.run_signature` of a :func:`train_seeds` run: the seeds too."""
    signature = checkpoint_lib.run_signature(ctx)
    signature["run"]["seeds"] = list(seeds)
    return signature


def train_seeds(
    config: Config,
    seeds: Sequence[int],
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
) -> SeedsResult:
    """Runs ``config`` once per seed of ``seeds`` (``config.seed`` is ignored), vmapped.

    With ``config.checkpoint_dir`` set, the stacked loop state of all seeds and their
    metrics are saved every ``checkpoint_every`` iterations and at the end, as
    :func:`edocs_jax.train` does for one seed; ``resume`` (True, "auto" or False, as
    there) continues from the latest checkpoint, which must be of the same config and
    the same seeds.

    ``on_chunk(done, state)``, if given, is called after every compiled chunk with the
    iterations done so far and the stacked loop state; when it returns True the run stops
    there, a checkpoint is saved (with ``checkpoint_dir``), and the result holds the
    iterations done (``finished`` False): how a caller with a wall-clock budget stops a
    run that a later call resumes.
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_seeds needs at least one seed")
    check_resume(config, resume)
    started = time.perf_counter()
    iterations = num_iterations(get(config.algo), config)
    config = config.replace(seed=seeds[0], log_every=chunk_length(iterations, config.log_every))
    ctx, algorithm = build(config, env, num_seeds=len(seeds))
    timings: dict[str, float] = {"build_s": time.perf_counter() - started}
    # Exactly the keys train() makes from each seed.
    keys = jax.random.wrap_key_data(jnp.stack([jax.random.key_data(jax.random.key(s)) for s in seeds]))
    warm_fn = jax.jit(jax.vmap(lambda key: warm_up(ctx, algorithm, key)))
    chunk_fn = jax.vmap(make_chunk(ctx, algorithm))
    store = None if config.checkpoint_dir is None else checkpoint_lib.Checkpointer(
        config.checkpoint_dir, config.checkpoint_keep
    )
    try:
        signature = None if store is None else seeds_signature(ctx, seeds)
        restored = restore_run(
            store, signature, resume, keys, lambda: jax.eval_shape(warm_fn, keys), chunk_fn, timings, seeds_axis=True
        )
        state, history, compiling = start_run(ctx, warm_fn, chunk_fn, keys, restored, timings)
        chunk = compiling.result()
        timings["to_compiled_loop_s"] = time.perf_counter() - started  # from build, as train() counts it
        done = last_saved = int(state.iteration[0])
        start = time.perf_counter()
        stop = False
        while done < ctx.num_iterations and not stop:
            state, metrics = chunk(state)
            metrics = jax.device_get(metrics)
            kept = int(state.iteration[0]) - done  # rows past the budget were skipped
            done += kept
            # history rows are iterations, each (S, ...): the layout the checkpoint stores
            history.extend({k: np.swapaxes(v[:, :kept], 0, 1) for k, v in metrics.items()})
            timings.setdefault("first_chunk_s", time.perf_counter() - start)
            stop = on_chunk is not None and bool(on_chunk(done, state)) and done < ctx.num_iterations
            # A stop saves as the end of the run does, so that a resume loses nothing.
            last_saved = save_if_due(
                store, config, signature, last_saved, done, done if stop else ctx.num_iterations, state, history,
                timings,
            )
        timings["loop_s"] = time.perf_counter() - start
    finally:
        if store is not None:
            store.close()
    return SeedsResult(
        seeds=seeds,
        metrics={k: np.swapaxes(v, 0, 1).copy() for k, v in history.rows().items()},
        archive=jax.device_get(state.archive),
        state=state,
        config=ctx.config,
        timings=timings,
        resumed_from=None if restored is None else restored.step,
        finished=done == ctx.num_iterations,
    )


__all__ = ["SeedsResult", "train_seeds"]
