"""A command's runs: the main run into its results folder, the comparison run at the same
budget (``--compare``), and the summary of both. Every main run can be resumed (its
checkpoints in its results folder unless ``--checkpoint-dir`` says elsewhere); a finished
one is shown rather than run again.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from edocs_jax.cli import folders, messages
from edocs_jax.cli.flags import Main, UsageError, flag_words, parse
from edocs_jax.config import Config
from edocs_jax.report import display_name

# Envs cheap enough that the main job's comparison run costs seconds (``--compare auto``).
COMPARE_AUTO_ENVS = ("point_maze",)


@dataclasses.dataclass
class Training:
    """Which run is training, for the line a stop prints (``edocs_jax.cli.entry``).

    Set as a run starts to train and cleared when it returns; a run that raises leaves it set.
    """

    active: bool = False
    """A run is training (else a stop came before a run, or while one wrote its results)."""
    checkpoint_dir: str | None = None
    """The main run's checkpoint folder."""
    comparison: str | None = None
    """The comparison run's algorithm, once it trains (None: the main run's turn)."""


def run(argv: list[str], training: Training | None = None) -> Path:
    """Parses ``argv``, trains its run (and the comparison run), prints the summary.

    Args:
        argv: the command line's arguments, without the program.
        training: noted as each run trains, for the entry point's line on a stop.

    Returns:
        The main run's results folder.

    Raises:
        UsageError: a mistake on the command line.
        KeyboardInterrupt: a stop (:class:`edocs_jax.stopping.RunInterrupted` from a run).
    """
    from edocs_jax import distributed
    from edocs_jax.program import make_env

    training = Training() if training is None else training
    args, config = parse(argv)
    _join_processes(args)
    try:
        env = make_env(config)
    except (ValueError, RuntimeError) as error:  # a backend the task or this machine cannot run
        raise UsageError(str(error)) from None
    import jax

    note = messages.cpu_note(config.env, jax.default_backend())
    if note is not None:
        print(note, file=sys.stderr, flush=True)
    other = _compare_algo(args.compare, config)
    folders.check_folder("--results-dir", args.results_dir)
    resume = "auto" if args.auto_resume else args.resume
    out, final, paths = _run_one(args, config, env, resume, training)
    summary = [messages.summary_line(config, final)]
    comparison = None
    if other is not None:
        # The same budget: the same ES generations in all (selection.num_iterations).
        baseline = config.replace(algo=other, fixed_lambda=None, clustering="kmeans", metrics_path=None)
        baseline_out, baseline_final, _ = _run_one(args, baseline, env, False, training, comparison=True)
        summary.append(messages.summary_line(baseline, baseline_final, ", at the same budget,"))
        comparison = (other, baseline_out)
        if distributed.is_writer():
            paths["comparison_png"] = _write_comparison(out, baseline_out, env)
    if not distributed.is_writer():
        print(f"Process {jax.process_index()} of {jax.process_count()}: done; process 0 writes the results in {out}/.")
        return out
    messages.print_results(summary, config.algo, out, paths, comparison)
    return out


def _compare_algo(choice: str, config: Config) -> str | None:
    """The algorithm of the comparison run.

    Args:
        choice: ``--compare``: an algorithm, "none", or "auto".
        config: the main run's config.

    Returns:
        The algorithm, or None for none (also when it is the main run's).
    """
    from edocs_jax.selection import ALGORITHMS

    if choice == "auto":
        choice = "vanilla_es" if config.env in COMPARE_AUTO_ENVS else "none"
    if choice == "none" or choice == config.algo:
        return None
    if choice not in ALGORITHMS:
        raise UsageError(f"--compare {choice!r}: must be auto, none, or one of {', '.join(sorted(ALGORITHMS))}")
    return choice


def _run_one(
    args: Main, config: Config, env: Any, resume: bool | str, training: Training, *, comparison: bool = False
) -> tuple[Path, dict[str, Any], dict[str, Path]]:
    """Trains ``config`` into its own results folder, or shows the finished run there.

    Args:
        args: the command line's flags.
        config: the run's config.
        env: its env.
        resume: True (``--resume``), "auto" (``--auto-resume``) or False.
        training: noted as the run trains.
        comparison: the comparison run: no checkpoints, and finished results reused as they
            are (the same config and seed give the same result).

    Returns:
        The results folder, the final metrics row and the result files.
    """
    from edocs_jax import checkpoint, distributed, report
    from edocs_jax.api import train
    from edocs_jax.program import resolve

    try:
        resolved = resolve(config, env)
    except ValueError as error:
        raise UsageError(str(error)) from None
    out = folders.run_folder(args.results_dir, resolved, None if comparison else args.name)
    default_checkpoints = out / "checkpoints"
    if comparison:
        config = config.replace(checkpoint_dir=None)
    elif config.checkpoint_dir is None:  # every main run can be resumed
        config = config.replace(checkpoint_dir=str(default_checkpoints))
    if config.metrics_path is None or comparison:
        config = config.replace(metrics_path=str(out / "metrics.jsonl"))
    default = config.checkpoint_dir == str(default_checkpoints)
    if report.is_finished(out):  # shown, not resumed: its last checkpoint would run no iteration
        if comparison:
            return out, report.final_metrics(out), {}
        if not args.overwrite:
            refusal = folders.finished_run_message(out, resolved)
            if refusal is not None:
                raise UsageError(refusal)
            print(
                f"{out}/ already holds the finished results of this run (the same config and seed give the same "
                "result); --overwrite runs it again.",
                flush=True,
            )
            return out, report.final_metrics(out), folders.existing_results(out)
        folders.clear_results(out, default_checkpoints)
    elif args.overwrite and default and not resume:  # an unfinished run's checkpoints, replaced as asked
        folders.clear_results(out, default_checkpoints)
    try:
        folders.check_output_folders(config)
        if default and resume and not checkpoint.steps(default_checkpoints):
            folders.check_changed_config(args.results_dir, resolved, out, resume)
        folders.check_checkpoints(config, resume, default)
        _check_devices(resolved)
    except UsageError:
        if out.is_dir() and not any(out.iterdir()):  # made for the metrics stream: a refused run leaves nothing
            out.rmdir()
        raise
    print(messages.budget_line(resolved), flush=True)
    training.active = True
    if comparison:
        training.comparison = config.algo
    else:
        training.checkpoint_dir = config.checkpoint_dir
    try:
        result = train(config, env, resume=resume)
    except BaseException as error:
        saved = checkpoint.steps(config.checkpoint_dir) if config.checkpoint_dir is not None else []
        if not saved and distributed.is_writer():
            folders.remove_unresumable(out, config)
        mistake = _run_mistake(error)
        if mistake is not None:
            raise UsageError(mistake) from None
        raise
    training.active = False
    final = {k: v[-1] for k, v in result.metrics.items() if v.ndim == 1}
    if not distributed.is_writer():  # a run of several processes: process 0 writes its results
        return out, final, {}
    paths = report.write_results(result, env, out)
    if config.metrics_path is not None:
        paths = {"metrics_jsonl": Path(config.metrics_path), **paths}
    return out, final, paths


def _run_mistake(error: BaseException) -> str | None:
    """The line for a run that failed for a reason the user can fix (a checkpoint of another
    run, a run too large, out of memory); None for any other error, or a stop."""
    from edocs_jax import sizes
    from edocs_jax.checkpoint import CheckpointError

    if isinstance(error, (CheckpointError, sizes.RunTooLarge)):
        return flag_words(str(error))
    return messages.out_of_memory_line(error)


def _check_devices(config: Config) -> None:
    """Refuses a ``--devices`` that cannot split the run's rollouts on this machine (before anything compiles)."""
    from edocs_jax import sharding
    from edocs_jax.selection import get

    batch = get(config.algo).num_parents(config) * 2 * config.num_pairs
    try:
        sharding.resolve_devices(config.devices, batch)
    except ValueError as error:
        raise UsageError(str(error).replace("Config.devices = ", "--devices ")) from None


def _join_processes(args: Main) -> None:
    """Joins the run of several processes that ``--coordinator-address``, ``--num-processes`` and
    ``--process-id`` name (or the environment, :mod:`edocs_jax.distributed`); one line if it can't."""
    from edocs_jax import distributed

    given = {"coordinator_address": args.coordinator_address, "num_processes": args.num_processes,
             "process_id": args.process_id}
    given = {name: value for name, value in given.items() if value is not None}
    settings = dataclasses.replace(distributed.Distributed.from_environ(), **given) if given else None
    try:
        distributed.initialize_distributed(settings=settings)
    except (ValueError, RuntimeError) as error:
        raise UsageError(str(error)) from None


def _write_comparison(out: Path, baseline_out: Path, env: Any) -> Path:
    """Writes ``comparison.png`` in ``out``: the main run's archive beside the comparison run's.

    Args:
        out: the main run's results folder.
        baseline_out: the comparison run's.
        env: their env.

    Returns:
        The file's path. Each archive is read from its folder's ``archive.json``; both share
        one colour scale.
    """
    from edocs_jax import report

    runs = []
    for folder in (out, baseline_out):
        stored = json.loads((folder / "archive.json").read_text())
        name = display_name(stored["config"]["algo"])
        runs.append((name, np.asarray(stored["descriptors"], float).reshape(len(stored["rewards"]), -1),
                     np.asarray(stored["rewards"], float)))
    config = json.loads((out / "archive.json").read_text())["config"]
    title = f"{runs[0][0]} and {runs[1][0]} at the same budget on {config['env']}, seed {config['seed']}"
    path = out / "comparison.png"
    report.atomic_write(path, report.figure_png(report.comparison_figure(runs, env, title)))
    return path


__all__ = ["COMPARE_AUTO_ENVS", "Training", "run"]
