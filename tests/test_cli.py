"""The command line as a new user meets it: --help, one-line errors, results folders,
--paper, the main job's summary, and a quiet screen."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import edocs_jax.__main__ as cli
from edocs_jax import Config, envs
from edocs_jax.train import resolve

ROOT = Path(__file__).resolve().parents[1]
# The tiny budget of tests/test_train.py (same shapes, so the compiled programs are shared).
TINY_FLAGS = ["--num-generations", "60", "--generations-per-iteration", "5", "--num-pairs", "8",
              "--archive-size", "8", "--novelty-k", "3", "--num-selected", "3", "--episode-length", "20",
              "--hidden-sizes", "8", "--log-every", "2", "--quiet"]


def error_of(argv, capsys) -> str:
    """The command line's error output for ``argv``, which must exit with status 2."""
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return " ".join(line.strip("│ ") for line in err.splitlines())


def test_help_lists_the_valid_names_in_plain_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    assert "usage: python -m edocs_jax" in text
    assert "--env {ant,ant_bwd,ant_fwd,ant_fwdbwd,antwall,four_peaks" in text.replace("\n", "")
    assert "--algo {cvt_es,dvd_es,edo_dos_det" in text
    assert "--clustering {kmeans,ward,spectral,birch}" in text
    assert "--behavior {None,final_state,action}" in text
    assert "--compare {auto,none," in text
    assert "STR " not in text.split("--env")[1][:20]
    assert "`" not in text and ":data:" not in text and "\n- " not in text  # no reST markup or broken bullets


def test_a_users_mistake_is_a_one_line_error_in_the_command_lines_words(capsys, tmp_path, monkeypatch):
    assert "invalid choice 'nosuchenv' for argument '--env'" in error_of(["--env", "nosuchenv"], capsys)
    assert "--paper: the paper has no settings for --env point_maze" in error_of(["--paper"], capsys)
    common = ["--results-dir", str(tmp_path), *TINY_FLAGS]
    message = error_of([*common, "--resume"], capsys)
    assert "--resume: there is no checkpoint to continue from" in message and "--auto-resume" in message
    assert "resume=" not in message
    # A checkpoint folder that holds a run's checkpoints, without --resume.
    from edocs_jax import checkpoint

    monkeypatch.setattr(checkpoint, "steps", lambda folder: [4])
    message = error_of([*common, "--checkpoint-dir", str(tmp_path / "ck")], capsys)
    assert f"--checkpoint-dir {tmp_path / 'ck'} already holds checkpoints" in message
    assert "pass --resume" in message and "resume=True" not in message


def test_each_config_gets_its_own_folder(tmp_path):
    env = envs.make("point_maze")

    def folder(**fields):
        return cli.run_folder(tmp_path, resolve(Config(**fields), env))

    plain = folder()
    assert plain.parent == tmp_path and plain.name.startswith("point_maze_edocs_seed0-")
    others = {folder(clustering="ward"), folder(fixed_lambda=0.5), folder(seed=1), folder(sigma=0.1)}
    assert plain not in others and len(others) == 4
    # Fields that do not change results, and the env's own defaults spelled out, do not.
    assert folder(quiet=True, log_every=5, metrics_path="m.jsonl") == plain
    assert folder(episode_length=envs.task_spec(env).episode_length, insert_threshold=0.1) == plain
    assert cli.run_folder(tmp_path, Config(), "mine") == tmp_path / "mine"
    with pytest.raises(cli.UsageError, match="--name"):
        cli.run_folder(tmp_path, Config(), "a/b")


def test_paper_flag_is_config_paper_with_flags_overriding(monkeypatch):
    _, config = cli.parse(["--env", "antwall", "--paper", "--sigma", "0.1", "--seed", "2016"])
    assert config == Config.paper("antwall", sigma=0.1, seed=2016)
    _, config = cli.parse(["--paper", "--env=hopper"])
    assert config == Config.paper("hopper")
    _, config = cli.parse(["--env", "hopper"])
    assert config == Config(env="hopper")


@pytest.mark.slow  # CI runs it (.ci/run)
def test_the_main_job_says_what_each_algorithm_reached_and_never_overwrites(tmp_path, capsys):
    argv = ["--results-dir", str(tmp_path), *TINY_FLAGS]
    out = cli.main(argv)
    text = capsys.readouterr().out
    assert out.parent == tmp_path and out.name.startswith("point_maze_edocs_seed0-")
    lines = text.splitlines()
    assert any(line.startswith("EDO-CS on point_maze, seed 0: 4 iterations of 3 policies") for line in lines)
    words = ("reached the goal behind the wall", "got past the wall but not to the goal",
             "stayed trapped in front of the wall")
    summary = [line for line in lines if any(w in line for w in words)]
    assert len(summary) == 2, text
    assert summary[0].startswith("EDO-CS ") and summary[1].startswith("Vanilla ES, at the same budget, ")
    for name in ("metrics.jsonl", "metrics.json", "metrics.csv", "archive.json", "archive.png", "curve.png"):
        assert (out / name).is_file() and f"  {name} " in text
    final = json.loads((out / "metrics.json").read_text())
    assert final["archive_any_past_wall"][-1] in (0.0, 1.0)
    baseline = next(tmp_path.glob("point_maze_vanilla_es_seed0-*"))
    assert (baseline / "metrics.json").is_file()
    # Finished results are not overwritten without being asked; the comparison's are reused.
    assert "--overwrite" in error_of(argv, capsys)
    before = (baseline / "metrics.json").stat().st_mtime_ns
    assert cli.main([*argv, "--overwrite"]) == out
    assert (baseline / "metrics.json").stat().st_mtime_ns == before
    assert "Vanilla ES, at the same budget, " in capsys.readouterr().out
    np.testing.assert_array_equal(json.loads((out / "metrics.json").read_text())["best_reward"], final["best_reward"])


@pytest.mark.slow  # CI runs it (.ci/run)
def test_nothing_scary_on_the_screen():
    """MuJoCo's Warp import lines and Brax's maintenance warning stay off the screen, unless
    Warp is asked for."""
    script = "import envs; envs.make('antwall'); envs.make('point_maze')"
    environment = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    environment.pop(envs.quiet.WARP_ENV_VAR, None)
    quiet = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment, cwd=ROOT)
    assert quiet.returncode == 0, quiet.stderr
    assert "Failed to import" not in quiet.stdout + quiet.stderr
    assert "not actively being" not in quiet.stderr
    try:
        import warp  # noqa: F401
    except ImportError:
        environment[envs.quiet.WARP_ENV_VAR] = "1"
        loud = subprocess.run([sys.executable, "-c", "import envs; envs.make('point_maze')"], capture_output=True,
                              text=True, env=environment, cwd=ROOT)
        assert "Failed to import warp" in loud.stdout


def test_quick_sweep_honours_envs():
    from test_sweep import sweep

    quick = sweep.quick_sweep(sweep.Sweep(quick=True, envs=("four_peaks",)))
    assert quick.envs == ("four_peaks",) and quick.algos == sweep.QUICK_ALGOS
    assert sweep.quick_sweep(sweep.Sweep(quick=True)).envs == ("point_maze",)


def test_a_physics_task_on_the_cpu_says_how_to_get_the_gpu_wheels():
    note = cli.cpu_note("antwall", "cpu")
    assert note is not None and '".[cuda12]"' in note and "antwall" in note
    assert cli.cpu_note("antwall", "gpu") is None
    assert cli.cpu_note("point_maze", "cpu") is None  # the point masses are meant for the CPU
    assert all(cli.cpu_note(name, "cpu") for name in envs.PHYSICS_TASKS)


def test_a_named_folder_holding_another_configs_finished_run_says_what_differs(tmp_path, capsys):
    import dataclasses

    from edocs_jax.report import to_jsonable
    from edocs_jax.train import resolve

    argv = ["--results-dir", str(tmp_path), "--name", "same", *TINY_FLAGS]
    config = cli.parse(argv)[1]
    stored = to_jsonable(dataclasses.asdict(resolve(config, envs.make(config.env))))
    folder = tmp_path / "same"
    folder.mkdir()
    (folder / "metrics.json").write_text("{}")  # a finished run (written last)
    (folder / "archive.json").write_text(json.dumps({"config": stored}))
    message = error_of(argv, capsys)
    assert "holds the finished results of this run (the same config and seed give the same result)" in message
    (folder / "archive.json").write_text(json.dumps({"config": {**stored, "num_pairs": 50, "seed": 3, "sigma": 0.5}}))
    message = error_of([*argv, "--log-every", "1"], capsys)  # logging changes no result: not named
    assert "the finished results of another config (" in message and "same result" not in message
    assert ("another config (seed: 3 in the folder, 0 now; num_pairs: 50 in the folder, 8 now; "
            "sigma: 0.5 in the folder, 0.05 now)") in message
    assert "log_every" not in message and "--overwrite" in message
    assert sorted(p.name for p in folder.iterdir()) == ["archive.json", "metrics.json"]  # nothing run, nothing written
