"""The command line's flags: :class:`Main`'s fields and :class:`edocs_jax.Config`'s, parsed
by tyro from the defaults of ``--paper`` (or Config's), and a mistake in them
(:class:`UsageError`), in the command line's words.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from edocs_jax import config as config_lib
from edocs_jax.cli import helptext
from edocs_jax.config import Config


class UsageError(Exception):
    """A mistake on the command line: shown as a one-line error, without a traceback."""


@dataclasses.dataclass(frozen=True)
class Main:
    """Train with EDO-CS (or a baseline) and write metrics, the archive and plots."""

    config: tyro.conf.OmitArgPrefixes[Config] = dataclasses.field(default_factory=Config)
    """The run's settings: the fields of edocs_jax.Config."""
    paper: bool = False
    """Start from the paper's settings for --env (Tables 3-4: Config.paper); any other flag overrides them."""
    results_dir: Path = Path("results")
    """Folder under which this run's results folder is made."""
    name: str | None = None
    """This run's results folder under --results-dir; default: <env>_<algo>_seed<seed>-<config hash>."""
    overwrite: bool = False
    """Run again even if the results folder holds a finished run of this config, replacing its results
    (a comparison run's finished results are reused: they would come out the same)."""
    compare: str = "auto"
    """A second algorithm run at the same budget, for the summary: an algorithm name, "none", or
    "auto" (Vanilla ES on the point maze, where it takes seconds; none elsewhere)."""
    resume: bool = False
    """Continue from the latest checkpoint in --checkpoint-dir (default: the results folder's
    checkpoints/); an error if there is none."""
    auto_resume: bool = False
    """Continue from the latest checkpoint if there is one, else start afresh: the same command
    line serves the first start and every restart after preemption."""
    coordinator_address: str | None = None
    """One run over several processes (one per host or GPU): process 0's host:port, given to every
    process with --num-processes and --process-id (under Slurm or Open MPI, set EDOCS_DISTRIBUTED=1
    instead and all three are found)."""
    num_processes: int | None = None
    """The number of processes of a run over several processes (see --coordinator-address)."""
    process_id: int | None = None
    """This process's id, 0 to --num-processes - 1; process 0 writes the results."""


def parse(argv: list[str]) -> tuple[Main, Config]:
    """The command line's flags, parsed; tyro reports a bad flag or value itself (exit 2).

    Args:
        argv: the arguments, without the program.

    Returns:
        The flags (their ``results_dir`` a Path) and the run's Config (``flags.config``).

    Raises:
        UsageError: a mistake tyro cannot see (an env that cannot run, ``--paper`` for a
            task without settings, an empty ``--results-dir``).
    """
    _check_env_flag(argv)
    defaults = _preset_defaults(argv)
    args = tyro.cli(Main, default=Main(config=defaults), args=argv, prog=program_name(), registry=_readings(defaults))
    if not str(args.results_dir).strip():
        raise UsageError(f"--results-dir {str(args.results_dir)!r}: name a folder (made if missing); the default is "
                         "results, '.' is the working directory")
    args = dataclasses.replace(args, results_dir=Path(args.results_dir))
    return args, args.config


def _preset_defaults(argv: list[str]) -> Config:
    """The defaults the flags override: Config's, or with ``--paper`` the paper's for ``--env``."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--paper", action="store_true")
    pre.add_argument("--env", default=Config.env)
    known, _ = pre.parse_known_args(argv)
    if not known.paper:
        return Config()
    from edocs_jax.presets import paper_settings, tasks

    try:
        return Config(**paper_settings(known.env))
    except ValueError:
        raise UsageError(
            f"--paper: the paper has no settings for --env {known.env}; it trains on: {', '.join(tasks())}"
        ) from None


def program_name() -> str:
    """How the user ran the command line, for its help and its errors.

    Returns:
        ``edocs-train`` (the installed script), else ``python -m edocs_jax``.
    """
    script = os.path.basename(sys.argv[0]) if sys.argv else ""
    return "edocs-train" if script == "edocs-train" else "python -m edocs_jax"


# -- how tyro reads Main and Config ------------------------------------------------------------

# Config's fields whose meaning differs on the command line, where every run has a results folder.
CLI_HELP = {
    "checkpoint_dir": "Folder of the run's checkpoints (orbax); None: the results folder's checkpoints/. --resume "
                      "continues from the latest one.",
    "checkpoint_every": "Iterations between checkpoints (and one at the end), a multiple of --log-every (checkpoints "
                        "fall on chunk ends); None: the first multiple of --log-every from 10.",
    "metrics_path": "A JSONL file that gets one line of metrics per iteration as the run goes (appended and flushed "
                    "after every chunk); None: the results folder's metrics.jsonl.",
}
DEFAULT_CHECKPOINT_EVERY = Config.__dataclass_fields__["checkpoint_every"].default


def _readings(defaults: Config) -> tyro.constructors.ConstructorRegistry:
    """How tyro reads Main and Config for :func:`parse`: as it would, with help as plain text,
    the names a field takes as its choices (the registries' current ones, so that envs and
    algorithms registered at run time are among them), the command line's own help for three
    fields, and ``--checkpoint-every`` unset (None: Config's default on a chunk end) unless
    a preset sets it, so that a value given is honoured or refused, never rounded.

    Args:
        defaults: the Config the flags override (Config's, or the paper's with --paper).

    Returns:
        The tyro registry.
    """
    from edocs_jax.selection import ALGORITHMS

    # Not tyro alone: it would show the docstrings' reST markup and take any str where a name is due.
    names = _choices()
    config_fields: dict[str, dict[str, Any]] = {name: {"helptext": text} for name, text in CLI_HELP.items()}
    for name, values in names.items():
        kind: Any = Literal[values]  # type: ignore[valid-type]
        config_fields[name] = {"type": kind | None if name in ("behavior", "backend") else kind}  # None: the env's
    own = [name for name in names["env"] if "/" not in name]
    if len(own) < len(names["env"]):  # Playground's names, shown as one form
        metavar = tyro.conf.arg(metavar=f"{{{','.join(own)},playground/<Name>}}")
        env_type = config_fields["env"]["type"]
        config_fields["env"]["type"] = Annotated[env_type, metavar]
    if defaults.checkpoint_every == DEFAULT_CHECKPOINT_EVERY:
        config_fields["checkpoint_every"].update(type=int | None, default=None)
    main_fields = {
        "compare": {"type": Literal[("auto", "none", *sorted(ALGORITHMS))]},  # type: ignore[misc]
        "results_dir": {"type": str, "default": str(Main.results_dir)},  # a string: "" is told from "." (parse)
    }
    return helptext.registry({
        Main: helptext.Reading(main_fields),
        Config: helptext.Reading(config_fields, instantiate=_config_from_flags),
    })


def _choices() -> dict[str, tuple[str, ...]]:
    """The valid values of the Config fields that take a name, read as the parser is built."""
    from edocs_jax import envs
    from edocs_jax.selection import ALGORITHMS

    return {
        "env": envs.names(),
        "algo": tuple(sorted(ALGORITHMS)),
        "clustering": config_lib.CLUSTERINGS,
        "behavior": envs.ALL_BEHAVIORS,
        "fitness_shaping": config_lib.SHAPINGS,
        "optimizer": config_lib.OPTIMIZERS,
        "budget_per": config_lib.BUDGETS,
        "backend": envs.PHYSICS_BACKENDS,
    }


def _config_from_flags(**values: Any) -> Config:
    """The Config of the parsed flags; a ValueError (tyro shows it boxed) names the flag.

    Args:
        **values: Config's fields, ``checkpoint_every`` None when not given.

    Returns:
        The Config, validated.
    """
    if values["checkpoint_every"] is None:
        values["checkpoint_every"] = _default_checkpoint_every(values["log_every"])
    every, log_every = values["checkpoint_every"], values["log_every"]
    if isinstance(every, int) and isinstance(log_every, int) and every >= 1 and log_every >= 1 and every % log_every:
        lower, upper = every // log_every * log_every, _round_up(every, log_every)
        nearest = f"{lower} or {upper}" if lower else str(upper)
        raise ValueError(
            f"--checkpoint-every {every} is invalid: must be a multiple of --log-every ({log_every}), since "
            f"checkpoints are written between compiled chunks of --log-every iterations ({nearest} would do)"
        )
    try:
        return Config(**values)
    except ValueError as error:
        raise ValueError(flag_words(str(error))) from None


def _default_checkpoint_every(log_every: int) -> int:
    """``--checkpoint-every`` when it is not given: Config's default on a chunk end.

    Args:
        log_every: iterations per chunk (``--log-every``).

    Returns:
        Config's default rounded up to a multiple of ``log_every``, so that ``--log-every``
        alone is never an error.
    """
    return _round_up(DEFAULT_CHECKPOINT_EVERY, log_every)


def _round_up(count: int, step: int) -> int:
    """The first multiple of ``step`` from ``count`` on."""
    return -(-count // step) * step


# -- mistakes tyro cannot see, in the command line's words --------------------------------------


def _check_env_flag(argv: list[str]) -> None:
    """Refuses a ``--env playground/<Name>`` that cannot run, in Playground's words, before tyro
    parses: the closest names for a misspelt one, how to install Playground when it is missing
    (tyro's "invalid choice" would list every name, or none of Playground's)."""
    from edocs_jax import envs

    name = env_flag_value(argv)
    if name is not None and envs.playground_tasks.is_playground(name):
        try:
            envs.check_name(name)
        except ValueError as error:
            raise UsageError(f"--env: {error}") from None


def env_flag_value(argv: list[str]) -> str | None:
    """The env a command line names.

    Args:
        argv: the arguments, without the program.

    Returns:
        The value of the last ``--env NAME`` or ``--env=NAME``; None without one.
    """
    value = None
    for i, arg in enumerate(argv):
        if arg == "--env" and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith("--env="):
            value = arg.split("=", 1)[1]
    return value


def flag_words(message: str) -> str:
    """A Config error in the command line's words.

    Args:
        message: an error naming Config's fields (``Config.log_every = 3``, ``num_pairs``).

    Returns:
        The message naming flags instead (``--log-every 3``, ``--num-pairs``).
    """
    message = re.sub(r"Config\.(\w+) = ", lambda m: f"--{m.group(1).replace('_', '-')} ", message)
    fields = "|".join(sorted((f.name for f in dataclasses.fields(Config) if "_" in f.name), key=len, reverse=True))
    return re.sub(rf"\b({fields})\b", lambda m: f"--{m.group(1).replace('_', '-')}", message)


__all__ = ["Main", "UsageError", "env_flag_value", "flag_words", "parse", "program_name"]
