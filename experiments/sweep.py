"""Sweep algorithms × environments × seeds (× hyper-parameter grids); write the paper's tables.

    python experiments/sweep.py --quick                       # point_maze, about a minute on a CPU
    python experiments/sweep.py --envs antwall halfcheetah_fwdbwd --preset paper
    python experiments/sweep.py --algos edocs --envs hopper --preset paper \\
        --grid-generations-per-iteration 5 10 15 20            # Table 8 (T')
    python experiments/sweep.py --algos edocs --grid-num-selected 3 5 7 9    # Table 9 (K, equal env steps)
    python experiments/sweep.py --algos edocs --grid-num-selected 3 5 7 9 --k-budget iterations  # Figure 6
    python experiments/sweep.py --set sigma=0.02 'lambda_arms=(0.0, 0.5)'     # any Config fields

One *run* is an (env, algorithm, hyper-parameter setting); its seeds are vmapped inside one
compiled program (:func:`edocs_jax.train_seeds`), so S seeds cost one compilation.
Every algorithm of :data:`edocs_jax.ALGORITHMS` is pure jnp and vmaps; ``--no-vmap-seeds``
runs the seeds one after another instead (less memory).

Written under ``--results-dir``:

- ``runs/<env>/<run>.json``: the run's config, seeds, timings and per-seed, per-iteration
  scalar metrics (``best_reward``, ``mean_reward``, ``archive_size``, ``env_steps``, the
  task's ``best_<metric>`` such as ``best_fwd`` / ``best_bwd`` on the FwdBwd tasks, and
  ``mean_lambda``). It is written (atomically) when the run has finished, and a re-run of
  the sweep skips every run whose file exists with the same config; ``--force`` reruns.
- ``table.md``: a Table-2-style table, one row per (env, metric) and one column per
  algorithm (and setting), each cell the final value's mean ± std over seeds, the best
  mean in bold, and the average rank of each column over the rows (as Table 2's
  "Performance Ranking"; ``best_<metric>`` rows rank by the metric's own direction).
- ``curves_<env>.png``: learning curves, mean ± std over seeds against env steps (the
  paper's sample-fair x-axis: one-parent algorithms run K times as many iterations).

- ``checkpoints/<env>/<run>/`` (with ``--checkpoint-every N``): the run's latest
  checkpoint (all seeds), so that a sweep killed mid-run continues that run from its last
  checkpoint when started again, with the same result; a rerun (``--force``, or a changed
  config) and a checkpoint that cannot be resumed start the run afresh.

A run that the config rejects (for example ME-ES on an action-characterized task, which
the paper leaves out, §4.3) is reported as skipped, with the reason, and shown as "n/a".
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import shutil
import sys
import textwrap
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from edocs_jax import envs, presets  # noqa: E402
from edocs_jax.api import train, train_seeds  # noqa: E402
from edocs_jax.checkpoint import CheckpointError  # noqa: E402
from edocs_jax.config import Config  # noqa: E402
from edocs_jax.selection import ALGORITHMS, num_iterations  # noqa: E402
from experiments.common import (  # noqa: E402
    PAPER_SEEDS,
    comparable,
    parse_overrides,
    run_stoppable,
    scalar_metrics,
    whole_iterations,
    write_json,
)

GRID_FIELDS = {
    "generations_per_iteration": "T'",
    "num_selected": "K",
    "archive_size": "l",
}
# The quick sweep: a small budget on the deceptive point maze.
QUICK = dict(num_generations=300, num_pairs=20)  # with point_maze's own settings otherwise
QUICK_ALGOS = ("edocs", "qd_rl", "nsr_es", "vanilla_es")


def env_help() -> str:
    """``--envs``'s help: our envs by name, MuJoCo Playground's by their form (54 names would
    bury ours)."""
    own = [name for name in envs.names() if not envs.playground_tasks.is_playground(name)]
    return (f"Environment names, any of: {', '.join(own)}; or playground/<Name>, an env of MuJoCo Playground's "
            "registry (the playground extra).")


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Algorithms × environments × seeds, with optional hyper-parameter grids."""

    algos: Annotated[
        tuple[str, ...], tyro.conf.arg(help=f"Algorithm names, any of: {', '.join(sorted(ALGORITHMS))}.")
    ] = tuple(sorted(ALGORITHMS))
    envs: Annotated[tuple[str, ...], tyro.conf.arg(help=env_help())] = (
        "point_maze",
    )
    seeds: tuple[int, ...] = PAPER_SEEDS
    """Seeds of every run (the paper's: 2016-2021)."""
    preset: Literal["default", "paper"] = "default"
    """"paper": each env's settings of Tables 3-4 (Config.paper); "default": Config's defaults."""
    num_generations: int | None = None
    """T, ES generations of the whole run, all reproduced policies together (the paper:
    3000, Config.num_generations); None: the preset's."""
    grid_generations_per_iteration: tuple[int, ...] = ()
    """T' values to sweep (Table 8); empty: the preset's only."""
    grid_num_selected: tuple[int, ...] = ()
    """K values to sweep; empty: the preset's only. --k-budget says what they share."""
    k_budget: Literal["env_steps", "iterations"] = "env_steps"
    """What every run spends alike: "env_steps" (Table 9, "the same number of interactions
    with the environment": T generations in all, whatever K) or "iterations" (Figure 6:
    T generations per policy slot, so K·T in all, Config.budget_per = "slot"). The
    table names the one used."""
    grid_archive_size: tuple[int, ...] = ()
    """l values to sweep (Figure 7); empty: the preset's only."""
    set: tuple[str, ...] = ()
    """Further Config fields as FIELD=VALUE (VALUE a Python literal, else a string)."""
    results_dir: Path = Path("results/sweep")
    """Where runs, the table and the curves are written."""
    vmap_seeds: bool = True
    """Run a run's seeds vmapped in one program; False: one after another."""
    quick: bool = False
    """A small sweep (about a minute on a CPU for the point maze): 2 seeds, a tiny budget, four
    algorithms, on --envs (default: the point maze)."""
    force: bool = False
    """Rerun runs whose results already exist."""
    checkpoint_every: int | None = None
    """Checkpoint each run every N iterations under <results-dir>/checkpoints/ and continue a
    run that was killed from its last checkpoint when the sweep is started again; None: no
    checkpoints (each run is one compiled chunk)."""


def quick_sweep(sweep: Sweep) -> Sweep:
    defaults = Sweep()
    return dataclasses.replace(
        sweep,
        algos=QUICK_ALGOS if sweep.algos == defaults.algos else sweep.algos,
        seeds=(0, 1) if sweep.seeds == defaults.seeds else sweep.seeds,
        results_dir=Path("results/sweep_quick") if sweep.results_dir == defaults.results_dir else sweep.results_dir,
    )


@dataclasses.dataclass(frozen=True)
class Run:
    env: str
    algo: str
    setting: tuple[tuple[str, int], ...]  # grid values of this run

    @property
    def label(self) -> str:
        return self.algo + "".join(f" {GRID_FIELDS[f]}={v}" for f, v in self.setting)

    @property
    def filename(self) -> str:
        return self.algo + "".join(f"_{f}{v}" for f, v in self.setting) + ".json"


def runs_of(sweep: Sweep) -> list[Run]:
    grids = [
        [(field, v) for v in getattr(sweep, f"grid_{field}")] or [None]
        for field in GRID_FIELDS
    ]
    runs = []
    for env, algo in itertools.product(sweep.envs, sweep.algos):
        for values in itertools.product(*grids):
            runs.append(Run(env, algo, tuple(v for v in values if v is not None)))
    return runs


def config_of(sweep: Sweep, run: Run) -> Config:
    """The run's config (seed: the first of the sweep's); ValueError if it is invalid."""
    fields: dict[str, Any] = {"algo": run.algo, "quiet": True, **(QUICK if sweep.quick else {})}
    if sweep.num_generations is not None:
        fields["num_generations"] = sweep.num_generations
    fields.update(dict(run.setting))
    if sweep.k_budget == "iterations":
        fields["budget_per"] = "slot"
    fields.update(parse_overrides(sweep.set))
    fields["seed"] = sweep.seeds[0]
    # The largest whole number of iterations within the budget, so that every K and T' of a
    # grid runs at (nearly) the same interactions (Table 9); the table shows what each spent.
    merged = {**dataclasses.asdict(Config()), **(presets.paper_settings(run.env) if sweep.preset == "paper" else {}),
              **fields}
    parents = merged["num_selected"] if merged["budget_per"] == "run" else 1
    per_iteration = merged["generations_per_iteration"] * parents
    fields["num_generations"] = whole_iterations(merged["num_generations"], per_iteration)
    if sweep.preset == "paper":
        config = Config.paper(run.env, **fields)
    else:
        config = Config(env=run.env, **fields)
    iterations = num_iterations(ALGORITHMS[run.algo], config)
    if sweep.checkpoint_every is None:
        # The whole run in one compiled chunk: nothing is shown between chunks here.
        return config.replace(log_every=iterations)
    every = min(sweep.checkpoint_every, iterations)
    return config.replace(
        log_every=every,
        checkpoint_dir=str(checkpoint_dir(sweep, run)),
        checkpoint_every=every,
        checkpoint_keep=1,
    )


def checkpoint_dir(sweep: Sweep, run: Run) -> Path:
    """Where ``run``'s checkpoints go (with ``--checkpoint-every``)."""
    return sweep.results_dir / "checkpoints" / run.env / Path(run.filename).stem


def execute(sweep: Sweep, config: Config) -> tuple[list[dict[str, np.ndarray]], dict[str, float]]:
    """Per-seed scalar metrics of the run, and its timings.

    With checkpoints, a killed run continues from its last one; a checkpoint that cannot
    be resumed (of other seeds or another config, or a corrupt save) is removed and the
    run starts afresh.
    """
    if config.checkpoint_dir is None:
        return run_seeds(sweep, config, resume=False)
    try:
        return run_seeds(sweep, config, resume="auto")
    except CheckpointError as error:
        print(f"  checkpoint {config.checkpoint_dir} not resumed, starting afresh: {str(error).splitlines()[0]}")
        shutil.rmtree(config.checkpoint_dir, ignore_errors=True)
        return run_seeds(sweep, config, resume=False)


def run_seeds(
    sweep: Sweep, config: Config, resume: bool | Literal["auto"]
) -> tuple[list[dict[str, np.ndarray]], dict[str, float]]:
    """The run's seeds, vmapped in one program or one after another."""
    if sweep.vmap_seeds:
        batch = train_seeds(config, sweep.seeds, resume=resume)
        return [scalar_metrics({k: v[i] for k, v in batch.metrics.items()}) for i in range(len(batch))], batch.timings
    per_seed, timings = [], {}
    for seed in sweep.seeds:
        seed_config = config.replace(seed=seed)
        if config.checkpoint_dir is not None:
            seed_config = seed_config.replace(checkpoint_dir=str(Path(config.checkpoint_dir) / f"seed{seed}"))
        result = train(seed_config, resume=resume)
        per_seed.append(scalar_metrics(result.metrics))
        for k, v in result.timings.items():
            timings[k] = timings.get(k, 0.0) + v
    return per_seed, timings


def run_one(sweep: Sweep, run: Run) -> dict[str, Any]:
    """Runs (or loads) one run; returns its record (``skipped`` holds the reason if any)."""
    path = sweep.results_dir / "runs" / run.env / run.filename
    try:
        config = config_of(sweep, run)
    except ValueError as error:
        return {"run": run, "skipped": str(error)}
    stored = comparable(config)
    if path.exists() and not sweep.force:
        record = json.loads(path.read_text())
        if record.get("config") == stored and record.get("seeds") == list(sweep.seeds):
            print(f"  {run.env:<20} {run.label:<28} done before, skipped")
            return {"run": run, **record}
    if config.checkpoint_dir is not None and (sweep.force or path.exists()):
        # A rerun (forced, or the stored result is of another config or seeds) starts afresh.
        shutil.rmtree(config.checkpoint_dir, ignore_errors=True)
    start = time.perf_counter()
    try:
        per_seed, timings = execute(sweep, config)
    except ValueError as error:  # raised while tracing, e.g. a grid algorithm on an unbounded env
        print(f"  {run.env:<20} {run.label:<28} skipped: {error}")
        return {"run": run, "skipped": str(error)}
    elapsed = time.perf_counter() - start
    record = {
        "config": stored,
        "seeds": list(sweep.seeds),
        "timings": {**timings, "total_s": elapsed},
        "metrics": [{k: v.tolist() for k, v in m.items()} for m in per_seed],
    }
    write_json(path, record)
    best = [m["best_reward"][-1] for m in per_seed]
    print(f"  {run.env:<20} {run.label:<28} {elapsed:6.1f} s  best_reward {np.mean(best):.4g} ± {np.std(best):.2g}")
    return {"run": run, **record}


# -- the table and the curves ----------------------------------------------------------


def metric_directions(env_name: str) -> dict[str, str]:
    """"max" or "min" per reported metric: best_reward, then each task score's
    ``archive_<r>_<score>`` and ``best_policy_<score>`` (envs.base.EpisodeMetric)."""
    spec = envs.task_spec(envs.make(env_name))
    directions = {"best_reward": "max"}
    for m in spec.eval_metrics:
        direction = "max" if m.higher_is_better else "min"
        directions.update({m.archive_name: direction, m.best_policy_name: direction})
    return directions


def final_values(record: dict[str, Any], metric: str) -> np.ndarray | None:
    if "metrics" not in record or metric not in record["metrics"][0]:
        return None
    return np.asarray([m[metric][-1] for m in record["metrics"]], np.float64)


def budget_note(records: list[dict[str, Any]]) -> str:
    """What the runs of the table spent alike: equal env steps or equal iterations."""
    per = {r["config"].get("budget_per", "run") for r in records if "config" in r}
    if not per:
        return ""
    if per == {"slot"}:
        return "Equal iterations: T ES generations per policy slot (K·T in all; Figure 6's comparison)."
    if per == {"run"}:
        return "Equal env steps: T ES generations in all for every run (§4, Table 9's comparison)."
    return "Mixed budgets: some runs count T per policy slot, others in all."


def generations_spent(record: dict[str, Any]) -> int:
    """The ES generations a run spent in all, every policy's together (``Config.total_generations``)."""
    config = record["config"]
    return config["num_generations"] * (config["num_selected"] if config.get("budget_per", "run") == "slot" else 1)


def table(records: list[dict[str, Any]]) -> str:
    labels = list(dict.fromkeys(r["run"].label for r in records))
    by_key = {(r["run"].env, r["run"].label): r for r in records}
    lines = [
        "| env | metric | " + " | ".join(labels) + " |",
        "|---|---|" + "---|" * len(labels),
    ]
    ranks: dict[str, list[float]] = {label: [] for label in labels}
    for env in dict.fromkeys(r["run"].env for r in records):
        for metric, direction in metric_directions(env).items():
            values = {label: final_values(by_key[(env, label)], metric) for label in labels if (env, label) in by_key}
            values.update({label: None for label in labels if label not in values})
            means = {label: float(np.mean(v)) for label, v in values.items() if v is not None}
            if not means:
                continue
            sign = -1.0 if direction == "max" else 1.0
            ordered = sorted(means.values(), key=lambda m: sign * m)
            for label, m in means.items():
                ranks[label].append(1 + float(np.mean([i for i, v in enumerate(ordered) if v == m])))
            cells = []
            for label in labels:
                v = values[label]
                if v is None:
                    cells.append("n/a")
                    continue
                cell = f"{np.mean(v):.4g} ± {np.std(v):.2g}"
                # A row where every column ties has no best: nothing is bold.
                tied = ordered[0] == ordered[-1] and len(ordered) > 1
                cells.append(f"**{cell}**" if means[label] == ordered[0] and not tied else cell)
            lines.append(f"| {env} | {metric} | " + " | ".join(cells) + " |")
    spent = {label: generations_spent(r) for (_, label), r in by_key.items() if "config" in r}
    if len(set(spent.values())) > 1:  # K = 7, 9 spend the largest whole number of iterations within T (Table 9)
        cells = " | ".join(str(spent.get(label, "n/a")) for label in labels)
        lines.append(f"| | ES generations spent | {cells} |")
    lines.append(
        "| | average rank | "
        + " | ".join(f"{np.mean(ranks[label]):.2f}" if ranks[label] else "n/a" for label in labels)
        + " |"
    )
    skipped = [r for r in records if "skipped" in r]
    notes = [f"- {r['run'].env} / {r['run'].label}: skipped: {r['skipped']}" for r in skipped]
    seeds = next((r["seeds"] for r in records if "seeds" in r), [])
    header = f"Final values, mean ± std over seeds {seeds}; bold: the best mean of the row. {budget_note(records)}\n\n"
    return header + "\n".join(lines) + ("\n\n" + "\n".join(notes) if notes else "") + "\n"


# Panel titles of the curves, in words (a metric not named here: its name without underscores).
METRIC_TITLES = {
    "best_reward": "best reward in the archive",
    "archive_min_goal_distance": "closest archived policy's distance to the goal",
    "best_policy_goal_distance": "best policy's distance to the goal",
    "archive_any_reached_goal": "share of seeds whose archive reached the goal",
    "best_policy_reached_goal": "share of seeds whose best policy reached the goal",
    "archive_any_past_wall": "share of seeds whose archive got past the wall",
    "best_policy_past_wall": "share of seeds whose best policy got past the wall",
    "archive_max_fwd": "best forward score in the archive",
    "archive_max_bwd": "best backward score in the archive",
    "best_policy_fwd": "best policy's forward score",
    "best_policy_bwd": "best policy's backward score",
}


def metric_is_share(metric: str) -> bool:
    """Whether a metric is 0 or 1 per seed (reached the goal, got past the wall), so that its
    mean over seeds is the share of seeds."""
    return metric.startswith("archive_any_") or metric.endswith(("_reached_goal", "_past_wall"))


def metric_title(metric: str) -> str:
    """A metric's panel title in words."""
    return METRIC_TITLES.get(metric, metric.replace("_", " "))


def curve_panels(series: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]], env: str) -> tuple[
    list[str], list[str]
]:
    """The metrics that get a panel, and notes on the others: a metric that is one constant in
    every run and seed (no run reached the goal, say) gets a note instead, as does one whose
    every curve equals an earlier panel's (on the point maze the best policy is often the
    closest one): a flat or repeated panel says nothing a sentence does not."""
    panels: list[str] = []
    notes: list[str] = []
    labels = sorted({label for label, _ in series})
    for metric in metric_directions(env):
        curves_of_metric = [series[(label, metric)] for label in labels if (label, metric) in series]
        if not curves_of_metric:
            continue
        means = np.concatenate([mean for _, mean, _ in curves_of_metric])
        stds = np.concatenate([std for _, _, std in curves_of_metric])
        if np.all(means == means[0]) and np.all(stds == 0):
            notes.append(f"{metric_title(metric)}: {means[0]:.3g} in every run and seed")
            continue
        same = next(
            (
                panel
                for panel in panels
                if all(
                    (label, panel) in series
                    and np.array_equal(series[(label, panel)][1], series[(label, metric)][1])
                    and np.array_equal(series[(label, panel)][2], series[(label, metric)][2])
                    for label in labels
                    if (label, metric) in series
                )
            ),
            None,
        )
        if same is not None:
            notes.append(f"{metric_title(metric)}: the same curves as the {metric_title(same)}")
            continue
        panels.append(metric)
    return panels or ["best_reward"], notes


def curves(records: list[dict[str, Any]], env: str, path: Path) -> None:
    """Learning curves of every run of ``env`` (mean ± std over seeds against env steps), one
    panel per metric, two panels a row; written as a PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax.report import display_name

    # (label, metric) -> (env steps, mean over seeds, std over seeds)
    series: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    seeds = set()
    for record in records:
        if record["run"].env != env or "metrics" not in record:
            continue
        per_seed = record["metrics"]
        seeds.add(len(per_seed))
        first = max(m["env_steps"][0] for m in per_seed)
        grid = np.linspace(first, min(m["env_steps"][-1] for m in per_seed), 200)
        label = record["run"].label.replace(record["run"].algo, display_name(record["run"].algo), 1)
        for metric in metric_directions(env):
            if metric in per_seed[0]:
                ys = np.stack([np.interp(grid, m["env_steps"], m[metric]) for m in per_seed])
                series[(label, metric)] = (grid, ys.mean(0), ys.std(0))
    metrics, notes = curve_panels(series, env)
    columns = min(2, len(metrics))
    rows = -(-len(metrics) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(6.5 * columns, 4.2 * rows), squeeze=False, layout="constrained")
    colours: dict[str, Any] = {}
    for (label, metric), (grid, mean, std) in series.items():
        if metric not in metrics:
            continue
        i = metrics.index(metric)
        ax = axes[i // columns][i % columns]
        (line,) = ax.plot(grid, mean, label=label, color=colours.get(label))
        colours[label] = line.get_color()
        if not metric_is_share(metric):  # a share of seeds has no spread worth a band (it would pass 0 and 1)
            ax.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    for i, metric in enumerate(metrics):
        ax = axes[i // columns][i % columns]
        ax.set_xlabel("env steps")
        ax.set_title(metric_title(metric), fontsize="large")
        ax.grid(alpha=0.3)
        if metric_is_share(metric):
            ax.set_ylim(-0.05, 1.05)
    for j in range(len(metrics), rows * columns):
        axes[j // columns][j % columns].set_visible(False)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 5), fontsize="medium")
    count = "/".join(str(n) for n in sorted(seeds)) or "0"
    title = f"{env}: learning curves, mean (± std where a band is drawn) over {count} seeds"
    # One note a line, wrapped to the figure's width (about 16 characters an inch at this size).
    width = int(16 * 6.5 * columns / 1.2)
    lines = [title, *(line for note in notes for line in textwrap.wrap(note, width))]
    fig.suptitle("\n".join(lines), fontsize="x-large")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def check_names(sweep: Sweep) -> None:
    """One line, naming the valid names, for an unknown ``--algos`` or ``--envs`` name."""
    for name in sweep.algos:
        if name not in ALGORITHMS:
            raise SystemExit(f"--algos: unknown algorithm {name!r}; known: {', '.join(sorted(ALGORITHMS))}")
    for name in sweep.envs:
        try:
            envs.check_name(name)  # Playground's names too, with the closest ones for a misspelt name
        except ValueError as error:
            raise SystemExit(f"--envs: {error}") from None


def main(sweep: Sweep) -> Path:
    if sweep.quick:
        sweep = quick_sweep(sweep)
    check_names(sweep)
    if not sweep.seeds:
        raise SystemExit("--seeds needs at least one seed")
    runs = runs_of(sweep)
    print(f"{len(runs)} runs × {len(sweep.seeds)} seeds -> {sweep.results_dir}/")
    start = time.perf_counter()
    records = [run_one(sweep, run) for run in runs]
    (sweep.results_dir / "table.md").write_text(table(records))
    for env in sweep.envs:
        curves(records, env, sweep.results_dir / f"curves_{env}.png")
    print(f"table: {sweep.results_dir / 'table.md'}  ({time.perf_counter() - start:.0f} s)")
    print((sweep.results_dir / "table.md").read_text())
    return sweep.results_dir


def parse_command_line(argv: list[str] | None = None) -> Sweep:
    """The command line as a :class:`Sweep`; ``--help`` shows each field's docstring as one
    paragraph, which tyro wraps to the terminal (it would keep the source's line breaks)."""
    import typing

    from edocs_jax.cli.helptext import field_docs

    docs, hints = field_docs(Sweep), typing.get_type_hints(Sweep, include_extras=True)
    fields = []
    for field in dataclasses.fields(Sweep):
        kind = hints[field.name]
        if field.name in docs:
            kind = Annotated[kind, tyro.conf.arg(help=docs[field.name])]
        fields.append((field.name, kind, dataclasses.field(default=field.default)))
    options = dataclasses.make_dataclass("Sweep", fields, frozen=True)
    options.__doc__ = Sweep.__doc__
    parsed = tyro.cli(options, args=argv, prog="experiments/sweep.py")
    return Sweep(**{field.name: getattr(parsed, field.name) for field in dataclasses.fields(Sweep)})


if __name__ == "__main__":
    run_stoppable(lambda: main(parse_command_line()))
