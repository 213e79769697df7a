"""The host loop of every run: :func:`drive`.

One host loop runs a run of one seed and seeds vmapped together (``edocs_jax.api``'s
``train``, ``train_seeds`` and ``train_variants`` all call it). In order:

1. :func:`prepare`, on a thread of its own: build the program (:mod:`edocs_jax.program`),
   open the checkpoint folder, restore the latest checkpoint (:func:`restore_run`) or warm
   up while the loop's program compiles in a second thread (:func:`start_run`,
   :func:`compile_in_background`);
2. :func:`run_loop`: run the compiled chunks; after each one the host keeps its metrics
   rows, dispatches the next chunk, and only then does its own work while the device
   computes: the checkpoint when due (:func:`save_due`, :func:`save_checkpoint`, of a copy
   of the state), the JSONL and TensorBoard streams, the progress bar;
3. SIGINT (Ctrl-C) and SIGTERM (:class:`~edocs_jax.stopping.StopGuard`): while the run
   prepares, the main thread, which only waits, stops it at once; in the loop they end it
   after the chunk that is running, saved, and raise :class:`RunInterrupted`.

The one-seed case drives the un-vmapped program (and the sharded one of
``Config.devices``), so that its results stay those of a single run bit for bit.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax import checkpoint as checkpoint_lib
from edocs_jax import sharding as sharding_lib
from edocs_jax.config import Config
from edocs_jax.loop import warm_up
from edocs_jax.metrics import (
    CompileNotice,
    JsonlSink,
    MetricsHistory,
    ProgressBar,
    SeedsJsonlSink,
    SeedsTensorBoardSink,
    TensorBoardSink,
)
from edocs_jax.program import build, make_chunk, run_variants
from edocs_jax.state import Context, LoopState
from edocs_jax.stopping import RunInterrupted, StopGuard, in_thread

# -- restoring or starting, compiling ----------------------------------------------------------


def check_resume(config: Config, resume: bool | str) -> None:
    """``resume`` is one of True, False, "auto", and a resume has a checkpoint folder."""
    if resume not in (True, False, "auto"):
        raise ValueError(f"resume = {resume!r} is invalid: must be True, False or 'auto'")
    if resume and config.checkpoint_dir is None:
        raise ValueError("resume needs Config.checkpoint_dir: the folder whose latest checkpoint the run resumes")


def restore_run(
    store: checkpoint_lib.Checkpointer | None,
    signature: dict | None,
    resume: bool | str,
    keys: jax.Array,
    abstract_state: Callable[[], Any],
    chunk_fn: Callable,
    timings: dict[str, float],
    seeds_axis: bool = False,
) -> checkpoint_lib.Restored | None:
    """The checkpoint to continue from, or None for a fresh run (see :func:`train`'s ``resume``).

    ``abstract_state()``: the shapes of the loop state (called only to restore);
    ``chunk_fn``: the compiled loop's function, whose metrics give the rows' shapes. With
    ``seeds_axis`` (``train_seeds``) the state and the chunk's metrics carry a leading
    seeds axis, and a metrics row is (S, ...) per iteration.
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
    step, meta = store.check(signature, str(jax.random.key_impl(keys)))  # before tracing anything
    abstract = abstract_state()
    metrics = jax.eval_shape(chunk_fn, abstract)[1]
    row = (lambda shape: shape[:1] + shape[2:]) if seeds_axis else (lambda shape: shape[1:])
    rows = {k: jax.ShapeDtypeStruct(row(s.shape), s.dtype) for k, s in metrics.items()}
    restored = store.restore(abstract, rows, step, meta)
    timings["restore_s"] = time.perf_counter() - start
    return restored


def start_run(
    ctx: Context,
    warm_fn: Callable,
    chunk_fn: Callable,
    keys: jax.Array,
    restored: checkpoint_lib.Restored | None,
    timings: dict[str, float],
) -> tuple[LoopState, MetricsHistory, concurrent.futures.Future]:
    """The loop state to start from (warmed up, or restored), its metrics so far, and the
    loop's program compiling.

    A fresh run compiles the loop's program in a second thread while the warm-up
    compiles and runs: XLA compiles outside the GIL, and the two are independent programs
    (the loop needs only the warm-up's output shapes), so the seconds to the first
    iteration fall from warm-up + loop compile towards the larger of the two.
    """
    if restored is None:
        start = time.perf_counter()
        warm = warm_fn.lower(keys)
        compiling = compile_in_background(ctx, chunk_fn, warm.out_info)
        state = jax.block_until_ready(warm.compile()(keys))
        timings["warm_up_s"] = time.perf_counter() - start
        history = MetricsHistory(ctx.num_iterations)
    else:
        state, history = restored.state, MetricsHistory(ctx.num_iterations, restored.metrics)
        compiling = compile_in_background(ctx, chunk_fn, jax.eval_shape(lambda s: s, state))
    return sharding_lib.place(ctx.mesh, state), history, compiling


def compile_in_background(ctx: Context, chunk_fn: Callable, abstract_state: Any) -> concurrent.futures.Future:
    """A future of ``chunk_fn`` compiled (state donated) for states shaped like ``abstract_state``.

    For states placed with :func:`edocs_jax.sharding.place` on ``ctx.mesh`` (replicated).
    """
    if ctx.mesh is not None:  # the state is placed replicated on the mesh before the loop
        sharding = sharding_lib.replicated_sharding(ctx.mesh)
        abstract_state = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding, weak_type=s.weak_type), abstract_state
        )
    compile_ = lambda: jax.jit(chunk_fn, donate_argnums=_donate()).lower(abstract_state).compile()  # noqa: E731
    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="edocs-compile")
    future = pool.submit(compile_)
    pool.shutdown(wait=False)
    return future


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
    """Saves the checkpoint of iteration ``done`` (timed in ``checkpoint_s``); ``done``."""
    saving = time.perf_counter()
    store.save(done, state, history.rows(), signature)
    timings["checkpoint_s"] = timings.get("checkpoint_s", 0.0) + time.perf_counter() - saving
    return done


def _keep(state: LoopState) -> LoopState:
    """``state`` as it is now, for the host to read while the next chunk runs: a copy on the
    device where the chunk takes (donates) its input's buffers, else the state itself."""
    return jax.tree.map(lambda leaf: leaf.copy(), state) if _donate() else state


def _donate() -> tuple[int, ...]:
    # Donating the loop state lets XLA update it in place; the CPU backend ignores
    # donation with a warning, so it is asked for only on accelerators.
    return () if jax.default_backend() == "cpu" else (0,)


def seeds_signature(
    ctx: Any,
    seeds: Sequence[int],
    arms: Sequence[Sequence[float]] | None = None,
    algos: Sequence[str] | None = None,
) -> dict[str, Any]:
    """:func:`~edocs_jax.checkpoint.run_signature` of a :func:`train_seeds` run: the seeds too,
    and for :func:`train_variants` each run's bandit arms and (where the program hosts another
    algorithm's runs) each run's algorithm."""
    signature = checkpoint_lib.run_signature(ctx)
    signature["run"]["seeds"] = list(seeds)
    if arms is not None:
        signature["run"]["arms"] = [[float(x) for x in a] for a in arms]
    if algos is not None:
        signature["run"]["algos"] = list(algos)
    return signature


# -- the loop ----------------------------------------------------------------------------------


@dataclasses.dataclass
class Driven:
    """What :func:`drive` returns: the final state, the metrics rows (one row per iteration,
    (S, ...) each with a seeds axis), the resolved config and the timings."""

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


def iterations_done(state: LoopState, seeds_axis: bool) -> int:
    """The iterations a (stacked) loop state has run; every seed runs in step."""
    return int(state.iteration[0]) if seeds_axis else int(state.iteration)


def chunk_rows(metrics: dict[str, np.ndarray], kept: int, seeds_axis: bool) -> dict[str, np.ndarray]:
    """A chunk's first ``kept`` metrics rows, one per iteration: (kept, ...), or (kept, S, ...)
    from the vmapped chunk's (S, log_every, ...), the layout the checkpoint stores."""
    if seeds_axis:
        return {k: np.swapaxes(v[:, :kept], 0, 1) for k, v in metrics.items()}
    return {k: v[:kept] for k, v in metrics.items()}


def seeds_summary(latest: dict[str, np.ndarray]) -> dict[str, Any]:
    """What the progress bar shows of a metrics row of several seeds: the env steps of all
    (so that its rate is the program's), the best seed's best reward, the smallest archive."""
    summary = {}
    if "env_steps" in latest:
        summary["env_steps"] = float(np.sum(latest["env_steps"]))
    if "best_reward" in latest:
        summary["best_reward"] = float(np.nanmax(latest["best_reward"]))
    if "archive_size" in latest:
        summary["archive_size"] = int(np.min(latest["archive_size"]))
    return summary


def drive(
    config: Config,
    env: Any,
    resume: bool | Literal["auto"],
    seeds: tuple[int, ...] | None,
    *,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
    progress: Callable[[dict], None] | None = None,
    arms: Sequence[Sequence[float]] | None = None,
    algos: Sequence[str] | None = None,
    on_rows: Callable[[dict[str, np.ndarray]], None] | None = None,
) -> Driven:
    """Runs a run to its end (or to a stop): the host loop of :func:`edocs_jax.train` and
    :func:`edocs_jax.train_seeds`.

    ``seeds``: None for one run of ``config.seed``, whose programs are the un-vmapped ones
    (sharded over ``config.devices``), so its results are a single run's bit for bit; a
    tuple for the seeds vmapped together. The program compiles in the background while the
    warm-up runs (:func:`start_run`), or the run continues from its checkpoint
    (:func:`restore_run`); all of that runs on a thread of its own (:func:`prepare`), so
    that a SIGINT or SIGTERM stops the run at once, mid-compile too (:class:`RunInterrupted`,
    nothing saved).

    After every chunk, in this order: the metrics rows are kept and passed to ``on_rows(rows)``
    (the chunk's rows: (iterations, ...) per name, or (iterations, S, ...) with ``seeds``);
    ``on_chunk(done, state)`` may ask to stop (True; ``state`` is valid during the call only,
    since the next chunk takes its buffers); the next chunk is dispatched, so that the device
    computes while the host does the rest; a checkpoint is saved when due, when stopping, and
    at the end (of a copy of the state as the chunk left it); the rows are streamed to JSONL
    and TensorBoard; the progress bar moves, and ``progress(latest)`` gets the latest row. A
    crash in the host's part loses only the chunk in flight: the last checkpoint is whole
    (orbax commits a step by renaming its finished folder). A SIGINT or SIGTERM during the
    loop stops it as ``on_chunk`` does (saved, with a checkpoint folder), then raises
    :class:`RunInterrupted`; a second one changes nothing (:mod:`edocs_jax.stopping`).

    ``arms``: with ``seeds``, the bandit's arms of each run (:func:`edocs_jax.train_variants`);
    None: ``config``'s (``edocs_jax.config.bandit_arms``) for every run. ``algos``: with
    ``seeds``, each run's algorithm, ``config.algo`` or one it hosts (``Algorithm.hosts``),
    whose ``run_data`` the run starts from; None: ``config.algo`` for every run.
    """
    check_resume(config, resume)
    started = time.perf_counter()
    with StopGuard() as guard:
        with CompileNotice(enabled=not config.quiet):
            prepared = guard.wait(
                in_thread("edocs-prepare", prepare, config, env, resume, seeds, arms, algos, started)
            )
        return run_loop(prepared, guard, on_chunk, progress, on_rows)


@dataclasses.dataclass
class Prepared:
    """A run ready for its loop (:func:`prepare`): the resolved config, the compiled chunk, the
    state to start from and its metrics so far, the checkpoint store, the opened sinks."""

    ctx: Context
    seeds: tuple[int, ...] | None
    store: checkpoint_lib.Checkpointer | None
    signature: dict | None
    restored: checkpoint_lib.Restored | None
    state: LoopState
    history: MetricsHistory
    chunk: Callable
    sinks: list[Any]
    timings: dict[str, float]

    def close(self) -> None:
        _close(self.sinks, self.store)


def _close(sinks: list[Any], store: checkpoint_lib.Checkpointer | None) -> None:
    """Closes a run's sinks and its checkpoint store."""
    for sink in sinks:
        sink.close()
    if store is not None:
        store.close()


def prepare(
    config: Config,
    env: Any,
    resume: bool | Literal["auto"],
    seeds: tuple[int, ...] | None,
    arms: Sequence[Sequence[float]] | None,
    algos: Sequence[str] | None,
    started: float,
) -> Prepared:
    """Everything before :func:`drive`'s loop: build the program, open the checkpoint folder
    and the TensorBoard sink, restore or warm up, compile the chunk."""
    if resume is True and config.checkpoint_dir is not None and not checkpoint_lib.steps(config.checkpoint_dir):
        raise checkpoint_lib.no_checkpoint_error(config.checkpoint_dir)  # before building, and making the folder
    seeds_axis = seeds is not None
    if seeds_axis:
        config = config.replace(seed=seeds[0])
    ctx, algorithm = build(config, env, num_seeds=len(seeds) if seeds_axis else 1)
    config = ctx.config
    timings: dict[str, float] = {"build_s": time.perf_counter() - started}
    if seeds_axis:
        # Exactly the keys a one-seed run makes from each seed.
        keys = jax.random.wrap_key_data(jnp.stack([jax.random.key_data(jax.random.key(s)) for s in seeds]))
        if arms is None and algos is None:
            warm_fn = jax.jit(jax.vmap(lambda key: warm_up(ctx, algorithm, key)))
        else:
            arms_of_runs, data_of_runs = run_variants(ctx, algorithm, len(seeds), arms, algos)
            warm_fn = jax.jit(
                lambda keys: jax.vmap(lambda key, a, d: warm_up(ctx, algorithm, key, a, d))(
                    keys, arms_of_runs, data_of_runs
                )
            )
        chunk_fn = make_chunk(ctx, algorithm, seeds_axis=True)
    else:
        keys = jax.random.key(config.seed)
        warm_fn = jax.jit(lambda key: warm_up(ctx, algorithm, key))
        chunk_fn = make_chunk(ctx, algorithm)
    store = None if config.checkpoint_dir is None else checkpoint_lib.Checkpointer(
        config.checkpoint_dir, config.checkpoint_keep
    )
    sinks: list[Any] = []
    try:
        # In a run of several processes only process 0 writes the metrics and shows progress.
        if config.tensorboard_dir is not None and sharding_lib.is_writer():  # a missing package fails before compiling
            sinks.append(
                SeedsTensorBoardSink(config.tensorboard_dir, seeds)
                if seeds_axis
                else TensorBoardSink(config.tensorboard_dir)
            )
        signature = None
        if store is not None:
            signature = seeds_signature(ctx, seeds, arms, algos) if seeds_axis else checkpoint_lib.run_signature(ctx)
        abstract_state = lambda: jax.eval_shape(warm_fn, keys)  # noqa: E731
        restored = restore_run(store, signature, resume, keys, abstract_state, chunk_fn, timings, seeds_axis)
        state, history, compiling = start_run(ctx, warm_fn, chunk_fn, keys, restored, timings)
        chunk = compiling.result()
    except BaseException:
        _close(sinks, store)
        raise
    timings["to_compiled_loop_s"] = time.perf_counter() - started
    return Prepared(ctx, seeds, store, signature, restored, state, history, chunk, sinks, timings)


def run_loop(
    prepared: Prepared,
    guard: StopGuard,
    on_chunk: Callable[[int, LoopState], bool | None] | None,
    progress: Callable[[dict], None] | None,
    on_rows: Callable[[dict[str, np.ndarray]], None] | None,
) -> Driven:
    """:func:`drive`'s loop over the compiled chunks of ``prepared``, stopping where ``guard``
    noted a signal."""
    ctx, store, signature, history, timings = (
        prepared.ctx, prepared.store, prepared.signature, prepared.history, prepared.timings)
    config, total, seeds, seeds_axis = ctx.config, ctx.num_iterations, prepared.seeds, prepared.seeds is not None
    state, chunk, sinks = prepared.state, prepared.chunk, prepared.sinks
    bar = None
    try:
        done = last_saved = iterations_done(state, seeds_axis)
        # The JSONL stream opens once the loop is ready to run: a run stopped while it
        # compiles leaves no empty metrics file behind.
        writer = sharding_lib.is_writer()
        if config.metrics_path is not None and writer:
            path, rows = config.metrics_path, history.rows()
            sinks.insert(0, SeedsJsonlSink(path, rows, seeds) if seeds_axis else JsonlSink(path, rows))
        bar = None if config.quiet or not writer else ProgressBar(total, done)
        start = time.perf_counter()
        stop = False
        host_gap = 0.0
        in_flight = chunk(state) if done < total else None
        while in_flight is not None:
            state, metrics = in_flight
            metrics = jax.device_get(metrics)  # waits for the chunk
            ready = time.perf_counter()
            kept = iterations_done(state, seeds_axis) - done  # rows past the budget were skipped
            done += kept
            rows = chunk_rows(metrics, kept, seeds_axis)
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
            in_flight = chunk(state) if done < total and not stop else None
            host_gap += time.perf_counter() - ready
            if saving:
                last_saved = save_checkpoint(store, signature, done, saved_state, history, timings)
            for sink in sinks:
                sink.write(rows)
            if bar is not None:
                bar.update(kept, seeds_summary(latest) if seeds_axis else latest)
            if progress is not None:
                progress(latest)
        timings["host_gap_s"] = host_gap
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


__all__ = [
    "Driven",
    "Prepared",
    "RunInterrupted",
    "check_resume",
    "drive",
    "prepare",
    "restore_run",
    "run_loop",
    "save_checkpoint",
    "save_due",
    "seeds_signature",
    "start_run",
]
