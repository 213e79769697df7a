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

This module also holds the host loop that runs every run, of one seed or many
(:func:`drive`): :func:`edocs_jax.train` is its one-seed case, which drives the
un-vmapped program (and the sharded one of ``Config.devices``) so that its results stay
those of a single run bit for bit. Between compiled chunks the loop keeps the metrics,
calls ``on_chunk``, saves checkpoints, streams the metrics (JSONL, with a ``seed`` column
for several seeds; TensorBoard, a sub-folder per seed), moves the progress bar and calls
``progress``; SIGINT (Ctrl-C) and SIGTERM end the run at the end of the current chunk,
with a checkpoint saved (:class:`RunInterrupted`).
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax import checkpoint as checkpoint_lib
from edocs_jax.archive import Archive
from edocs_jax.config import Config, bandit_arms
from edocs_jax.loop import LoopState, warm_up
from edocs_jax.metrics import JsonlSink, ProgressBar, SeedsJsonlSink, SeedsTensorBoardSink, TensorBoardSink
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
            finished=self.finished,
        )


def chunk_length(iterations: int, log_every: int) -> int:
    """The largest divisor of ``iterations`` that is at most ``log_every``."""
    return max(d for d in range(1, max(min(log_every, iterations), 1) + 1) if iterations % d == 0)


def seeds_signature(ctx: Any, seeds: Sequence[int], arms: Sequence[Sequence[float]] | None = None) -> dict[str, Any]:
    """:func:`~edocs_jax.checkpoint.run_signature` of a :func:`train_seeds` run: the seeds too,
    and for :func:`train_variants` each run's bandit arms."""
    signature = checkpoint_lib.run_signature(ctx)
    signature["run"]["seeds"] = list(seeds)
    if arms is not None:
        signature["run"]["arms"] = [[float(x) for x in a] for a in arms]
    return signature


def train_seeds(
    config: Config,
    seeds: Sequence[int],
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
    *,
    progress: Callable[[dict], None] | None = None,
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
    run that a later call resumes. ``progress(latest)``: called after every chunk with the
    latest metrics row, each value (S, ...) over the seeds.

    The outputs are :func:`edocs_jax.train`'s: ``metrics_path`` gets a line per iteration
    and seed (with a ``seed`` field), ``tensorboard_dir`` a sub-folder ``seed<s>`` per seed,
    the progress bar (unless ``quiet``) the env steps of all seeds, the best seed's
    reward and the smallest archive; SIGINT and SIGTERM stop the run after its chunk with
    a checkpoint saved (:class:`RunInterrupted`).
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_seeds needs at least one seed")
    run = drive(config, env, resume, seeds, on_chunk=on_chunk, progress=progress)
    return SeedsResult(
        seeds=seeds,
        metrics={k: np.swapaxes(v, 0, 1).copy() for k, v in run.metrics.items()},
        archive=jax.device_get(run.state.archive),
        state=run.state,
        config=run.config,
        timings=run.timings,
        resumed_from=run.resumed_from,
        finished=run.finished,
    )


# -- runs that differ only in data, in one program ----------------------------------------------

VARIANT_FIELDS = ("fixed_lambda",)
"""Config fields in which the runs of :func:`train_variants` may differ: each is data of the
loop state (``fixed_lambda``: the bandit's arms, ``edocs_jax.config.bandit_arms``), not of
the compiled program."""


def check_variants(configs: Sequence[Config]) -> None:
    """Refuses configs that differ in anything but :data:`VARIANT_FIELDS`, naming the fields."""
    if not configs:
        raise ValueError("train_variants needs at least one config")
    unset = {name: None for name in VARIANT_FIELDS}
    unset["seed"] = 0  # the seeds are train_variants' own argument
    base = dataclasses.asdict(configs[0].replace(**unset))
    for i, config in enumerate(configs[1:], start=1):
        other = dataclasses.asdict(config.replace(**unset))
        differ = sorted(name for name in base if base[name] != other[name])
        if differ:
            raise ValueError(
                f"train_variants: config {i} differs from config 0 in {', '.join(differ)}; runs in one program "
                f"may differ only in {', '.join(VARIANT_FIELDS)} (run the others separately)"
            )
    if len(configs) > 1 and (configs[0].metrics_path is not None or configs[0].tensorboard_dir is not None):
        raise ValueError(
            "train_variants of several configs writes no metrics_path or tensorboard_dir streams (their lines "
            "and folders are per seed, and seeds repeat across the configs); set both to None and read the results"
        )


def train_variants(
    configs: Sequence[Config],
    seeds: Sequence[int],
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
    *,
    progress: Callable[[dict], None] | None = None,
) -> list[SeedsResult]:
    """Runs every config of ``configs`` once per seed of ``seeds``, all in one vmapped program.

    The configs may differ only in :data:`VARIANT_FIELDS` (Table 5's ``fixed_lambda``
    against the bandit), which the loop holds as data, so the V·S runs share one
    compilation and one batch of rollouts (V·S·K·2n episodes a generation: what fills a
    large accelerator). Run (v, s) starts from the key ``jax.random.key(seeds[s])`` and the
    bandit arms of ``configs[v]``, exactly what ``train_seeds(configs[v], seeds)`` starts
    from, so its result equals that run's up to floating-point reassociation in the batched
    kernels (bit for bit on the CPU where the batch does not change the reduction order).

    Checkpoints (``configs[0].checkpoint_dir``) hold all V·S runs, with the seeds and every
    run's arms in the signature; ``resume`` and ``on_chunk`` are :func:`train_seeds`'.
    Returns one :class:`SeedsResult` per config, in order.
    """
    configs = list(configs)
    check_variants(configs)
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_variants needs at least one seed")
    runs = [(config, seed) for config in configs for seed in seeds]
    arms = [bandit_arms(config) for config, _ in runs]
    run = drive(
        configs[0].replace(**{name: None for name in VARIANT_FIELDS}), env, resume, tuple(s for _, s in runs),
        on_chunk=on_chunk, progress=progress, arms=arms,
    )
    results = []
    for v, config in enumerate(configs):
        rows = slice(v * len(seeds), (v + 1) * len(seeds))
        pick = lambda x: x[rows]  # noqa: E731,B023 - used at once
        results.append(
            SeedsResult(
                seeds=seeds,
                metrics={k: np.swapaxes(x, 0, 1)[rows].copy() for k, x in run.metrics.items()},
                archive=jax.device_get(jax.tree.map(pick, run.state.archive)),
                state=jax.tree.map(pick, run.state),
                config=run.config.replace(**{name: getattr(config, name) for name in VARIANT_FIELDS}),
                timings=run.timings,
                resumed_from=run.resumed_from,
                finished=run.finished,
            )
        )
    return results


# -- the host loop of every run ---------------------------------------------------------------


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by SIGINT (Ctrl-C) or SIGTERM (a scheduler's preemption).

    ``signum``: the signal; ``iteration``: the iterations done when it stopped, of
    ``total``; ``checkpoint_dir``: the folder holding the checkpoint of that iteration
    (None: nothing was saved, when the run has no checkpoint folder or a second signal
    asked to stop at once). A KeyboardInterrupt, so that code handling Ctrl-C handles it.
    """

    def __init__(
        self, signum: int, iteration: int | None = None, total: int | None = None, checkpoint_dir: str | None = None
    ):
        self.signum, self.iteration, self.total, self.checkpoint_dir = signum, iteration, total, checkpoint_dir
        where = "" if iteration is None else f" at iteration {iteration} of {total}"
        saved = (
            f"; its checkpoint is in {checkpoint_dir}: resume=True continues it"
            if checkpoint_dir is not None
            else "; nothing was saved"
        )
        super().__init__(f"run stopped by {signal.Signals(signum).name}{where}{saved}")

    @property
    def exit_code(self) -> int:
        """The shell's status for a process ended by the signal: 130 (SIGINT), 143 (SIGTERM)."""
        return 128 + self.signum


class StopSignals:
    """A ``with`` block in which SIGINT and SIGTERM ask the run to stop after its chunk.

    The first signal is only noted (``received``): the loop ends the chunk that is running,
    saves a checkpoint and raises :class:`RunInterrupted`, so a Ctrl-C never cuts a chunk or
    a save short. A second signal raises :class:`RunInterrupted` at once, without saving,
    for a user who will not wait for a long chunk. Signal handlers can only be set on the
    main thread; elsewhere (a sweep's worker threads) the block changes nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.received: int | None = None
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if self.enabled:
            for signum in self.SIGNALS:
                self.previous[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is not None:
            self._restore()
            raise RunInterrupted(signum)
        self.received = signum

    def _restore(self) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)  # None: set outside Python
        self.previous = {}

    def __exit__(self, *exc: Any) -> None:
        self._restore()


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
) -> Driven:
    """Runs a run to its end (or to a stop): the host loop of :func:`edocs_jax.train` and
    :func:`train_seeds`.

    ``seeds``: None for one run of ``config.seed``, whose programs are the un-vmapped ones
    (sharded over ``config.devices``), so its results are a single run's bit for bit; a
    tuple for the seeds vmapped together, whose chunk length divides the budget (see the
    module's docstring). The program compiles in the background while the warm-up runs
    (:func:`~edocs_jax.train.start_run`), or the run continues from its checkpoint
    (:func:`~edocs_jax.train.restore_run`).

    After every chunk, in this order: the metrics rows are kept; ``on_chunk(done, state)``
    may ask to stop (True); a checkpoint is saved when due, when stopping, and at the end;
    the rows are streamed to JSONL and TensorBoard; the progress bar moves, and
    ``progress(latest)`` gets the latest row. A SIGINT or SIGTERM during the loop (with a
    checkpoint folder) stops it as ``on_chunk`` does, then raises :class:`RunInterrupted`.

    ``arms``: with ``seeds``, the bandit's arms of each run (:func:`train_variants`); None:
    ``config``'s (``edocs_jax.config.bandit_arms``) for every run.
    """
    check_resume(config, resume)
    started = time.perf_counter()
    seeds_axis = seeds is not None
    if seeds_axis:
        iterations = num_iterations(get(config.algo), config)
        config = config.replace(seed=seeds[0], log_every=chunk_length(iterations, config.log_every))
    ctx, algorithm = build(config, env, num_seeds=len(seeds) if seeds_axis else 1)
    config, total = ctx.config, ctx.num_iterations
    timings: dict[str, float] = {"build_s": time.perf_counter() - started}
    if seeds_axis:
        # Exactly the keys a one-seed run makes from each seed.
        keys = jax.random.wrap_key_data(jnp.stack([jax.random.key_data(jax.random.key(s)) for s in seeds]))
        if arms is None:
            warm_fn = jax.jit(jax.vmap(lambda key: warm_up(ctx, algorithm, key)))
        else:
            if len(arms) != len(seeds):
                raise ValueError(f"drive: {len(arms)} rows of arms for {len(seeds)} runs")
            arms_of_runs = jnp.asarray(arms, jnp.float32)
            warm_fn = jax.jit(lambda keys: jax.vmap(lambda key, a: warm_up(ctx, algorithm, key, a))(keys, arms_of_runs))
        chunk_fn = jax.vmap(make_chunk(ctx, algorithm))
    else:
        keys = jax.random.key(config.seed)
        warm_fn = jax.jit(lambda key: warm_up(ctx, algorithm, key))
        chunk_fn = make_chunk(ctx, algorithm)
    store = None if config.checkpoint_dir is None else checkpoint_lib.Checkpointer(
        config.checkpoint_dir, config.checkpoint_keep
    )
    sinks: list[Any] = []
    bar = None
    try:
        if config.tensorboard_dir is not None:  # opened first: a missing package fails before any compiling
            sinks.append(
                SeedsTensorBoardSink(config.tensorboard_dir, seeds)
                if seeds_axis
                else TensorBoardSink(config.tensorboard_dir)
            )
        signature = None
        if store is not None:
            signature = seeds_signature(ctx, seeds, arms) if seeds_axis else checkpoint_lib.run_signature(ctx)
        abstract_state = lambda: jax.eval_shape(warm_fn, keys)  # noqa: E731
        restored = restore_run(store, signature, resume, keys, abstract_state, chunk_fn, timings, seeds_axis)
        state, history, compiling = start_run(ctx, warm_fn, chunk_fn, keys, restored, timings)
        done = last_saved = iterations_done(state, seeds_axis)
        chunk = compiling.result()
        timings["to_compiled_loop_s"] = time.perf_counter() - started
        # The JSONL stream opens once the loop is ready to run: a run stopped while it
        # compiles leaves no empty metrics file behind.
        if config.metrics_path is not None:
            path, rows = config.metrics_path, history.rows()
            sinks.insert(0, SeedsJsonlSink(path, rows, seeds) if seeds_axis else JsonlSink(path, rows))
        bar = None if config.quiet else ProgressBar(total, done)
        start = time.perf_counter()
        stop = False
        with StopSignals(enabled=store is not None) as signals:
            while done < total and not stop:
                state, metrics = chunk(state)
                metrics = jax.device_get(metrics)
                kept = iterations_done(state, seeds_axis) - done  # rows past the budget were skipped
                done += kept
                rows = chunk_rows(metrics, kept, seeds_axis)
                history.extend(rows)
                latest = {k: v[-1] for k, v in rows.items()}
                timings.setdefault("first_chunk_s", time.perf_counter() - start)
                asked = on_chunk is not None and bool(on_chunk(done, state))
                stop = done < total and (asked or signals.received is not None)
                # A stop saves as the end of the run does, so that a resume loses nothing.
                last_saved = save_if_due(
                    store, config, signature, last_saved, done, done if stop else total, state, history, timings
                )
                for sink in sinks:
                    sink.write(rows)
                if bar is not None:
                    bar.update(kept, seeds_summary(latest) if seeds_axis else latest)
                if progress is not None:
                    progress(latest)
            timings["loop_s"] = time.perf_counter() - start
            if stop and signals.received is not None:
                raise RunInterrupted(signals.received, done, total, None if store is None else str(store.directory))
    finally:
        for sink in sinks:
            sink.close()
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    return Driven(
        state=state,
        metrics=history.rows(),
        config=config,
        timings=timings,
        resumed_from=None if restored is None else restored.step,
        finished=done == total,
    )


__all__ = ["VARIANT_FIELDS", "RunInterrupted", "SeedsResult", "drive", "train_seeds", "train_variants"]
