"""The public functions of a run: ``train``, ``train_seeds``, ``train_variants``.

- :func:`train` runs one config to its end and returns a :class:`TrainResult`: the final
  archive, one metrics row per iteration, the final loop state, the resolved config.
- :func:`train_seeds` runs one config for several seeds vmapped in one compiled program (as
  PureJaxRL does): the warm-up and the chunk are vmapped over the keys
  ``jax.random.key(seed)``, the keys ``train`` itself uses, so seed i of the result equals
  ``train(config.replace(seed=seeds[i]))`` up to floating-point reassociation in the batched
  kernels. Every seed runs the same number of iterations (the budget is static), so the
  chunks stay in step; rollouts of all seeds share one vmap, which on an accelerator widens
  the batch from K·2n episodes to seeds·K·2n, what fills it.
- :func:`train_variants` runs configs that differ only in data (Table 5's fixed λ; Vanilla ES
  beside NSR-ES) times several seeds in one program.

Each builds its batch of runs once (:class:`~edocs_jax.batch.RunBatch`: one plain run, one
member per seed, one per config and seed) and runs it through the one host loop,
:func:`edocs_jax.driver.drive`. Checkpoints (``Config.checkpoint_dir``) hold the state of
all the runs and their metrics, with the seeds (and each variant's arms and algorithm) in
the run's signature, so a resume continues the same runs (bit for bit on the CPU) and
refuses any other. A run stopped by SIGINT or SIGTERM raises
:class:`~edocs_jax.driver.RunInterrupted` after saving its checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import numpy as np

from edocs_jax import selection
from edocs_jax.batch import RunBatch
from edocs_jax.config import Config, bandit_arms
from edocs_jax.containers.archive import Archive
from edocs_jax.driver import Driven, drive
from edocs_jax.state import LoopState

# -- one run -----------------------------------------------------------------------------------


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
    when the device waits for the host; ``dispatch_s``: the seconds inside the chunk calls
    themselves, near 0 where a call returns before its chunk runs (the CPU), but most of the
    loop where it returns only once the chunk is about done (the H100: MJX's while loops; the
    host's work after the call, checkpoints and sinks, then does not overlap the device).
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


def check_config(config: Any, function: str) -> None:
    """Raises ``TypeError`` saying that ``function`` takes a :class:`Config` when ``config`` is
    something else (an env name, a dict of fields)."""
    if isinstance(config, Config):
        return
    if isinstance(config, str):
        hint = f"; for the env {config!r}: {function}(Config(env={config!r}))"
    elif isinstance(config, dict):
        hint = f"; for a dict of fields: {function}(Config(**fields))"
    else:
        hint = ""
    shown = repr(config)
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    raise TypeError(f"{function} takes an edocs_jax.Config, got {type(config).__name__} {shown}{hint}")


def train(
    config: Config,
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    *,
    progress: Callable[[dict], None] | None = None,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
) -> TrainResult:
    """Runs ``config`` to its end: the archive, per-iteration metrics and the final state.

    Outputs between chunks, in this order: the checkpoint (every ``checkpoint_every``
    iterations, on a stop, and at the end), a line per iteration to ``config.metrics_path``
    (JSONL, appended and flushed, so a crash leaves whole lines), TensorBoard scalars when
    ``config.tensorboard_dir`` is set, the progress bar unless ``config.quiet``, and
    ``progress``. With a checkpoint folder, SIGINT (Ctrl-C) or SIGTERM ends the run after
    the chunk that is running, saves it, and raises :class:`~RunInterrupted`; ``resume=True``
    continues it. A resumed run equals the uninterrupted one; see :mod:`edocs_jax.checkpoint`
    for what is saved and which config fields may differ.

    The run is a batch of one unstacked member (:meth:`edocs_jax.batch.RunBatch.single`)
    through the host loop of every run (:func:`edocs_jax.driver.drive`): the un-vmapped
    program, sharded over ``config.devices``, so its results are a single run's bit for bit.

    Args:
      config: the run's config.
      env: any Brax env following the contract of :mod:`edocs_jax.envs.base`; it replaces the
        one named by ``config.env``.
      resume: with ``config.checkpoint_dir`` set, True continues from the latest checkpoint
        there (a missing one is an error), "auto" continues if there is one and starts afresh
        otherwise (for jobs restarted after preemption), False starts afresh (an error if the
        folder already holds checkpoints, which a fresh run would mix with its own).
      progress: called on the host after every chunk with the latest metrics row (the command
        line's progress bar uses it).
      on_chunk: ``on_chunk(done, state)``, called after every chunk with the iterations done
        and the loop state (to read during the call: the next chunk takes its buffers); True
        stops the run there, saved (with ``checkpoint_dir``).

    Returns:
      The :class:`TrainResult`; ``finished`` is False where ``on_chunk`` stopped the run.
    """
    check_config(config, "train")
    run = drive(config, env, resume, RunBatch.single(config.seed), on_chunk=on_chunk, progress=progress)
    return TrainResult(archive=jax.device_get(run.state.archive), metrics=run.metrics, **run.outcome())


# -- seeds side by side ------------------------------------------------------------------------


@dataclasses.dataclass
class SeedsResult:
    """Results of :func:`train_seeds`, every array with a leading axis over ``seeds``.

    ``metrics``: a dict of arrays (S, iterations, ...); ``archive``: the final archives
    (NumPy, stacked); ``state``: the final loop states (device arrays, stacked);
    ``config``: the resolved config (its ``seed`` is the first seed's); ``timings``: warm-up,
    compile, loop and checkpoint seconds for the whole batch.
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
        """Seed ``seeds[i]``'s run as a :class:`~edocs_jax.api.TrainResult`."""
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


def train_seeds(
    config: Config,
    seeds: Sequence[int],
    env: Any = None,
    resume: bool | Literal["auto"] = False,
    on_chunk: Callable[[int, LoopState], bool | None] | None = None,
    *,
    progress: Callable[[dict], None] | None = None,
    on_rows: Callable[[dict], None] | None = None,
) -> SeedsResult:
    """Runs ``config`` once per seed of ``seeds``, all seeds vmapped in one program.

    The batch has one member per seed (:class:`edocs_jax.batch.RunBatch`), each starting from
    the key ``jax.random.key(seed)`` that :func:`train` starts from. With
    ``config.checkpoint_dir`` set, the stacked loop state of all seeds and their metrics are
    saved every ``checkpoint_every`` iterations and at the end, as :func:`train` does for one
    seed; a resume continues from the latest checkpoint, which must be of the same config
    and the same seeds. The outputs are :func:`train`'s: ``metrics_path`` gets a line per
    iteration and seed (with a ``seed`` field), ``tensorboard_dir`` a sub-folder ``seed<s>``
    per seed, the progress bar (unless ``quiet``) the env steps of all seeds, the best
    seed's reward and the smallest archive; SIGINT and SIGTERM stop the run after its chunk
    with a checkpoint saved (:class:`RunInterrupted`).

    Args:
      config: the runs' config (``config.seed`` is ignored).
      seeds: the seeds, at least one.
      env: as :func:`train`'s.
      resume: True, False or "auto", as :func:`train`'s.
      on_chunk: ``on_chunk(done, state)``, called after every chunk with the iterations done
        and the stacked loop state (valid during the call only); True stops the run there,
        saved (with ``checkpoint_dir``): how a caller with a wall-clock budget stops a run
        that a later call resumes.
      progress: called after every chunk with the latest metrics row, each value (S, ...).
      on_rows: called after every chunk, before ``on_chunk``, with all of the chunk's metrics
        rows, (iterations, S, ...) per name (for what a row of the next chunk says about the
        state ``on_chunk`` saw: the ``cluster_labels`` of the selection that clustered it).

    Returns:
      The :class:`SeedsResult`, every array with a leading axis over ``seeds``; ``finished``
      is False where ``on_chunk`` stopped the run.
    """
    check_config(config, "train_seeds")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_seeds needs at least one seed")
    run = drive(config, env, resume, RunBatch(seeds), on_chunk=on_chunk, progress=progress, on_rows=on_rows)
    return _seeds_result(run, seeds)


def _seeds_result(run: Driven, seeds: tuple[int, ...], members: slice = slice(None), config: Config | None = None
                  ) -> SeedsResult:
    """The :class:`SeedsResult` of ``members`` of a stacked batch's run (all by default);
    ``config``: the result's (None: the run's)."""
    state = run.state if members == slice(None) else jax.tree.map(lambda x: x[members], run.state)
    return SeedsResult(
        seeds=seeds,
        metrics={k: np.swapaxes(v, 0, 1)[members].copy() for k, v in run.metrics.items()},
        archive=jax.device_get(state.archive),
        **{**run.outcome(), "state": state, "config": run.config if config is None else config},
    )


# -- runs that differ only in data, in one program ----------------------------------------------

VARIANT_FIELDS = ("fixed_lambda",)
"""Config fields in which the runs of :func:`train_variants` may differ: each is data of the
loop state (``fixed_lambda``: the bandit's arms, ``edocs_jax.config.bandit_arms``), not of
the compiled program. ``algo`` may differ too where one algorithm's program hosts the others
(``Algorithm.hosts``: NSR-ES's runs Vanilla ES), :func:`program_algorithm`."""


def program_algorithm(configs: Sequence[Config]) -> str:
    """The algorithm whose program runs every config: their one ``algo``, or the one among
    them that hosts all the others (``Algorithm.hosts``); a ValueError naming what can share."""
    algos = list(dict.fromkeys(config.algo for config in configs))
    for name in algos:
        if all(a == name or a in selection.get(name).hosts for a in algos):
            return name
    shared = [f"{a} with {', '.join(alg.hosts)}" for a, alg in selection.ALGORITHMS.items() if alg.hosts]
    raise ValueError(
        f"train_variants: {', '.join(algos)} cannot run in one program; algorithms that can: "
        f"{'; '.join(shared) or 'none'} (run the others separately)"
    )


def check_variants(configs: Sequence[Config]) -> str:
    """Refuses configs that differ in anything but :data:`VARIANT_FIELDS` and a hosted
    ``algo``, naming the fields; returns the algorithm whose program runs them all."""
    if not configs:
        raise ValueError("train_variants needs at least one config")
    host = program_algorithm(configs)
    unset = {name: None for name in VARIANT_FIELDS}
    unset["seed"] = 0  # the seeds are train_variants' own argument
    unset["algo"] = configs[0].algo  # checked by program_algorithm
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
    return host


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
    against the bandit) and in an ``algo`` that another's program hosts (Vanilla ES beside
    NSR-ES, :func:`program_algorithm`), which the loop holds as data, so the V·S runs share one
    compilation and one batch of rollouts (V·S·K·2n episodes a generation: what fills a
    large accelerator). Run (v, s) is member v·S + s of the batch: it starts from the key
    ``jax.random.key(seeds[s])`` and the bandit arms (and the host's ``run_data``) of
    ``configs[v]``, exactly what ``train_seeds(configs[v], seeds)`` starts from, so its result
    equals that run's up to floating-point reassociation in the batched kernels (bit for bit
    on the CPU where the batch does not change the reduction order). A hosted run's
    ``state.algo`` is the host's kind of state (a Vanilla ES run's one agent is agent 0 of
    NSR-ES's population). Checkpoints (``configs[0].checkpoint_dir``) hold all V·S runs, with
    the seeds and every run's arms and algorithm in the signature.

    Args:
      configs: the variants (a lone config is a list of one).
      seeds: the seeds of every variant, at least one.
      env: as :func:`train`'s.
      resume: as :func:`train_seeds`'.
      on_chunk: as :func:`train_seeds`', with the state of all V·S runs.
      progress: as :func:`train_seeds`', each value (V·S, ...).

    Returns:
      One :class:`SeedsResult` per config, in order.
    """
    configs = [configs] if isinstance(configs, (Config, str)) else list(configs)
    for config in configs:
        check_config(config, "train_variants")
    host = check_variants(configs)
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("train_variants needs at least one seed")
    runs = [(config, seed) for config in configs for seed in seeds]
    algos = None if all(config.algo == host for config in configs) else [config.algo for config, _ in runs]
    batch = RunBatch(tuple(s for _, s in runs), arms=[bandit_arms(config) for config, _ in runs], algos=algos)
    run = drive(
        configs[0].replace(algo=host, **{name: None for name in VARIANT_FIELDS}), env, resume, batch,
        on_chunk=on_chunk, progress=progress,
    )
    return [
        _seeds_result(
            run, seeds, slice(v * len(seeds), (v + 1) * len(seeds)),
            run.config.replace(algo=config.algo, **{name: getattr(config, name) for name in VARIANT_FIELDS}),
        )
        for v, config in enumerate(configs)
    ]


__all__ = [
    "VARIANT_FIELDS",
    "SeedsResult",
    "TrainResult",
    "check_variants",
    "program_algorithm",
    "summary",
    "train",
    "train_seeds",
    "train_variants",
]
