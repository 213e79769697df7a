"""Command line: ``python -m edocs_jax [--env ...] [--algo ...] ...`` (or ``edocs-train``).

Options are the fields of :class:`edocs_jax.Config` (``--help`` lists them with their
documentation), parsed by tyro. Results go to ``<results-dir>/<env>_<algo>_seed<seed>/``;
metrics stream to ``metrics.jsonl`` there as the run goes (unless ``--metrics-path`` says
elsewhere). ``--checkpoint-dir`` turns checkpoints on; ``--resume`` / ``--auto-resume``
continue a run from its latest one.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import tyro

from edocs_jax.config import Config


@dataclasses.dataclass(frozen=True)
class Main:
    """Train with EDO-CS (or a baseline) and write metrics, the archive and plots."""

    config: tyro.conf.OmitArgPrefixes[Config] = dataclasses.field(default_factory=Config)
    results_dir: Path = Path("results")
    """Folder under which this run's results folder is made."""
    resume: bool = False
    """Continue from the latest checkpoint in --checkpoint-dir (default: the results folder's
    checkpoints/); an error if there is none."""
    auto_resume: bool = False
    """Continue from the latest checkpoint if there is one, else start afresh: the same command
    line serves the first start and every restart after preemption."""


def main(argv: list[str] | None = None) -> Path:
    args = tyro.cli(Main, args=argv)
    from edocs_jax import report
    from edocs_jax.train import make_env, train

    config = args.config
    env = make_env(config)
    out = args.results_dir / f"{config.env}_{config.algo}_seed{config.seed}"
    resume = "auto" if args.auto_resume else args.resume
    if resume and config.checkpoint_dir is None:
        config = config.replace(checkpoint_dir=str(out / "checkpoints"))
    if config.metrics_path is None:
        config = config.replace(metrics_path=str(out / "metrics.jsonl"))
    result = train(config, env, resume=resume)
    paths = report.write_results(result, env, out)
    best = float(result.metrics["best_reward"][-1])
    print(f"best reward {best:.2f}; archive {int(result.archive.valid.sum())} policies; results in {out}/")
    for name, path in paths.items():
        print(f"  {name}: {path}")
    return out


if __name__ == "__main__":
    main()
