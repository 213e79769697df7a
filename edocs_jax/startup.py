"""Everything before a run's host loop: :func:`prepare`.

:func:`prepare` builds the program of a :class:`~edocs_jax.batch.RunBatch`
(:mod:`edocs_jax.program`), opens the checkpoint folder and the TensorBoard stream, restores
the latest checkpoint (:func:`restore_run`) or warms up while the loop's program compiles in
a second thread (:func:`start_run`, :func:`compile_in_background`), and hands the loop
(:func:`edocs_jax.driver.run_loop`) a :class:`Prepared` run. :func:`edocs_jax.driver.drive`
runs it on a thread of its own, so that a signal stops a run at once while it compiles.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
from collections.abc import Callable
from typing import Any, Literal

import jax

from edocs_jax import checkpoint as checkpoint_lib
from edocs_jax import distributed
from edocs_jax import sharding as sharding_lib
from edocs_jax.batch import RunBatch
from edocs_jax.config import Config
from edocs_jax.loop import warm_up
from edocs_jax.metrics import MetricsHistory
from edocs_jax.program import build, make_chunk
from edocs_jax.state import Context, LoopState, RunInputs


def check_resume(config: Config, resume: bool | str) -> None:
    """Refuses a ``resume`` other than True, False and "auto", and a resume without a checkpoint folder."""
    if resume not in (True, False, "auto"):
        raise ValueError(f"resume = {resume!r} is invalid: must be True, False or 'auto'")
    if resume and config.checkpoint_dir is None:
        raise ValueError("resume needs Config.checkpoint_dir: the folder whose latest checkpoint the run resumes")


def restore_run(
    store: checkpoint_lib.Checkpointer | None,
    signature: dict | None,
    resume: bool | str,
    batch: RunBatch,
    inputs: RunInputs,
    abstract_state: Callable[[], Any],
    chunk_fn: Callable,
    timings: dict[str, float],
) -> checkpoint_lib.Restored | None:
    """The checkpoint a run continues from (see :func:`edocs_jax.train`'s ``resume``).

    Args:
      store: the run's checkpoint folder, or None for a run without one.
      signature: the run's signature (:meth:`RunBatch.signature`), which the checkpoint's must equal.
      resume: True, False or "auto".
      batch: the run's batch, whose metrics rows the checkpoint holds.
      inputs: the batch's warm-up inputs, whose keys' implementation the checkpoint's must be.
      abstract_state: returns the shapes of the loop state; called only to restore.
      chunk_fn: the loop's chunk, whose metrics give the rows' shapes.
      timings: gets ``restore_s``.

    Returns:
      The restored state and metrics, or None for a fresh run.
    """
    if store is None:
        return None
    existing = store.steps()
    if not resume:
        if existing:
            raise checkpoint_lib.CheckpointError(
                f"Config.checkpoint_dir {store.directory} already holds checkpoints (iterations {existing}); "
                "pass resume=True to continue that run, or choose an empty checkpoint_dir"
            )
        return None
    if resume == "auto" and not existing:
        return None
    start = time.perf_counter()
    step, meta = store.check(signature, str(jax.random.key_impl(inputs.key)))  # before tracing anything
    abstract = abstract_state()
    metrics = jax.eval_shape(chunk_fn, abstract)[1]
    rows = {k: jax.ShapeDtypeStruct(batch.row_shape(s.shape), s.dtype) for k, s in metrics.items()}
    restored = store.restore(abstract, rows, step, meta)
    timings["restore_s"] = time.perf_counter() - start
    return restored


def start_run(
    ctx: Context,
    warm_fn: Callable,
    chunk_fn: Callable,
    inputs: RunInputs,
    restored: checkpoint_lib.Restored | None,
    timings: dict[str, float],
) -> tuple[LoopState, MetricsHistory, concurrent.futures.Future]:
    """The loop state to start from, its metrics so far, and the loop's program compiling.

    A fresh run compiles the loop's program in a second thread while the warm-up compiles
    and runs: XLA compiles outside the GIL, and the two are independent programs (the loop
    needs only the warm-up's output shapes), so the seconds to the first iteration fall
    from warm-up + loop compile towards the larger of the two.

    Args:
      ctx: the run's context (its mesh places the state).
      warm_fn: the jitted warm-up of the batch, a function of ``inputs``.
      chunk_fn: the loop's chunk.
      inputs: the batch's warm-up inputs.
      restored: the checkpoint to continue from (:func:`restore_run`), or None to warm up.
      timings: gets ``warm_up_s`` for a fresh run.

    Returns:
      The state (placed on ``ctx.mesh``), the metrics history, and a future of the compiled chunk.
    """
    if restored is None:
        start = time.perf_counter()
        warm = warm_fn.lower(inputs)
        compiling = compile_in_background(ctx, chunk_fn, warm.out_info)
        state = jax.block_until_ready(warm.compile()(inputs))
        timings["warm_up_s"] = time.perf_counter() - start
        history = MetricsHistory(ctx.num_iterations)
    else:
        state, history = restored.state, MetricsHistory(ctx.num_iterations, restored.metrics)
        compiling = compile_in_background(ctx, chunk_fn, jax.eval_shape(lambda s: s, state))
    return sharding_lib.place(ctx.mesh, state), history, compiling


def compile_in_background(ctx: Context, chunk_fn: Callable, abstract_state: Any) -> concurrent.futures.Future:
    """Compiles the loop's chunk on a thread of its own, its state donated (:func:`donated`).

    Args:
      ctx: the run's context; the state is placed replicated on ``ctx.mesh``
        (:func:`edocs_jax.sharding.place`).
      chunk_fn: the loop's chunk.
      abstract_state: the shapes of the states it will take.

    Returns:
      A future of the compiled chunk.
    """
    if ctx.mesh is not None:  # the state is placed replicated on the mesh before the loop
        sharding = sharding_lib.replicated_sharding(ctx.mesh)
        abstract_state = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding, weak_type=s.weak_type), abstract_state
        )
    compile_ = lambda: jax.jit(chunk_fn, donate_argnums=donated()).lower(abstract_state).compile()  # noqa: E731
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="edocs-compile")
    future = pool.submit(compile_)
    pool.shutdown(wait=False)
    return future


def donated() -> tuple[int, ...]:
    """The chunk's donated arguments: the loop state, on accelerators only."""
    # Donating lets XLA update the state in place; the CPU backend ignores donation with a warning.
    return () if jax.default_backend() == "cpu" else (0,)


@dataclasses.dataclass
class Prepared:
    """A run ready for its loop (:func:`prepare`): the resolved context, the batch, the
    checkpoint store and signature, the state to start from and its metrics so far, the
    compiled chunk, the opened sinks, the timings so far."""

    ctx: Context
    batch: RunBatch
    store: checkpoint_lib.Checkpointer | None
    signature: dict | None
    restored: checkpoint_lib.Restored | None
    state: LoopState
    history: MetricsHistory
    chunk: Callable
    sinks: list[Any]
    timings: dict[str, float]

    def close(self) -> None:
        """Closes the run's sinks and its checkpoint store."""
        _close(self.sinks, self.store)


def _close(sinks: list[Any], store: checkpoint_lib.Checkpointer | None) -> None:
    """Closes a run's sinks and its checkpoint store."""
    for sink in sinks:
        sink.close()
    if store is not None:
        store.close()


def prepare(
    config: Config, env: Any, resume: bool | Literal["auto"], batch: RunBatch, started: float
) -> Prepared:
    """Builds a batch's program and opens its run: restored, or warmed up, with its chunk compiled.

    Args:
      config: the run's config; its ``seed`` is replaced by the batch's first seed.
      env: an env object replacing ``config.env``'s, or None.
      resume: True, False or "auto" (:func:`restore_run`).
      batch: the runs of the program.
      started: the ``time.perf_counter()`` the timings count from.

    Returns:
      The :class:`Prepared` run; its TensorBoard sink is open, its JSONL stream is not yet.
    """
    if resume is True and config.checkpoint_dir is not None and not checkpoint_lib.steps(config.checkpoint_dir):
        raise checkpoint_lib.no_checkpoint_error(config.checkpoint_dir)  # before building, and making the folder
    ctx, algorithm = build(config.replace(seed=batch.seeds[0]), env, num_seeds=batch.size)
    config = ctx.config
    timings: dict[str, float] = {"build_s": time.perf_counter() - started}
    inputs = batch.inputs(ctx, algorithm)
    warm_fn = jax.jit(batch.vmap(lambda member: warm_up(ctx, algorithm, member)))
    chunk_fn = make_chunk(ctx, algorithm, batched=batch.stacked)
    store = None if config.checkpoint_dir is None else checkpoint_lib.Checkpointer(
        config.checkpoint_dir, config.checkpoint_keep
    )
    sinks: list[Any] = []
    try:
        # In a run of several processes only process 0 writes the metrics and shows progress.
        if config.tensorboard_dir is not None and distributed.is_writer():  # a missing package fails before compiling
            sinks.append(batch.tensorboard_sink(config.tensorboard_dir))
        signature = None if store is None else batch.signature(ctx)
        abstract_state = lambda: jax.eval_shape(warm_fn, inputs)  # noqa: E731
        restored = restore_run(store, signature, resume, batch, inputs, abstract_state, chunk_fn, timings)
        state, history, compiling = start_run(ctx, warm_fn, chunk_fn, inputs, restored, timings)
        chunk = compiling.result()
    except BaseException:
        _close(sinks, store)
        raise
    timings["to_compiled_loop_s"] = time.perf_counter() - started
    return Prepared(ctx, batch, store, signature, restored, state, history, chunk, sinks, timings)


__all__ = ["Prepared", "check_resume", "compile_in_background", "prepare", "restore_run", "start_run"]
