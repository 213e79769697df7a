"""``train(config)``: build a run, warm up, then run the compiled loop in chunks.

The whole run after the warm-up is one jitted ``lax.scan`` over iterations. The host
runs it in chunks of ``config.log_every`` iterations (for progress and metrics) that all
have the same length, so the chunk function compiles once: the iterations past the end of
the budget in the last chunk are skipped by ``lax.cond``.

Between chunks the host saves checkpoints (:mod:`edocs_jax.checkpoint`), streams metrics
to JSONL and TensorBoard and updates the progress bar (:mod:`edocs_jax.metrics`); a run
resumed from a checkpoint skips the warm-up and continues with the same compiled chunk.
That host loop is one for a run of one seed and for seeds vmapped together
(:func:`drive`, which ``edocs_jax.multi.train_seeds`` and ``train_variants`` call too): it
keeps the metrics, calls ``on_chunk``, saves checkpoints, streams the metrics (JSONL, with a
``seed`` column for several seeds; TensorBoard, a sub-folder per seed), moves the progress
bar and calls ``progress``; SIGINT (Ctrl-C) and SIGTERM end the run at the end of the
current chunk, with a checkpoint saved (:class:`RunInterrupted`). The one-seed case drives
the un-vmapped program (and the sharded one of ``Config.devices``), so that its results
stay those of a single run bit for bit.
"""

from __future__ import annotations

import concurrent.futures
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
from edocs_jax import envs, es, selection
from edocs_jax import sharding as sharding_lib
from edocs_jax.archive import Archive
from edocs_jax.config import Config, bandit_arms
from edocs_jax.loop import Context, LoopState, iteration, warm_up
from edocs_jax.metrics import (
    CompileNotice,
    JsonlSink,
    MetricsHistory,
    ProgressBar,
    SeedsJsonlSink,
    SeedsTensorBoardSink,
    TensorBoardSink,
)
from edocs_jax.policy import make_policy


@dataclasses.dataclass
class TrainResult:
    """What a run returns.

    ``archive``: the final archive (``params`` l × P, ``rewards``, ``descriptors``,
    ``valid``, ``order``), as NumPy arrays. ``metrics``: a dict of arrays with one row per
    iteration. ``state``: the final loop state (device arrays). ``config``: the config
    with the env's defaults filled in. ``resumed_from``: the iteration of the checkpoint
    the run continued from (None for a run from the start). ``timings``: seconds to build,
    warm up or restore, reach the compiled loop, run the first chunk and the loop, and save;
    ``host_gap_s``: the loop's seconds between a chunk's end and the next chunk's dispatch,
    when the device waits for the host.
    """

    archive: Archive
    metrics: dict[str, np.ndarray]
    state: LoopState
    config: Config
    timings: dict[str, float]
    resumed_from: int | None = None
    finished: bool = True  # False when ``on_chunk`` stopped the run before its budget

    @property
    def best_params(self) -> np.ndarray:
        """Flat parameters of the best archived policy."""
        rewards = np.where(self.archive.valid, self.archive.rewards, -np.inf)
        return np.asarray(self.archive.params[int(np.argmax(rewards))])

    def __repr__(self) -> str:
        """A short summary, not the arrays: algorithm, env, seed, iterations, best reward,
        archive fill, and where the run saved its checkpoints and metrics."""
        return f"TrainResult({summary(self.config, self.metrics, np.asarray(self.archive.valid), self.resumed_from)})"


def summary(config: Config, metrics: dict[str, np.ndarray], valid: np.ndarray, resumed_from: int | None) -> str:
    """What :meth:`TrainResult.__repr__` shows, from a run's config, metrics rows and archive mask."""
    best = metrics.get("best_reward")
    done = 0 if best is None else len(best)
    total = selection.num_iterations(selection.get(config.algo), config)
    parts = [f"algo={config.algo!r}, env={config.env!r}, seed={config.seed}", f"iterations={done} of {total}"]
    if done:
        parts.append(f"best_reward={float(np.asarray(best)[-1]):.4g}")
    parts.append(f"archive={int(np.sum(valid))} of {np.size(valid)} slots filled")
    if resumed_from is not None:
        parts.append(f"resumed_from={resumed_from}")
    saved = [f"{name}={getattr(config, name)!r}" for name in ("checkpoint_dir", "metrics_path", "tensorboard_dir")
             if getattr(config, name) is not None]
    parts.append(", ".join(saved) if saved else "not saved (edocs_jax.report.write_results saves it)")
    return ", ".join(parts)


def resolve(config: Config, env: Any) -> Config:
    """Fills the task-dependent ``None`` fields from the env's defaults, and labels the run
    by the env used (``edocs_jax.envs.label``).

    The env's insertion threshold is in the units of its own behaviour characterization,
    so a config that picks another characterization must give its threshold too.
    """
    spec = envs.task_spec(env)
    if config.insert_threshold is None and spec.insert_threshold is None:
        raise ValueError(envs.base.missing_threshold_message(spec))
    if config.behavior not in (None, spec.behavior) and config.insert_threshold is None:
        raise ValueError(
            f"Config.insert_threshold = None is invalid with behavior = {config.behavior!r}: the env's default "
            f"threshold ({spec.insert_threshold}) is a distance between {spec.behavior!r} descriptors; give "
            f"insert_threshold (>= 0) in units of {config.behavior!r} descriptors"
        )
    # Runs are labelled by the env actually used: an env object replaces the default name
    # (a user's own label, not a registered name, is kept).
    name = config.env if config.env not in envs.names() else envs.label(env)
    return config.replace(
        env=name,
        episode_length=config.episode_length or spec.episode_length,
        insert_threshold=spec.insert_threshold if config.insert_threshold is None else config.insert_threshold,
        behavior=config.behavior or spec.behavior,
    )


def make_env(config: Config, num_seeds: int = 1) -> Any:
    """``config.env`` on ``config.backend``'s physics. MJX-Warp's contact pool is sized for
    the largest batch the run steps at once: every seed's perturbation rollouts, evaluation
    or warm-up episodes (``edocs_jax.envs.warp``)."""
    envs.check_name(config.env)
    if config.env not in envs.PHYSICS_TASKS:
        if config.backend is not None:
            raise ValueError(
                f"Config.backend = {config.backend!r} is invalid for {config.env!r}: a pure-jnp task has no "
                "physics engine (backend must be None)"
            )
        return envs.make(config.env)
    backend = config.backend or envs.default_backend()
    if backend != envs.WARP_BACKEND:
        return envs.make(config.env, backend=backend)
    num_parents = selection.get(config.algo).num_parents(config)
    episodes = config.eval_episodes * max(num_parents, config.archive_size)
    max_worlds = num_seeds * max(num_parents * 2 * config.num_pairs, episodes)
    return envs.make(config.env, backend=backend, max_worlds=max_worlds)


def build(config: Config, env: Any = None, num_seeds: int = 1) -> tuple[Context, selection.Algorithm]:
    """The static context of a run and its algorithm; validates the env against the contract.

    Joins a multi-host run first when the environment asks for one, and makes the device
    mesh of ``config.devices`` (:mod:`edocs_jax.sharding`). ``num_seeds``: how many seeds
    run vmapped together (``edocs_jax.multi``), for the physics' batch capacity.
    """
    sharding_lib.initialize_distributed()  # before anything touches a device
    algorithm = selection.get(config.algo)
    num_parents = algorithm.num_parents(config)
    if env is None:
        env = make_env(config, num_seeds)
    obs_size, action_size, descriptor_size = envs.check_contract(env)
    config = resolve(config, env)
    spec = envs.task_spec(env)
    policy = make_policy(obs_size, action_size, config.hidden_sizes, config.normalize_observations)
    if config.behavior == "action":
        descriptor_size = config.behavior_states * action_size
    ctx = Context(
        config=config,
        env=env,
        spec=spec,
        policy=policy,
        optimizer=es.make_optimizer(config.learning_rate, config.l2_coeff),
        obs_size=obs_size,
        action_size=action_size,
        descriptor_size=descriptor_size,
        num_parents=num_parents,
        num_iterations=selection.num_iterations(algorithm, config),
        mesh=sharding_lib.make_mesh(config.devices, num_parents * 2 * config.num_pairs),
    )
    return ctx, algorithm


def make_chunk(
    ctx: Context, algorithm: selection.Algorithm, seeds_axis: bool = False
) -> Callable[[LoopState], tuple[LoopState, dict]]:
    """A pure function running ``log_every`` iterations (those past the budget skipped).

    ``seeds_axis``: the state carries a leading axis of seeds run side by side
    (:func:`edocs_jax.multi.train_seeds`); the iteration is vmapped over it inside the scan,
    and the skip's predicate is the first seed's iteration count (all seeds run in step).
    So the predicate stays unbatched and an iteration past the budget computes nothing,
    where a ``lax.cond`` under ``vmap`` would compute both branches. The metrics come back
    as (seeds, log_every, ...), the layout of the one-seed chunk vmapped.
    """
    one = lambda state: iteration(ctx, algorithm, state)  # noqa: E731

    # Jitted so that it is traced once: the shapes of its metrics (for the skipped
    # iterations' zeros) come from the same trace as the scan's body, which otherwise
    # doubles the time to trace a chunk (most of the MJX tasks' time before compiling).
    step = jax.jit(jax.vmap(one) if seeds_axis else one)

    def chunk(state: LoopState):
        skipped = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(step, state)[1])

        def guarded(state, _):
            done = state.iteration[0] if seeds_axis else state.iteration
            return jax.lax.cond(done < ctx.num_iterations, step, lambda s: (s, skipped), state)

        state, metrics = jax.lax.scan(guarded, state, None, length=ctx.config.log_every)
        if seeds_axis:
            metrics = jax.tree.map(lambda m: jnp.swapaxes(m, 0, 1), metrics)
        return state, metrics

    return chunk


def train(
    config: Config,
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    *,
    progress: Callable[[dict], None] | None = None,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
) -> TrainResult:
    """Runs ``config`` to the end and returns the archive, per-iteration metrics and state.

    ``env``: any Brax env following the contract of :mod:`edocs_jax.envs.base`; it replaces the one
    named by ``config.env``. ``resume``: with ``config.checkpoint_dir`` set, True continues
    from the latest checkpoint there (a missing one is an error), "auto" continues if there
    is one and starts afresh otherwise (for jobs that are restarted after preemption), and
    False starts afresh (an error if the folder already holds checkpoints, which a fresh run
    would mix with its own). A resumed run equals the uninterrupted one; see
    :mod:`edocs_jax.checkpoint` for what is saved and which config fields may differ.
    ``progress``: called on the host after every chunk with the latest metrics row (the
    command line's progress bar uses it). ``on_chunk(done, state)``: called after every
    chunk with the iterations done and the loop state (to read during the call: the next
    chunk takes its buffers); True stops the run there, saved (with ``checkpoint_dir``), and
    the result holds the iterations done (``finished`` False).

    Outputs between chunks, in this order: the checkpoint (every ``checkpoint_every``
    iterations, on a stop, and at the end), a line per iteration to ``config.metrics_path``
    (JSONL, appended and flushed, so a crash leaves whole lines), TensorBoard scalars when
    ``config.tensorboard_dir`` is set, the progress bar unless ``config.quiet``, and
    ``progress``. With a checkpoint folder, SIGINT (Ctrl-C) or SIGTERM ends the run after
    the chunk that is running, saves it, and raises
    :class:`~RunInterrupted`; ``resume=True`` continues it.

    This is the one-seed case of the host loop of :func:`edocs_jax.multi.train_seeds`
    (:func:`drive`), on the un-vmapped program.
    """

    run = drive(config, env, resume, None, on_chunk=on_chunk, progress=progress)
    return TrainResult(archive=jax.device_get(run.state.archive), metrics=run.metrics, **run.outcome())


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


def run_variants(
    ctx: Any, algorithm: Any, runs: int, arms: Sequence[Sequence[float]] | None, algos: Sequence[str] | None
) -> tuple[jax.Array, Any]:
    """Each run's bandit arms, (runs, m), and its ``Algorithm.run_data`` stacked over the runs
    (None where the algorithm has none), for :func:`drive`'s runs of several variants."""
    arms = [bandit_arms(ctx.config)] * runs if arms is None else arms
    if len(arms) != runs:
        raise ValueError(f"drive: {len(arms)} rows of arms for {runs} runs")
    algos = [algorithm.name] * runs if algos is None else algos
    if len(algos) != runs:
        raise ValueError(f"drive: {len(algos)} algorithms for {runs} runs")
    allowed = (algorithm.name, *algorithm.hosts)
    foreign = sorted({a for a in algos if a not in allowed})
    if foreign:
        raise ValueError(f"drive: the program of {algorithm.name} runs {', '.join(allowed)}, not {', '.join(foreign)}")
    data = None
    if algorithm.run_data is not None:
        per_run = [algorithm.run_data(ctx.config.replace(algo=a)) for a in algos]
        data = jax.tree.map(lambda *rows: jnp.stack(rows), *per_run)
    return jnp.asarray(arms, jnp.float32), data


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


class CompileSignals(StopSignals):
    """A ``with`` block around a run's compiling in which SIGINT and SIGTERM stop the run.

    The handler raises :class:`RunInterrupted` at once, and also notes the signal: a signal
    that lands while Python runs a garbage-collection callback (XLA registers one, and
    compiling collects) raises inside it, where Python prints the exception and drops it,
    and the run would go on as if no Ctrl-C had come. :meth:`check`, called between the
    compiling's steps, raises it again then. On other threads than the main one the block
    changes nothing (no handler can be set there)."""

    def _handle(self, signum: int, frame: Any) -> None:
        self.received = signum
        raise RunInterrupted(signum)

    def check(self) -> None:
        """Raises :class:`RunInterrupted` if a signal came (its first raise may have been dropped)."""
        if self.received is not None:
            raise RunInterrupted(self.received)

    def wait(self, future: concurrent.futures.Future, poll_s: float = 0.25) -> Any:
        """``future``'s result, checking for a signal while it is not done."""
        while True:
            self.check()
            try:
                return future.result(timeout=poll_s)
            except concurrent.futures.TimeoutError:
                continue

    def close(self) -> None:
        """Gives the signals back to the handlers there were (again: nothing), before the
        block ends: the loop's own :class:`StopSignals` takes them over."""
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
    :func:`train_seeds`.

    ``seeds``: None for one run of ``config.seed``, whose programs are the un-vmapped ones
    (sharded over ``config.devices``), so its results are a single run's bit for bit; a
    tuple for the seeds vmapped together, whose chunk length divides the budget (see the
    module's docstring). The program compiles in the background while the warm-up runs
    (:func:`~edocs_jax.train.start_run`), or the run continues from its checkpoint
    (:func:`~edocs_jax.train.restore_run`).

    After every chunk, in this order: the metrics rows are kept and passed to ``on_rows(rows)``
    (the chunk's rows: (iterations, ...) per name, or (iterations, S, ...) with ``seeds``);
    ``on_chunk(done, state)`` may ask to stop (True; ``state`` is valid during the call only,
    since the next chunk takes its buffers); the next chunk is dispatched, so that the device
    computes while the host does the rest; a checkpoint is saved when due, when stopping, and
    at the end (of a copy of the state as the chunk left it); the rows are streamed to JSONL
    and TensorBoard; the progress bar moves, and ``progress(latest)`` gets the latest row. A
    crash in the host's part loses only the chunk in flight: the last checkpoint is whole
    (orbax commits a step by renaming its finished folder). A SIGINT or SIGTERM during the loop (with a
    checkpoint folder) stops it as ``on_chunk`` does, then raises :class:`RunInterrupted`.

    ``arms``: with ``seeds``, the bandit's arms of each run (:func:`train_variants`); None:
    ``config``'s (``edocs_jax.config.bandit_arms``) for every run. ``algos``: with ``seeds``,
    each run's algorithm, ``config.algo`` or one it hosts (``Algorithm.hosts``), whose
    ``run_data`` the run starts from; None: ``config.algo`` for every run.
    """
    check_resume(config, resume)
    started = time.perf_counter()
    # From here to the loop (building, tracing, compiling) a signal stops the run; the loop's
    # own block (StopSignals) then lets a chunk end first.
    with CompileSignals() as interrupts:
        return _drive(config, env, resume, seeds, on_chunk, progress, arms, algos, on_rows, started, interrupts)


def _drive(
    config: Config,
    env: Any,
    resume: bool | Literal["auto"],
    seeds: tuple[int, ...] | None,
    on_chunk: Callable[[int, LoopState], bool | None] | None,
    progress: Callable[[dict], None] | None,
    arms: Sequence[Sequence[float]] | None,
    algos: Sequence[str] | None,
    on_rows: Callable[[dict[str, np.ndarray]], None] | None,
    started: float,
    interrupts: CompileSignals,
) -> Driven:
    """:func:`drive`'s body, with its signals block ``interrupts`` open until the loop starts."""
    seeds_axis = seeds is not None
    if seeds_axis:
        config = config.replace(seed=seeds[0])
    ctx, algorithm = build(config, env, num_seeds=len(seeds) if seeds_axis else 1)
    interrupts.check()
    config, total = ctx.config, ctx.num_iterations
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
    bar = None
    try:
        # In a run of several processes only process 0 writes the metrics and shows progress.
        writer = sharding_lib.is_writer()
        if config.tensorboard_dir is not None and writer:  # opened first: a missing package fails before compiling
            sinks.append(
                SeedsTensorBoardSink(config.tensorboard_dir, seeds)
                if seeds_axis
                else TensorBoardSink(config.tensorboard_dir)
            )
        signature = None
        if store is not None:
            signature = seeds_signature(ctx, seeds, arms, algos) if seeds_axis else checkpoint_lib.run_signature(ctx)
        abstract_state = lambda: jax.eval_shape(warm_fn, keys)  # noqa: E731
        with CompileNotice(enabled=not config.quiet):
            restored = restore_run(store, signature, resume, keys, abstract_state, chunk_fn, timings, seeds_axis)
            interrupts.check()
            state, history, compiling = start_run(ctx, warm_fn, chunk_fn, keys, restored, timings)
            done = last_saved = iterations_done(state, seeds_axis)
            chunk = interrupts.wait(compiling)
            interrupts.check()
            interrupts.close()
        timings["to_compiled_loop_s"] = time.perf_counter() - started
        # The JSONL stream opens once the loop is ready to run: a run stopped while it
        # compiles leaves no empty metrics file behind.
        if config.metrics_path is not None and writer:
            path, rows = config.metrics_path, history.rows()
            sinks.insert(0, SeedsJsonlSink(path, rows, seeds) if seeds_axis else JsonlSink(path, rows))
        bar = None if config.quiet or not writer else ProgressBar(total, done)
        start = time.perf_counter()
        stop = False
        host_gap = 0.0
        with StopSignals(enabled=store is not None) as signals:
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
                stop = done < total and (asked or signals.received is not None)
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
