"""Tables and figures of the paper's experiments from the finished runs of ``experiments/paper.py``.

    python experiments/paper_report.py [--root results/paper]

Writes ``summary.md`` (the plan's status; Figure 2's AntWall table: the best reward, the
share of seeds whose best-reward policy ends past the wall, the share whose archive holds any
policy past the wall, and the best policy's final distance to the goal; Table 5; Table 2;
Figure 3) and ``figures/`` (AntWall learning curves of the best policy's reward, mean ± std
over seeds against env steps and against the paper's x-axis units of five ES generations;
Figure 4: the EDO-CS archive's behaviours at four points of the run, coloured by K-means
cluster) under the results folder. A run not finished yet shows as "owed".
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from edocs_jax.__main__ import strip_markup  # noqa: E402
from experiments.common import read_json  # noqa: E402
from experiments.paper import FIGURE_2, PLAN, ROOT, Entry, result_path, status, unpack  # noqa: E402


def finished(root: Path = ROOT, plan: tuple[Entry, ...] = PLAN) -> dict[str, dict[str, Any]]:
    """The finished runs' records by entry key."""
    return {e.key: r for e in plan if (r := read_json(result_path(e, root))) is not None}


def final(record: dict[str, Any], metric: str) -> np.ndarray:
    return np.asarray([seed[-1] for seed in record["metrics"][metric]], np.float64)


def cell(values: np.ndarray) -> str:
    return f"{np.mean(values):.4g} ± {np.std(values):.2g}"


def budget_cell(record: dict[str, Any]) -> str:
    b = record["budget"]
    steps = np.mean(b["env_steps_per_seed"]) / 1e6
    return f"{b['total_generations']} gen. ({b['fraction']:.0%}), {steps:.0f}M steps/seed"


def seeds_passing(record: dict[str, Any], metric: str) -> str:
    """How many seeds end with a yes/no score (such as ``best_policy_past_wall``) at yes."""
    passed = final(record, metric) > 0.5
    return f"{int(passed.sum())} / {passed.size}"


def wall_cells(record: dict[str, Any]) -> str:
    """The AntWall verdict's cells of a run: the best-reward policy's reward and scores, and
    apart from them whether any archived policy got past the wall (often not the best one)."""
    return (
        f"{cell(final(record, 'best_reward'))} | {seeds_passing(record, 'best_policy_past_wall')} | "
        f"{seeds_passing(record, 'archive_any_past_wall')} | {cell(final(record, 'best_policy_goal_distance'))}"
    )


WALL_COLUMNS = "best reward | best policy past the wall | any policy past the wall | best policy's distance to goal"


def antwall_table(records: dict[str, dict[str, Any]]) -> str:
    lines = [f"| algorithm | {WALL_COLUMNS} | budget | GPU min |", "|---|---|---|---|---|---|---|"]
    for algo in FIGURE_2:
        r = records.get(f"antwall/{algo}")
        if r is None:
            lines.append(f"| {algo} | owed | | | | | |")
            continue
        lines.append(f"| {algo} | {wall_cells(r)} | {budget_cell(r)} | {r['gpu_s'] / 60:.1f} |")
    return "\n".join(lines)


def table5(records: dict[str, dict[str, Any]]) -> str:
    lines = [f"| λ | {WALL_COLUMNS} | budget |", "|---|---|---|---|---|---|"]
    for label, name in (("edocs_fixed_lambda0.0", "0"), ("edocs_fixed_lambda0.5", "0.5"), ("edocs", "bandit {0, 0.5}")):
        r = records.get(f"antwall/{label}")
        if r is None:
            lines.append(f"| {name} | owed | | | | |")
            continue
        lines.append(f"| {name} | {wall_cells(r)} | {budget_cell(r)} |")
    return "\n".join(lines)


def per_task_table(records: dict[str, dict[str, Any]], envs_metrics: list[tuple[str, str]], algos: tuple) -> str:
    lines = ["| task | " + " | ".join(algos) + " |", "|---|" + "---|" * len(algos)]
    for env, metric in envs_metrics:
        cells = []
        for algo in algos:
            r = records.get(f"{env}/{algo}")
            cells.append(cell(final(r, metric)) if r is not None and metric in r["metrics"] else "owed")
        lines.append(f"| {env} {metric} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# §4: "each of the 600 iterations in the x-axis of all figures corresponds to five generations"
GENERATIONS_PER_PAPER_UNIT = 5


def paper_units(record: dict[str, Any]) -> np.ndarray:
    """The x-axis of the paper's figures for each iteration of a run: ES generations so far
    (every reproduced policy's, as §4 counts them) over five."""
    budget = record["budget"]
    per_iteration = budget["total_generations"] / budget["iterations"]
    iterations = np.arange(1, budget["iterations"] + 1)
    return iterations * per_iteration / GENERATIONS_PER_PAPER_UNIT


def learning_curves(records: dict[str, dict[str, Any]], env: str, metric: str, path: Path) -> bool:
    """Mean ± std over seeds of ``metric`` per run of ``env``, against env steps per seed (left)
    and against the paper's x-axis units (right); False when no finished run has it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for key, r in records.items() if key.startswith(f"{env}/") and metric in r["metrics"]]
    if not runs:
        return False
    fig, (by_steps, by_units) = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for r in runs:
        steps = [np.asarray(s) for s in r["metrics"]["env_steps"]]
        values = np.asarray(r["metrics"][metric], np.float64)  # (seeds, iterations)
        grid = np.linspace(max(s[0] for s in steps), min(s[-1] for s in steps), 200)
        ys = np.stack([np.interp(grid, s, v) for s, v in zip(steps, values)])
        (line,) = by_steps.plot(grid, ys.mean(0), label=r["label"])
        by_steps.fill_between(grid, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0), color=line.get_color(), alpha=0.2)
        units = paper_units(r)
        by_units.plot(units, values.mean(0), label=r["label"], color=line.get_color())
        by_units.fill_between(units, values.mean(0) - values.std(0), values.mean(0) + values.std(0),
                              color=line.get_color(), alpha=0.2)
    by_steps.set_xlabel("env steps per seed")
    by_units.set_xlabel(f"iterations of the paper's figures ({GENERATIONS_PER_PAPER_UNIT} ES generations each)")
    by_steps.set_ylabel(metric)
    fig.suptitle(f"{env}: {metric}, mean ± std over {len(runs[0]['seeds'])} seeds")
    by_units.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def figure4(record: dict[str, Any], path: Path, seed_index: int = 0) -> bool:
    """The archive's behaviours at four points of one EDO-CS run, coloured by K-means cluster (§3.2)."""
    import jax
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import envs, kmeans

    snapshots = record.get("snapshots") or []
    if len(snapshots) < 4:
        return False
    picks = [snapshots[i] for i in np.linspace(0, len(snapshots) - 1, 4).round().astype(int)]
    env = envs.make(record["env"])
    k = record["config"]["num_selected"]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4))
    for ax, snap in zip(axes, picks):
        points = np.asarray(snap["descriptors"], np.float32)[seed_index]
        valid = np.asarray(snap["valid"], bool)[seed_index]
        _, labels = kmeans.kmeans(jax.random.key(0), jnp.asarray(points), k, mask=jnp.asarray(valid))
        labels = np.asarray(labels)
        env.draw(ax)
        ax.scatter(points[valid, 0], points[valid, 1], c=labels[valid], cmap="tab10", vmin=0, vmax=9, s=30,
                   edgecolors="k", linewidths=0.4)
        ax.set_title(f"iteration {snap['iteration']}")
    fig.suptitle(f"EDO-CS on {record['env']}, seed {record['seeds'][seed_index]}: archive behaviours by cluster")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def report(root: Path = ROOT) -> str:
    """``results/paper/summary.md`` and the figures under ``results/paper/figures/``, from the finished runs."""
    records = finished(root)
    figures = root / "figures"
    parts = ["# Paper runs: summary (generated by `python experiments/paper_report.py`)", "", "## Status", "",
             status(root), "", "## AntWall (Figure 2)", "", antwall_table(records), ""]
    if learning_curves(records, "antwall", "best_reward", figures / "antwall_best_reward.png"):
        parts += ["![AntWall best reward](figures/antwall_best_reward.png)", ""]
    if "antwall/edocs" in records and figure4(records["antwall/edocs"], figures / "antwall_figure4.png"):
        parts += ["## Figure 4", "", "![Figure 4](figures/antwall_figure4.png)", ""]
    parts += ["## Table 5 (AntWall)", "", table5(records), ""]
    parts += ["## Table 2", "", per_task_table(
        records, [(e, m) for e in ("halfcheetah_fwdbwd", "ant_fwdbwd") for m in ("archive_max_fwd", "archive_max_bwd")],
        FIGURE_2,
    ), ""]
    parts += ["## Figure 3 (final best reward)", "", per_task_table(
        records, [(e, "best_reward") for e in ("hopper", "walker2d", "ant", "humanoid")],
        tuple(a for a in FIGURE_2 if a != "me_es"),
    ), ""]
    text = "\n".join(parts)
    (root / "summary.md").parent.mkdir(parents=True, exist_ok=True)
    (root / "summary.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python experiments/paper_report.py", description=strip_markup(__doc__.splitlines()[0])
    )
    parser.add_argument("--root", type=Path, default=ROOT, help="results folder (default results/paper)")
    args = parser.parse_args(argv)
    unpack(args.root)
    print(report(args.root))


if __name__ == "__main__":
    main()
