"""Results of a run on disk: metrics (JSON and CSV), the archive, and two plots.

Every file is written to a temporary name and renamed into place, so a crash mid-write
never leaves a half-written result (``os.replace`` is atomic on POSIX).
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from edocs_jax import registry


def display_name(algo: str) -> str:
    """How results name an algorithm: its ``Algorithm.display_name``, the paper's spelling
    (``edocs`` -> EDO-CS); a name not registered (an older run's) as it is."""
    return registry.display_name(algo)


def atomic_write(path: Path, data: str | bytes) -> None:
    """Writes ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    mode = "wb" if isinstance(data, bytes) else "w"
    with open(tmp, mode) as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def to_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray) or hasattr(value, "__array__"):
        array = np.asarray(value)
        return [to_jsonable(v) for v in array.tolist()] if array.ndim else to_jsonable(array.item())
    if isinstance(value, float) and not np.isfinite(value):
        return None  # JSON has no NaN or inf
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return to_jsonable(value.item())
    return value


def metrics_csv(metrics: dict[str, np.ndarray]) -> str:
    """The scalar metrics as CSV, one row per iteration (vector metrics go to JSON only)."""
    scalar = [k for k, v in metrics.items() if np.asarray(v).ndim == 1]
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(scalar)
    for row in zip(*(np.asarray(metrics[k]).tolist() for k in scalar)):
        writer.writerow(row)
    return out.getvalue()


def write_results(result: Any, env: Any, directory: str | Path) -> dict[str, Path]:
    """Writes ``metrics.json``, ``metrics.csv``, ``archive.json``, ``archive.png`` and
    ``curve.png`` for a :class:`~edocs_jax.api.TrainResult`; returns their paths."""
    import dataclasses

    directory = Path(directory)
    archive = result.archive
    paths = {
        "metrics_json": directory / "metrics.json",
        "metrics_csv": directory / "metrics.csv",
        "archive_json": directory / "archive.json",
        "archive_png": directory / "archive.png",
        "curve_png": directory / "curve.png",
    }
    atomic_write(paths["metrics_csv"], metrics_csv(result.metrics))
    valid = np.asarray(archive.valid)
    atomic_write(
        paths["archive_json"],
        json.dumps(
            to_jsonable(
                {
                    "config": dataclasses.asdict(result.config),
                    "rewards": np.asarray(archive.rewards)[valid],
                    "descriptors": np.asarray(archive.descriptors)[valid],
                    "extras": np.asarray(archive.extras)[valid],
                    "order": np.asarray(archive.order)[valid],
                    "timings": result.timings,
                }
            )
        ),
    )
    atomic_write(paths["archive_png"], plot_archive(archive, env, title=_run_title(result.config)))
    atomic_write(paths["curve_png"], plot_curve(result.metrics, title=_run_title(result.config)))
    # Last: a folder with metrics.json holds a finished run's results (see is_finished).
    atomic_write(paths["metrics_json"], json.dumps(to_jsonable(result.metrics)))
    return paths


def is_finished(directory: str | Path) -> bool:
    """Whether ``directory`` holds the results of a finished run (:func:`write_results`
    writes ``metrics.json`` last)."""
    return (Path(directory) / "metrics.json").is_file()


def final_metrics(directory: str | Path) -> dict[str, float]:
    """The last row of the scalar metrics in a finished run's ``metrics.json``."""
    metrics = json.loads((Path(directory) / "metrics.json").read_text())
    return {k: v[-1] for k, v in metrics.items() if v and not isinstance(v[-1], list)}


def outcome(final: dict[str, Any]) -> str | None:
    """What a run's final archive achieved on a task with a goal behind a wall (the point
    maze, AntWall), in words; None for a task without a goal.

    ``final``: the last metrics row, with ``archive_min_goal_distance`` and where the task
    has them ``archive_any_reached_goal`` and ``archive_any_past_wall`` (each over the whole
    archive, not only its best policy).
    """
    distance = final.get("archive_min_goal_distance")
    if distance is None:
        return None
    closest = f"its closest policy ends {float(distance):.2f} from the goal"
    reached, past = final.get("archive_any_reached_goal"), final.get("archive_any_past_wall")
    if reached is not None and float(reached) >= 1:
        return f"reached the goal behind the wall: {closest}"
    if past is not None and float(past) >= 1:
        return f"got past the wall{' but not to the goal' if reached is not None else ''}: {closest}"
    if past is not None:
        return f"stayed trapped in front of the wall: {closest}"
    return closest


def _run_title(config: Any) -> str:
    return f"{display_name(config.algo)} on {config.env}, seed {config.seed}"


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    _figure().close(fig)
    return buffer.getvalue()


def reward_norm(env: Any, *rewards: np.ndarray) -> Any:
    """The colour scale of archive plots: the task's ``reward_scale`` (low, high) when it has
    one, so that every run's plot of the task reads alike, else the range of ``rewards`` (all
    the runs drawn on one scale); colours past either end take the end's colour."""
    from matplotlib.colors import Normalize

    scale = getattr(env, "reward_scale", None)
    if scale is not None:
        return Normalize(float(scale[0]), float(scale[1]))
    values = np.concatenate([np.ravel(np.asarray(r, float)) for r in rewards] or [np.zeros(0)])
    values = values[np.isfinite(values)]
    if not len(values):
        return Normalize(0.0, 1.0)
    low, high = float(values.min()), float(values.max())
    return Normalize(low, high if high > low else low + 1.0)


def plot_archive(archive: Any, env: Any, title: str = "archive") -> bytes:
    """:func:`archive_figure` as PNG bytes."""
    return figure_png(archive_figure(archive, env, title))


def archive_figure(archive: Any, env: Any, title: str = "archive") -> Any:
    """The archive's behaviours over the task (as the paper's Figure 4), coloured by reward on
    :func:`reward_norm`'s scale.

    Only the first two descriptor dimensions are drawn (a 1-D one against the reward, see
    :func:`draw_archive`); the env's ``draw(ax)`` (walls, goal), when it has one, goes
    underneath; the legend goes below the axes, off the points.
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(5, 5))
    valid = np.asarray(archive.valid)
    rewards = np.asarray(archive.rewards)[valid]
    points = draw_archive(ax, np.asarray(archive.descriptors)[valid], rewards, env, reward_norm(env, rewards))
    if points is not None:
        fig.colorbar(points, ax=ax, label="reward", shrink=0.8, extend="both")
    ax.set_title(f"{title}: {len(rewards)} policies in the archive")
    _legend_below(ax, [ax])
    return fig


def draw_archive(ax: Any, descriptors: np.ndarray, rewards: np.ndarray, env: Any, norm: Any) -> Any:
    """One archive's behaviours onto ``ax``: the env's drawing, the points coloured by reward on
    ``norm``, the best policy ringed; returns the points' collection (None: nothing drawn).

    A descriptor of two or more dimensions is drawn on its first two; a 1-D one (the final x of
    a planar runner, a one-foot hopper's contact share) on x, against each policy's reward on y.
    The axis labels are the env's ``descriptor_names`` where it has them."""
    if hasattr(env, "draw"):
        env.draw(ax)
    _pad_limits(ax)
    names = tuple(getattr(env, "descriptor_names", ()) or ())
    one = descriptors.ndim == 2 and descriptors.shape[1] == 1
    points = None
    if descriptors.ndim == 2 and descriptors.shape[1] >= 1 and len(rewards):
        xy = np.stack([descriptors[:, 0], rewards], 1) if one else descriptors[:, :2]
        points = ax.scatter(xy[:, 0], xy[:, 1], c=rewards, cmap="viridis", norm=norm, edgecolors="k", zorder=3)
        best = int(np.argmax(rewards))
        # A ring around the best policy's point, not a filled marker: the goal's star stays in
        # sight when the best policy ends on it.
        ax.scatter(*xy[best], marker="o", s=260, facecolors="none", edgecolors="red", linewidths=2, zorder=4,
                   label="best policy")
    for line in ax.get_lines():  # the env's markers (goal, start) above the points
        line.set_zorder(5)
    if one:
        ax.set_xlabel(f"behaviour ({names[0] if names else 'final x'})")
        ax.set_ylabel("episode reward")
    else:
        ax.set_xlabel(f"behaviour 1 ({names[0] if len(names) > 1 else 'final x'})")
        ax.set_ylabel(f"behaviour 2 ({names[1] if len(names) > 1 else 'final y'})")
    return points


def _pad_limits(ax: Any, fraction: float = 0.05) -> None:
    """Widens each axis's limits (the env's bounds, where it set them) by ``fraction`` of their
    span each side, so that markers at the bounds are not cut by the plot's edge; an axis left to
    autoscale (a 1-D plot's rewards) gets that margin around its data instead."""
    for autoscaled, get, set_, margin in ((ax.get_autoscalex_on, ax.get_xlim, ax.set_xlim, ax.set_xmargin),
                                          (ax.get_autoscaley_on, ax.get_ylim, ax.set_ylim, ax.set_ymargin)):
        if autoscaled():
            margin(fraction)
        else:
            low, high = get()
            pad = fraction * (high - low)
            set_(low - pad, high + pad)


def _legend_below(ax: Any, axes: list[Any]) -> None:
    """Every labelled thing of ``ax`` (the env's walls, goal, start; the best policy) gets an
    entry, so that the goal's marker is not read against the colour scale of rewards; below
    the axes and their x label, where no point can be (inside, it covered some)."""
    handles = ax.get_legend_handles_labels()[0]
    if handles:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=min(len(handles), 4), fontsize="small",
                  frameon=False)


def comparison_figure(runs: list[tuple[str, np.ndarray, np.ndarray]], env: Any, title: str = "") -> Any:
    """Archives side by side on one colour scale: ``runs`` holds each run's (title, behaviours
    (l, d), rewards (l,)) of its valid slots. The main job's picture of the paper's point:
    what EDO-CS's archive covers that Vanilla ES's, at the same budget, does not."""
    plt = _figure()
    fig, axes = plt.subplots(1, len(runs), figsize=(4.6 * len(runs) + 0.8, 5.2), squeeze=False, layout="constrained")
    axes = list(axes[0])
    norm = reward_norm(env, *(rewards for _, _, rewards in runs))
    points = None
    for ax, (name, descriptors, rewards) in zip(axes, runs):
        drawn = draw_archive(ax, np.asarray(descriptors), np.asarray(rewards), env, norm)
        points = drawn if drawn is not None else points
        ax.set_title(f"{name}: {len(rewards)} policies")
    for ax in axes[1:]:
        ax.set_ylabel("")
    if points is not None:
        fig.colorbar(points, ax=axes, label="reward (one scale for all)", shrink=0.8, extend="both")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(handles), 4), fontsize="small",
                   frameon=False)
    if title:
        fig.suptitle(title, fontsize="large")
    return fig


def plot_curve(metrics: dict[str, np.ndarray], title: str = "learning curve") -> bytes:
    """Best and mean archive reward against environment steps, titled ``title``."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6, 4))
    steps = np.asarray(metrics["env_steps"])
    ax.plot(steps, metrics["best_reward"], label="best in archive")
    ax.plot(steps, metrics["mean_reward"], label="archive mean", alpha=0.7)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("reward")
    ax.set_title(f"{title}: archive reward")
    ax.legend()
    ax.grid(alpha=0.3)
    return figure_png(fig)
