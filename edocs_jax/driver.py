"""The host loop of every run: :func:`drive`.

One host loop runs every batch of runs (:class:`~edocs_jax.batch.RunBatch`: one plain run,
seeds, or variants × seeds vmapped together); ``edocs_jax.api``'s ``train``,
``train_seeds`` and ``train_variants`` all call it. In order:

1. :func:`edocs_jax.startup.prepare`, on a thread of its own: build the program, open the
   checkpoint folder, restore the latest checkpoint or warm up while the loop's program
   compiles in a second thread;
2. :func:`run_loop`: run the compiled chunks; after each one the host keeps its metrics
   rows, dispatches the next chunk, and only then does its own work while the device
   computes: the checkpoint when due (:func:`save_due`, :func:`save_checkpoint`, of a copy
   of the state), the JSONL and TensorBoard streams, the progress bar;
3. SIGINT (Ctrl-C) and SIGTERM (:class:`~edocs_jax.stopping.StopGuard`): while the run
   prepares, the main thread, which only waits, stops it at once; in the loop they end it
   after the chunk that is running, saved, and raise :class:`RunInterrupted`.

The batch alone knows its axis: the loop asks it for the rows' layout, the iterations done,
the streams and the progress bar's summary.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, Literal

import jax
import numpy as np

from edocs_jax import checkpoint as checkpoint_lib
from edocs_jax import distributed, startup
from edocs_jax.batch import RunBatch
from edocs_jax.config import Config
from edocs_jax.metrics import CompileNotice, MetricsHistory, ProgressBar
from edocs_jax.state import LoopState
from edocs_jax.stopping import RunInterrupted, StopGuard, in_thread

# -- checkpoints -------------------------------------------------------------------------------


def save_due(store: checkpoint_lib.Checkpointer | None, config: Config, last_saved: int, done: int, end: int) -> bool:
    """Whether a chunk ending at iteration ``done`` saves: a multiple of checkpoint_every was
    passed since ``last_saved``, or the run is at its ``end`` (the budget, or a stop)."""
    every = config.checkpoint_every
    return store is not None and (done // every > last_saved // every or done == end)


def save_checkpoint(
    store: checkpoint_lib.Checkpointer,
    signature: dict | None,
    done: int,
    state: LoopState,
    history: MetricsHistory,
    timings: dict[str, float],
) -> int:
    """Saves the checkpoint of iteration ``done`` (timed in ``checkpoint_s``); returns ``done``."""
    saving = time.perf_counter()
    store.save(done, state, history.rows(), signature)
    timings["checkpoint_s"] = timings.get("checkpoint_s", 0.0) + time.perf_counter() - saving
    return done


def _keep(state: LoopState) -> LoopState:
    """``state`` as it is now, for the host to read while the next chunk runs: a copy on the
    device where the chunk takes (donates) its input's buffers, else the state itself."""
    return jax.tree.map(lambda leaf: leaf.copy(), state) if startup.donated() else state


# -- the loop ----------------------------------------------------------------------------------


@dataclasses.dataclass
class Driven:
    """What :func:`drive` returns: the final state, the metrics rows (one row per iteration,
    (runs, ...) each in a stacked batch), the resolved config and the timings."""

    state: LoopState
    metrics: dict[str, np.ndarray]
    config: Config
    timings: dict[str, float]
    resumed_from: int | None
    finished: bool

    def outcome(self) -> dict[str, Any]:
        """The fields every result class takes as they are: state, config, timings, resumed_from, finished."""
        return {"state": self.state, "config": self.config, "timings": self.timings,
                "resumed_from": self.resumed_from, "finished": self.finished}


def drive(
    config: Config,
    env: Any,
    resume: bool | Literal["auto"],
    batch: RunBatch,
    *,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
    progress: Callable[[dict], None] | None = None,
    on_rows: Callable[[dict[str, np.ndarray]], None] | None = None,
) -> Driven:
    """Runs a batch of runs to its end, or to a stop: the host loop of every public function.

    The program compiles in the background while the warm-up runs, or the run continues
    from its checkpoint (:func:`edocs_jax.startup.prepare`); all of that runs on a thread of
    its own, so that a SIGINT or SIGTERM stops the run at once, mid-compile too
    (:class:`RunInterrupted`, nothing saved).

    After every chunk, in this order: the metrics rows are kept and passed to ``on_rows``;
    ``on_chunk`` may ask to stop; the next chunk is dispatched, so that the device computes
    while the host does the rest; a checkpoint is saved when due, when stopping, and at the
    end (of a copy of the state as the chunk left it); the rows are streamed to JSONL and
    TensorBoard; the progress bar moves, and ``progress`` gets the latest row. A crash in the
    host's part loses only the chunk in flight: the last checkpoint is whole (orbax commits a
    step by renaming its finished folder). A SIGINT or SIGTERM during the loop stops it as
    ``on_chunk`` does (saved, with a checkpoint folder), then raises :class:`RunInterrupted`;
    a second one changes nothing (:mod:`edocs_jax.stopping`).

    Args:
      config: the run's config (the program's algorithm; its seed is the batch's).
      env: an env object replacing ``config.env``'s, or None.
      resume: True, False or "auto" (see :func:`edocs_jax.train`).
      batch: the runs of the program; :meth:`RunBatch.single` for a plain run, whose
        programs are the un-vmapped ones (sharded over ``config.devices``).
      on_chunk: ``on_chunk(done, state)`` after every chunk; True stops the run there.
        ``state`` is valid during the call only, since the next chunk takes its buffers.
      progress: ``progress(latest)`` after every chunk, with the latest metrics row.
      on_rows: ``on_rows(rows)`` after every chunk, before ``on_chunk``, with the chunk's rows:
        (iterations, ...) per name, or (iterations, runs, ...) in a stacked batch.

    Returns:
      The :class:`Driven` run: its final state and every metrics row.
    """
    startup.check_resume(config, resume)
    started = time.perf_counter()
    with StopGuard() as guard:
        with CompileNotice(enabled=not config.quiet):
            prepared = guard.wait(in_thread("edocs-prepare", startup.prepare, config, env, resume, batch, started))
        return run_loop(prepared, guard, on_chunk, progress, on_rows)


def run_loop(
    prepared: startup.Prepared,
    guard: StopGuard,
    on_chunk: Callable[[int, LoopState], bool | None] | None,
    progress: Callable[[dict], None] | None,
    on_rows: Callable[[dict[str, np.ndarray]], None] | None,
) -> Driven:
    """Runs the compiled chunks of a prepared run to its end, or to a stop.

    Args:
      prepared: the run (:func:`edocs_jax.startup.prepare`); closed on the way out.
      guard: the run's stop guard; a signal it noted stops the loop after its chunk.
      on_chunk, progress, on_rows: as :func:`drive`'s.

    Returns:
      The :class:`Driven` run.
    """
    ctx, batch, store, signature, history, timings = (
        prepared.ctx, prepared.batch, prepared.store, prepared.signature, prepared.history, prepared.timings)
    config, total = ctx.config, ctx.num_iterations
    state, chunk, sinks = prepared.state, prepared.chunk, prepared.sinks
    bar = None
    try:
        done = last_saved = batch.iterations_done(state)
        # The JSONL stream opens once the loop is ready to run: a run stopped while it
        # compiles leaves no empty metrics file behind.
        writer = distributed.is_writer()
        if config.metrics_path is not None and writer:
            sinks.insert(0, batch.jsonl_sink(config.metrics_path, history.rows()))
        bar = None if config.quiet or not writer else ProgressBar(total, done)
        start = time.perf_counter()
        stop = False
        host_gap = dispatch = 0.0
        in_flight = chunk(state) if done < total else None
        while in_flight is not None:
            state, metrics = in_flight
            metrics = jax.device_get(metrics)  # waits for the chunk
            ready = time.perf_counter()
            kept = batch.iterations_done(state) - done  # rows past the budget were skipped
            done += kept
            rows = batch.rows(metrics, kept)
            history.extend(rows)
            latest = {k: v[-1] for k, v in rows.items()}
            timings.setdefault("first_chunk_s", ready - start)
            if on_rows is not None:
                on_rows(rows)
            asked = on_chunk is not None and bool(on_chunk(done, state))
            stop = done < total and (asked or guard.received is not None)
            # A stop saves as the end of the run does, so that a resume loses nothing.
            end = done if stop else total
            saving = save_due(store, config, last_saved, done, end)
            # The next chunk is dispatched before the host's own work (the checkpoint,
            # the sinks, the bar), which then runs while the device computes; the state
            # it saves is a copy, since the next chunk takes the state's buffers.
            saved_state = _keep(state) if saving else None
            called = time.perf_counter()
            host_gap += called - ready
            in_flight = chunk(state) if done < total and not stop else None
            dispatch += time.perf_counter() - called
            if saving:
                last_saved = save_checkpoint(store, signature, done, saved_state, history, timings)
            for sink in sinks:
                sink.write(rows)
            if bar is not None:
                bar.update(kept, batch.summary(latest))
            if progress is not None:
                progress(latest)
        timings["host_gap_s"] = host_gap
        timings["dispatch_s"] = dispatch
        timings["loop_s"] = time.perf_counter() - start
        if stop and guard.received is not None:
            raise RunInterrupted(guard.received, done, total, None if store is None else str(store.directory))
    finally:
        if bar is not None:
            bar.close()
        prepared.close()
    return Driven(
        state=state,
        metrics=history.rows(),
        config=config,
        timings=timings,
        resumed_from=None if prepared.restored is None else prepared.restored.step,
        finished=done == total,
    )


__all__ = ["Driven", "RunInterrupted", "drive", "run_loop", "save_checkpoint", "save_due"]
