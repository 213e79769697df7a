"""A run's metrics on the host: kept, streamed and shown between compiled chunks.

The compiled loop returns one row of metrics per iteration (:func:`edocs_jax.loop.iteration_metrics`);
between chunks the host keeps them (:class:`MetricsHistory`, whose rows checkpoints store),
streams them to a JSONL file (:class:`JsonlSink`) and to TensorBoard
(:class:`TensorBoardSink`), and shows the latest on a progress bar (:class:`ProgressBar`,
which the command line and sweeps use for their own runs too). The host loop of every
run (:func:`edocs_jax.driver.drive`) opens the outputs a config asks for; a run of seeds
vmapped together streams a line per iteration and seed (:class:`SeedsJsonlSink`) and a
TensorBoard run per seed (:class:`SeedsTensorBoardSink`). Results written after a run are
:mod:`edocs_jax.report`'s.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from edocs_jax.report import atomic_write, to_jsonable


class MetricsHistory:
    """The per-iteration metrics of a run, in host arrays of the run's full length.

    The arrays are allocated once, at the first rows, for all ``num_iterations`` rows, and
    filled in place: keeping each chunk's own arrays instead would hold one small buffer
    per metric per chunk for the whole run (measured: about 2 MB per 1 000 iterations at
    chunks of 10 on CPU, where device_get shares the device buffers).
    """

    def __init__(self, num_iterations: int, rows: Mapping[str, np.ndarray] | None = None):
        self.capacity = num_iterations
        self.count = 0
        self.arrays: dict[str, np.ndarray] = {}
        if rows:
            self.extend(rows)

    def extend(self, rows: Mapping[str, np.ndarray]) -> None:
        """Appends rows (arrays with one row per iteration, the same names every time)."""
        if not rows:
            return
        n = len(next(iter(rows.values())))
        if not self.arrays:
            self.arrays = {
                k: np.empty((self.capacity, *np.shape(v)[1:]), np.asarray(v).dtype) for k, v in rows.items()
            }
        if self.count + n > self.capacity:
            raise ValueError(f"{self.count + n} rows of metrics for a run of {self.capacity} iterations")
        for k, v in rows.items():
            self.arrays[k][self.count : self.count + n] = v
        self.count += n

    def rows(self) -> dict[str, np.ndarray]:
        """The rows so far, per name (views, not copies; {} before any)."""
        return {k: v[: self.count] for k, v in self.arrays.items()}


class CompileNotice:
    """One line on stderr while a run compiles, its seconds counting up on a terminal
    (``compiling the warm-up and the loop … 00:12``), left in place when done: the tens of
    seconds before the first progress bar are XLA compiling, not a hang.

    Use it as a context manager around the compiling; ``enabled=False`` shows nothing.
    """

    def __init__(self, desc: str = "compiling the warm-up and the loop (XLA, once per process)", enabled: bool = True):
        import sys
        import threading

        self.bar = None
        self.stop = threading.Event()
        self.thread = None
        if not enabled:
            return
        self.bar = tqdm(total=None, desc=desc, bar_format="{desc} … {elapsed}", leave=True, dynamic_ncols=True)
        if sys.stderr.isatty():  # a log file gets the first and the last line only
            self.thread = threading.Thread(target=self._tick, daemon=True, name="edocs-compile-notice")
            self.thread.start()

    def _tick(self) -> None:
        while not self.stop.wait(0.5):
            self.bar.refresh()

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join()
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> CompileNotice:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class ProgressBar:
    """A tqdm bar: iterations (or runs, for a sweep), env steps, env steps/s, best reward,
    archive size.

    ``update(n, latest, **extra)`` advances by ``n`` and shows what ``latest`` (a metrics
    row, or any dict) has of ``env_steps``, ``best_reward`` and ``archive_size``, and the
    ``extra`` values (a sweep's run name, say); a value stays shown until an update brings
    a new one, so a sweep can pass its own summary, or nothing. The env-step rate is
    measured from the second update that has ``env_steps`` on, since the first includes
    compilation. Use it as a context manager or call :meth:`close`. For example, over the
    runs of a sweep::

        with ProgressBar(len(runs), unit="run", desc="sweep") as bar:
            for run in runs:
                result = train(run.config.replace(quiet=True))
                bar.update(1, {"best_reward": result.metrics["best_reward"][-1]}, run=run.name)
    """

    def __init__(
        self,
        total: int,
        initial: int = 0,
        *,
        desc: str | None = None,
        unit: str = "it",
        leave: bool = True,
        position: int | None = None,
    ):
        self.bar = tqdm(
            total=total, initial=initial, desc=desc, unit=unit, leave=leave, position=position, dynamic_ncols=True
        )
        self.start, self.steps0 = time.perf_counter(), None
        self.postfix: dict[str, Any] = {}

    def update(self, n: int = 1, latest: Mapping[str, Any] | None = None, **extra: Any) -> None:
        """Advances the bar by ``n`` and shows the latest values."""
        postfix = self.postfix
        latest = latest or {}
        if "env_steps" in latest:
            steps = float(latest["env_steps"])
            postfix["env_steps"] = f"{steps:.3g}"
            if self.steps0 is None:  # no rate yet: the first update's time includes compilation
                self.steps0, self.start = steps, time.perf_counter()
            else:
                rate = (steps - self.steps0) / max(time.perf_counter() - self.start, 1e-9)
                postfix["steps_per_s"] = f"{rate:.3g}"
        if "best_reward" in latest:
            postfix["best"] = f"{float(latest['best_reward']):.4g}"
        if "archive_size" in latest:
            postfix["archive"] = int(latest["archive_size"])
        for name, value in extra.items():
            postfix[name] = f"{value:.4g}" if isinstance(value, (float, np.floating)) else value
        self.bar.set_postfix(postfix, refresh=False)
        self.bar.update(n)

    def write(self, message: str) -> None:
        """Prints a line above the bar."""
        self.bar.write(message)

    def close(self) -> None:
        self.bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def metrics_lines(rows: Mapping[str, np.ndarray]) -> str:
    """Metrics rows (arrays with one row per iteration) as JSON lines, one per iteration.

    Vector metrics become lists; NaN and inf become null (JSON has neither).
    """
    names = list(rows)
    count = len(rows[names[0]]) if names else 0
    lines = []
    for i in range(count):
        row = {name: to_jsonable(np.asarray(rows[name][i])) for name in names}
        lines.append(json.dumps(row, allow_nan=False) + "\n")
    return "".join(lines)


class JsonlSink:
    """Streams metrics to a JSONL file, one line per iteration.

    On opening, the file is rewritten atomically with the rows the run starts from (none
    for a fresh run, the checkpoint's for a resumed one), so it never holds iterations
    that a resumed run redoes. Each chunk's lines are then appended in one write,
    flushed and fsynced: a crash leaves whole lines (at most the last, unterminated, is
    partial if the machine itself fails mid-write).
    """

    def __init__(self, path: str | os.PathLike, rows: Mapping[str, np.ndarray]):
        self.path = Path(path)
        atomic_write(self.path, metrics_lines(rows) if rows else "")
        self.file = open(self.path, "a")  # noqa: SIM115 - closed by close()

    def write(self, rows: Mapping[str, np.ndarray]) -> None:
        self.file.write(metrics_lines(rows))
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


class TensorBoardSink:
    """Scalar metrics to TensorBoard event files (tensorboardX), step = iteration."""

    def __init__(self, logdir: str | os.PathLike):
        try:
            from tensorboardX import SummaryWriter
        except ImportError as error:
            raise ImportError(
                f"Config.tensorboard_dir = {os.fspath(logdir)!r} needs the tensorboardX package, which is not "
                "installed: pip install tensorboardX (or leave tensorboard_dir None; metrics_path writes JSONL)"
            ) from error
        self.writer = SummaryWriter(logdir=os.fspath(logdir))

    def write(self, rows: Mapping[str, np.ndarray]) -> None:
        iterations = np.asarray(rows["iteration"])
        for name, values in rows.items():
            values = np.asarray(values)
            if name == "iteration" or values.ndim != 1:
                continue
            for step, value in zip(iterations.tolist(), values.tolist(), strict=True):
                self.writer.add_scalar(name, value, global_step=int(step))
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def with_seed_column(rows: Mapping[str, np.ndarray], seeds: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Rows of seeds run together, (iterations, S, ...) per name, as one row per iteration and
    seed (iteration-major, then the seeds in order), with a ``seed`` column first."""
    if not rows:
        return {}
    count = len(next(iter(rows.values())))
    flat = {"seed": np.tile(np.asarray(seeds), count)}
    for name, values in rows.items():
        values = np.asarray(values)
        flat[name] = values.reshape(count * len(seeds), *values.shape[2:])
    return flat


class SeedsJsonlSink(JsonlSink):
    """:class:`JsonlSink` for seeds run together: a line per iteration and seed, each with
    its ``seed``, from rows (iterations, S, ...)."""

    def __init__(self, path: str | os.PathLike, rows: Mapping[str, np.ndarray], seeds: tuple[int, ...]):
        self.seeds = tuple(seeds)
        super().__init__(path, with_seed_column(rows, self.seeds))

    def write(self, rows: Mapping[str, np.ndarray]) -> None:
        super().write(with_seed_column(rows, self.seeds))


class SeedsTensorBoardSink:
    """TensorBoard for seeds run together: the event files of seed ``s`` in ``<logdir>/seed<s>``,
    which TensorBoard shows as one run per seed."""

    def __init__(self, logdir: str | os.PathLike, seeds: tuple[int, ...]):
        self.sinks: list[TensorBoardSink] = []
        for seed in seeds:
            self.sinks.append(TensorBoardSink(Path(logdir) / f"seed{seed}"))

    def write(self, rows: Mapping[str, np.ndarray]) -> None:
        for i, sink in enumerate(self.sinks):
            sink.write({name: np.asarray(values)[:, i] for name, values in rows.items()})

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()
