"""experiments/sweep.py without training: runs of a grid, the table, skipping finished runs."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from edocs_jax import Config
from edocs_jax.selection import ALGORITHMS, num_iterations
from tests.helpers import load_sweep

sweep = load_sweep()


def test_grids_expand_into_runs_with_labels():
    s = sweep.Sweep(algos=("edocs", "qd_rl"), envs=("point_maze",), grid_generations_per_iteration=(5, 10))
    runs = sweep.runs_of(s)
    assert [r.label for r in runs] == ["edocs T'=5", "edocs T'=10", "qd_rl T'=5", "qd_rl T'=10"]
    assert runs[0].filename == "edocs_generations_per_iteration5.json"
    config = sweep.config_of(dataclasses.replace(s, quick=True), runs[1])
    assert config.generations_per_iteration == 10 and config.algo == "edocs"


def test_the_k_grid_compares_at_equal_env_steps_or_at_equal_iterations():
    """Table 9 compares K at the same env steps (T in all), Figure 6 at the same iterations."""
    base = sweep.Sweep(algos=("edocs",), grid_num_selected=(2, 5), quick=True)
    steps = [sweep.config_of(base, run) for run in sweep.runs_of(base)]
    assert [c.num_selected for c in steps] == [2, 5]
    assert steps[0].total_generations == steps[1].total_generations == steps[0].num_generations
    assert [num_iterations(ALGORITHMS["edocs"], c) for c in steps] == [15, 6]
    alike = dataclasses.replace(base, k_budget="iterations")
    iters = [sweep.config_of(alike, run) for run in sweep.runs_of(alike)]
    assert [num_iterations(ALGORITHMS["edocs"], c) for c in iters] == [30, 30]
    assert [c.total_generations for c in iters] == [600, 1500]
    one_seed = [{"env_steps": [1.0], "best_reward": [0.0], "archive_min_goal_distance": [1.0]}]
    records = [
        {"run": run, "config": sweep.comparable(c), "seeds": [0], "metrics": one_seed}
        for run, c in zip(sweep.runs_of(alike), iters)
    ]
    assert "Equal iterations" in sweep.table(records)
    records = [{**r, "config": sweep.comparable(c)} for r, c in zip(records, steps)]
    assert "Equal env steps" in sweep.table(records)


def record(env, algo, finals):
    metrics = [
        {"env_steps": [1.0, 2.0], "best_reward": [0.0, f], "archive_min_goal_distance": [1.0, 1 - f],
         "best_policy_goal_distance": [1.0, 2 - f]}
        for f in finals
    ]
    return {"run": sweep.Run(env, algo, ()), "seeds": list(range(len(finals))), "metrics": metrics}


def test_table_reports_mean_and_std_bold_best_and_ranks():
    records = [
        record("point_maze", "edocs", [0.8, 0.6]),
        record("point_maze", "vanilla_es", [0.2, 0.2]),
        {"run": sweep.Run("point_maze", "me_es", ()), "skipped": "no grid"},
    ]
    text = sweep.table(records)
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("|")}
    assert "**0.7 ± 0.1**" in rows["best_reward"] and "0.2 ± 0" in rows["best_reward"]
    assert "**0.3 ± 0.1**" in rows["archive_min_goal_distance"]  # lower is better for a distance
    assert "**1.3 ± 0.1**" in rows["best_policy_goal_distance"]  # so it is for the best policy's
    assert "n/a" in rows["best_reward"]
    assert rows["average rank"].split("|")[3:5] == [" 1.00 ", " 2.00 "]
    assert "me_es: skipped: no grid" in text


def test_finished_runs_are_skipped(tmp_path, monkeypatch):
    s = sweep.Sweep(algos=("edocs",), seeds=(0, 1), quick=True, results_dir=tmp_path)
    run = sweep.runs_of(s)[0]
    config = sweep.config_of(s, run)
    stored = {"config": sweep.comparable(config), "seeds": [0, 1], "metrics": [], "timings": {}}
    path = tmp_path / "runs" / "point_maze" / "edocs.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(stored))

    def must_not_run(*args):
        raise AssertionError("a finished run was run again")

    monkeypatch.setattr(sweep, "execute", must_not_run)
    assert sweep.run_one(s, run)["config"] == stored["config"]
    with pytest.raises(AssertionError, match="run again"):
        sweep.run_one(dataclasses.replace(s, seeds=(0, 1, 2)), run)  # other seeds: not the same run


@pytest.mark.slow  # CI runs it (.ci/run)
def test_seeds_run_a_budget_that_no_chunk_length_divides_with_nothing_computed_past_it():
    """7 iterations in chunks of 3: three chunks (no chunk of 1 for a prime budget); the two
    iterations past the budget change nothing (the env steps and metrics equal a run in
    chunks of 1), and they are skipped by a real ``cond`` in the scan's body, whose
    predicate is not batched over the seeds (under vmap it would run both branches)."""
    import jax

    from edocs_jax.api import train_seeds
    from edocs_jax.program import build, make_chunk

    tiny = dict(num_generations=105, generations_per_iteration=5, num_pairs=8, archive_size=8, novelty_k=3,
                num_selected=3, episode_length=20, hidden_sizes=(8,), quiet=True)
    chunks = []
    by_three = train_seeds(Config(**tiny, log_every=3), (0, 1), on_chunk=lambda done, state: chunks.append(done))
    by_one = train_seeds(Config(**tiny, log_every=1), (0, 1))
    assert chunks == [3, 6, 7]
    np.testing.assert_array_equal(np.asarray(by_three.state.iteration), [7, 7])
    np.testing.assert_array_equal(np.asarray(by_three.state.env_steps), np.asarray(by_one.state.env_steps))
    assert by_three.metrics.keys() == by_one.metrics.keys()
    for name in by_one.metrics:
        assert by_three.metrics[name].shape[:2] == (2, 7)
        np.testing.assert_array_equal(by_three.metrics[name], by_one.metrics[name], err_msg=name)
    ctx, algorithm = build(by_three.config, num_seeds=2)
    program = jax.make_jaxpr(make_chunk(ctx, algorithm, batched=True))(by_three.state).jaxpr
    (loop,) = [eqn for eqn in program.eqns if eqn.primitive.name == "scan"]
    assert "cond" in [eqn.primitive.name for eqn in loop.params["jaxpr"].jaxpr.eqns]


class Killed(Exception):
    pass


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_killed_run_continues_from_its_checkpoint_with_the_same_result(tmp_path, monkeypatch, capsys):
    from edocs_jax import checkpoint, driver

    # The quick sweep's budget at tiny shapes: what is tested is the checkpointing, not the maze.
    tiny = ("hidden_sizes=(8,)", "archive_size=8", "novelty_k=3", "episode_length=20", "num_pairs=8")
    plain = sweep.Sweep(algos=("vanilla_es",), seeds=(0, 1), quick=True, set=tiny, results_dir=tmp_path / "plain")
    run = sweep.runs_of(plain)[0]
    reference = sweep.run_one(plain, run)
    s = dataclasses.replace(plain, results_dir=tmp_path / "ck", checkpoint_every=2)
    config = sweep.config_of(s, run)
    assert config.checkpoint_every == 2 and sweep.comparable(config) == reference["config"]
    real_save = driver.save_checkpoint

    def save_then_die(*args):
        saved = real_save(*args)
        if saved == 4:
            raise Killed
        return saved

    monkeypatch.setattr(driver, "save_checkpoint", save_then_die)
    with pytest.raises(Killed):
        sweep.run_one(s, run)
    monkeypatch.undo()
    result = s.results_dir / "runs" / "point_maze" / "vanilla_es.json"
    assert not result.exists() and checkpoint.steps(config.checkpoint_dir) == [4]
    resumed = sweep.run_one(s, run)
    assert "restore_s" in resumed["timings"] and "warm_up_s" not in resumed["timings"]
    assert resumed["metrics"] == reference["metrics"]
    assert json.loads(result.read_text())["metrics"] == reference["metrics"]
    # A killed run of other seeds is not resumed: the run starts afresh.
    other = dataclasses.replace(s, seeds=(0, 2))
    monkeypatch.setattr(driver, "save_checkpoint", save_then_die)
    with pytest.raises(Killed):
        sweep.run_one(other, run)
    monkeypatch.undo()
    result.unlink()
    again = sweep.run_one(s, run)
    assert "not resumed, starting afresh" in capsys.readouterr().out
    assert "warm_up_s" in again["timings"] and again["metrics"] == reference["metrics"]


def unboxed(text: str) -> str:
    """Help text without tyro's box drawing and line wrapping."""
    return " ".join(line.strip("│╭╮╰╯─ ") for line in text.splitlines())


def test_help_is_plain_words_naming_the_valid_names(capsys):
    import tyro


    with pytest.raises(SystemExit):
        tyro.cli(sweep.Sweep, args=["--help"])
    text = unboxed(capsys.readouterr().out)
    assert "`" not in text and ":data:" not in text and ":func:" not in text
    assert ("Algorithm names, any of: cvt_es, dvd_es, edo_dos_det, edo_dos_pair, edocs, me_es, nsr_es, qd_rl, "
            "vanilla_es.") in text
    assert ("Environment names, any of: ant, ant_bwd, ant_fwd, ant_fwdbwd, antwall, four_peaks, halfcheetah_bwd, "
            "halfcheetah_fwd, halfcheetah_fwdbwd, hopper, humanoid, point_maze, walker2d; or playground/<Name>, an env "
            "of MuJoCo Playground's registry (the playground extra).") in text


def test_help_wraps_each_option_as_one_paragraph(capsys, monkeypatch):
    """The command line's --help: a docstring's own line breaks (mid-phrase) are not kept."""
    monkeypatch.setenv("COLUMNS", "240")  # wide enough for every paragraph on one line
    with pytest.raises(SystemExit) as exit_:
        sweep.parse_command_line(["--help"])
    assert exit_.value.code == 0
    lines = [line.strip("│ ") for line in capsys.readouterr().out.splitlines()]
    assert any(line.startswith("T, ES generations of the whole run, all reproduced policies together (the paper: "
                               "3000, Config.num_generations); None: the preset's.") for line in lines)
    assert any("checkpoints/ and continue a run that was killed from its last checkpoint when the sweep" in line
               for line in lines)
    parsed = sweep.parse_command_line(["--quick", "--seeds", "3", "4"])
    assert parsed == sweep.Sweep(quick=True, seeds=(3, 4))


def series_of(curves_by_label: dict[str, dict[str, list[float]]]) -> dict:
    grid = np.arange(3.0)
    return {(label, metric): (grid, np.asarray(mean), np.zeros(3)) for label, metrics in curves_by_label.items()
            for metric, mean in metrics.items()}


def test_the_curves_drop_flat_and_repeated_panels_into_the_title():
    distance = {"A": [0.5, 0.3, 0.1], "B": [0.5, 0.4, 0.4]}
    series = series_of({label: {"best_reward": [0.1, 0.5, 0.9 if label == "A" else 0.6],
                                "archive_min_goal_distance": d, "best_policy_goal_distance": d,
                                "archive_any_reached_goal": [0.0, 0.0, 0.0]} for label, d in distance.items()})
    panels, notes = sweep.curve_panels(series, "point_maze")
    assert panels == ["best_reward", "archive_min_goal_distance"]
    assert notes == [
        "best policy's distance to the goal: the same curves as the closest archived policy's distance to the goal",
        "share of seeds whose archive reached the goal: 0 in every run and seed",
    ]
    # One curve of B differs: a panel of its own.
    series[("B", "best_policy_goal_distance")] = (np.arange(3.0), np.array([0.5, 0.4, 0.3]), np.zeros(3))
    assert sweep.curve_panels(series, "point_maze")[0] == [
        "best_reward", "archive_min_goal_distance", "best_policy_goal_distance"]
    assert sweep.metric_title("archive_any_past_wall") == "share of seeds whose archive got past the wall"
    assert sweep.metric_title("some_new_metric") == "some new metric"


def test_the_curves_figure_has_two_panels_a_row_and_a_readable_title(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import image

    metrics = {"env_steps": [1.0, 2.0, 3.0], "best_reward": [0.1, 0.5, 0.9],
               "archive_min_goal_distance": [0.5, 0.3, 0.1],
               "best_policy_goal_distance": [0.6, 0.3, 0.1], "archive_any_past_wall": [0.0, 1.0, 1.0]}
    records = [{"run": sweep.Run("point_maze", "edocs", ()), "metrics": [metrics, metrics]}]
    path = tmp_path / "curves.png"
    sweep.curves(records, "point_maze", path)
    height, width = image.imread(path).shape[:2]
    assert width < 1600 and 0.6 < height / width < 1.2  # 4 panels: 2 by 2, not 4 in a row


@pytest.mark.parametrize("flag, value, message", [
    ("envs", "pointmaze", "--envs: unknown env 'pointmaze'; known envs: ant, ant_bwd"),
    ("algos", "edo_cs", "--algos: unknown algorithm 'edo_cs'; known: cvt_es, dvd_es"),
])
def test_an_unknown_name_is_one_line_naming_the_valid_ones(flag, value, message, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        sweep.main(sweep.Sweep(**{flag: (value,)}, results_dir=tmp_path))
    assert str(exit_.value).startswith(message) and "\n" not in str(exit_.value)
    assert not any(tmp_path.iterdir())  # refused before anything is written


def test_the_documented_k_grid_runs_every_k_at_whole_iterations_within_the_budget():
    """The module docstring's Table 9 example (K = 3, 5, 7, 9 at the default T = 2000 and
    T' = 10): no K is refused; each runs the largest whole number of iterations within T, and
    the table shows the generations each spent."""
    s = sweep.Sweep(algos=("edocs",), grid_num_selected=(3, 5, 7, 9))
    configs = [sweep.config_of(s, run) for run in sweep.runs_of(s)]
    # 2000 // 30 = 66 iterations of 30, 2000 // 50 = 40 of 50, 2000 // 70 = 28 of 70, 2000 // 90 = 22 of 90
    assert [c.total_generations for c in configs] == [1980, 2000, 1960, 1980]
    assert [num_iterations(ALGORITHMS["edocs"], c) for c in configs] == [66, 40, 28, 22]
    one_seed = [{"env_steps": [1.0], "best_reward": [0.0], "archive_min_goal_distance": [1.0]}]
    records = [{"run": run, "config": sweep.comparable(c), "seeds": [0], "metrics": one_seed}
               for run, c in zip(sweep.runs_of(s), configs, strict=True)]
    assert "| | ES generations spent | 1980 | 2000 | 1960 | 1980 |" in sweep.table(records)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_ctrl_c_ends_the_sweep_in_one_line_and_the_printed_command_finishes_it(tmp_path):
    import os
    import shlex
    import signal
    import subprocess
    import time

    root = Path(__file__).resolve().parents[2]
    tiny = ["hidden_sizes=(8,)", "archive_size=8", "novelty_k=3", "episode_length=20", "num_pairs=8"]
    argv = [str(root / "experiments" / "sweep.py"), "--quick", "--algos", "vanilla_es", "--seeds", "0", "1",
            "--results-dir", str(tmp_path), "--checkpoint-every", "2", "--set", *tiny]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    child = subprocess.Popen([sys.executable, *argv], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not any(p.name.isdigit() for p in tmp_path.rglob("*") if p.is_dir()) and time.monotonic() < deadline:
            assert child.poll() is None, child.communicate()[1][-3000:]
            time.sleep(0.2)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=300)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 130 and "Traceback" not in err, err[-3000:]
    (line,) = [line for line in err.splitlines() if line.strip()]
    assert line.startswith("Stopped by SIGINT; the run in progress is saved in "), line
    command = shlex.split(line.split("Continue with: ")[1])
    assert command == [sys.executable, *argv]  # this interpreter: it works as printed, with no venv active
    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (tmp_path / "runs" / "point_maze" / "vanilla_es.json").exists()
