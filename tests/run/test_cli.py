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

from edocs_jax import Config, cli, envs
from edocs_jax.cli import entry, flags, folders, messages
from edocs_jax.program import resolve
from tests.helpers import load_sweep

ROOT = Path(__file__).resolve().parents[2]
# The tiny budget of tests/run/test_train.py (same shapes, so the compiled programs are shared).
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
    assert "--behavior {None,final_state,action,feet_contact}" in text
    assert "--compare {auto,none," in text
    assert "STR " not in text.split("--env")[1][:20]
    assert "`" not in text and ":data:" not in text and "\n- " not in text  # no reST markup or broken bullets


def test_a_playground_env_flag_that_cannot_run_is_refused_in_playgrounds_words(capsys, monkeypatch):
    from edocs_jax.envs import playground_tasks

    monkeypatch.setattr(playground_tasks, "installed", lambda: True)
    message = error_of(["--env", "playground/CheetaRun"], capsys)
    assert "--env: " in message and "playground/CheetahRun" in message and "invalid choice" not in message
    monkeypatch.setattr(playground_tasks, "installed", lambda: False)
    message = error_of(["--env=playground/CheetahRun"], capsys)
    assert "--env: " in message and 'pip install -e ".[playground]"' in message
    assert flags.env_flag_value(["--env", "a", "--seed", "1", "--env=b"]) == "b"
    assert flags.env_flag_value(["--seed", "1"]) is None


def test_a_users_mistake_is_a_one_line_error_in_the_command_lines_words(capsys, tmp_path, monkeypatch):
    assert "invalid choice 'nosuchenv' for argument '--env'" in error_of(["--env", "nosuchenv"], capsys)
    assert "--paper: the paper has no settings for --env point_maze" in error_of(["--paper"], capsys)
    common = ["--results-dir", str(tmp_path), *TINY_FLAGS]
    # More devices than this machine has, before anything compiles (the tests see one CPU device).
    message = error_of([*common, "--devices", "2"], capsys)
    assert message.startswith("╭─ Error") and "--devices 2 is invalid: only 1 device(s) are visible" in message
    # A results folder that is a file, or cannot be made.
    (tmp_path / "a_file").write_text("")
    message = error_of(["--results-dir", str(tmp_path / "a_file"), *TINY_FLAGS], capsys)
    assert f"--results-dir {tmp_path / 'a_file'}: is a file, not a folder" in message
    message = error_of(["--results-dir", str(tmp_path / "a_file" / "sub"), *TINY_FLAGS], capsys)
    assert f"--results-dir {tmp_path / 'a_file' / 'sub'}: cannot make the folder (Not a directory)" in message
    message = error_of(["--results-dir", "/proc/nope", *TINY_FLAGS], capsys)
    assert "--results-dir /proc/nope: cannot make the folder (No such file or directory)" in message
    # The run's other output folders, before anything compiles.
    message = error_of([*common, "--checkpoint-dir", str(tmp_path / "a_file")], capsys)
    assert f"--checkpoint-dir {tmp_path / 'a_file'}: is a file, not a folder" in message
    message = error_of([*common, "--metrics-path", "/proc/nope/m.jsonl"], capsys)
    assert "--metrics-path's folder /proc/nope: cannot make the folder (No such file or directory)" in message
    message = error_of([*common, "--metrics-path", str(tmp_path)], capsys)
    assert f"--metrics-path {tmp_path}: is a folder; name a file" in message
    message = error_of([*common, "--tensorboard-dir", str(tmp_path / "a_file")], capsys)
    assert f"--tensorboard-dir {tmp_path / 'a_file'}: is a file, not a folder" in message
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
        return folders.run_folder(tmp_path, resolve(Config(**fields), env))

    plain = folder()
    assert plain.parent == tmp_path and plain.name.startswith("point_maze_edocs_seed0-")
    others = {folder(clustering="ward"), folder(fixed_lambda=0.5), folder(seed=1), folder(sigma=0.1)}
    assert plain not in others and len(others) == 4
    # Fields that do not change results, and the env's own defaults spelled out, do not.
    assert folder(quiet=True, log_every=5, metrics_path="m.jsonl") == plain
    assert folder(episode_length=envs.task_spec(env).episode_length, insert_threshold=0.1) == plain
    assert folders.run_folder(tmp_path, Config(), "mine") == tmp_path / "mine"
    with pytest.raises(flags.UsageError, match="--name"):
        folders.run_folder(tmp_path, Config(), "a/b")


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
    out = cli.run(argv)
    text = capsys.readouterr().out
    assert out.parent == tmp_path and out.name.startswith("point_maze_edocs_seed0-")
    lines = text.splitlines()
    assert any(line.startswith("EDO-CS on point_maze, seed 0: 4 iterations of 3 policies") for line in lines)
    words = ("reached the goal behind the wall", "got past the wall but not to the goal",
             "stayed trapped in front of the wall")
    summary = [line for line in lines if any(w in line for w in words)]
    assert len(summary) == 2, text
    assert summary[0].startswith("EDO-CS ") and summary[1].startswith("Vanilla ES, at the same budget, ")
    for name in ("metrics.jsonl", "metrics.json", "metrics.csv", "archive.json", "archive.png", "curve.png",
                 "comparison.png"):
        assert (out / name).is_file() and f"  {name} " in text
    final = json.loads((out / "metrics.json").read_text())
    assert final["archive_any_past_wall"][-1] in (0.0, 1.0)
    baseline = next(tmp_path.glob("point_maze_vanilla_es_seed0-*"))
    assert (baseline / "metrics.json").is_file()
    # The same command again shows the finished runs (the same summary) and runs nothing;
    # finished results are not overwritten without being asked; the comparison's are reused.
    before = (baseline / "metrics.json").stat().st_mtime_ns
    main_before = (out / "metrics.json").stat().st_mtime_ns
    assert cli.run(argv) == out
    again = capsys.readouterr().out.splitlines()
    assert f"{out}/ already holds the finished results of this run" in again[0]
    assert [line for line in again if any(w in line for w in words)] == summary
    assert (out / "metrics.json").stat().st_mtime_ns == main_before
    assert (baseline / "metrics.json").stat().st_mtime_ns == before
    assert cli.run([*argv, "--overwrite"]) == out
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
    sweep = load_sweep()

    quick = sweep.quick_sweep(sweep.Sweep(quick=True, envs=("four_peaks",)))
    assert quick.envs == ("four_peaks",) and quick.algos == sweep.QUICK_ALGOS
    assert sweep.quick_sweep(sweep.Sweep(quick=True)).envs == ("point_maze",)


def test_a_physics_task_on_the_cpu_says_how_to_get_the_gpu_wheels():
    note = messages.cpu_note("antwall", "cpu")
    assert note is not None and '".[cuda12]"' in note and "antwall" in note
    assert messages.cpu_note("antwall", "gpu") is None
    assert messages.cpu_note("point_maze", "cpu") is None  # the point masses are meant for the CPU
    assert all(messages.cpu_note(name, "cpu") for name in envs.PHYSICS_TASKS)


def test_a_named_folder_holding_another_configs_finished_run_says_what_differs(tmp_path, capsys):
    argv = ["--results-dir", str(tmp_path), "--name", "same", "--compare", "none", *TINY_FLAGS]
    folder = finished_folder(tmp_path, argv)
    message = error_of([*argv, "--seed", "3"], capsys)
    assert "the finished results of another config (seed: 0 in the folder, 3 now)" in message
    stored = json.loads((folder / "archive.json").read_text())["config"]
    (folder / "archive.json").write_text(json.dumps({"config": {**stored, "num_pairs": 50, "seed": 3, "sigma": 0.5}}))
    message = error_of([*argv, "--log-every", "1"], capsys)  # logging changes no result: not named
    assert "the finished results of another config (" in message and "same result" not in message
    assert ("another config (seed: 3 in the folder, 0 now; num_pairs: 50 in the folder, 8 now; "
            "sigma: 0.5 in the folder, 0.05 now)") in message
    assert "log_every" not in message and "--overwrite" in message
    assert sorted(p.name for p in folder.iterdir()) == ["archive.json", "metrics.json"]  # nothing run, nothing written
    (folder / "archive.json").write_text("{}")
    assert "a run whose config is not recorded" in error_of(argv, capsys)


# The last metrics row of a finished point-maze run that got past the wall but not to the goal.
FINISHED_ROW = {"best_reward": [0.1, 0.5], "archive_size": [2, 3], "archive_min_goal_distance": [0.4, 0.25],
                "archive_any_reached_goal": [0.0, 0.0], "archive_any_past_wall": [0.0, 1.0]}


def finished_folder(results_dir: Path, argv: list[str]) -> Path:
    """The results folder of ``argv``'s run, holding that run's finished results (metrics.json
    written last, archive.json with its resolved config), as :func:`edocs_jax.report.write_results` leaves it."""
    import dataclasses

    from edocs_jax.report import to_jsonable

    config = cli.parse(argv)[1]
    resolved = resolve(config, envs.make(config.env))
    name = argv[argv.index("--name") + 1] if "--name" in argv else None
    folder = folders.run_folder(results_dir, resolved, name)
    folder.mkdir(parents=True)
    (folder / "archive.json").write_text(json.dumps({"config": to_jsonable(dataclasses.asdict(resolved))}))
    (folder / "metrics.json").write_text(json.dumps(FINISHED_ROW))
    return folder


def test_the_installed_script_exits_0_and_a_repeated_command_shows_the_finished_run(tmp_path):
    """The console script ``edocs-train`` (what ``pip install`` puts beside the venv's python),
    in a subprocess: a command whose run is finished shows it, from its files, and exits 0 with
    nothing on stderr (a script that passed main's return value to sys.exit exited 1)."""
    script = Path(sys.executable).parent / "edocs-train"
    assert script.is_file(), f"{script} is missing: install the package (pip install -e .)"
    argv = ["--results-dir", str(tmp_path), "--compare", "none", *TINY_FLAGS]
    folder = finished_folder(tmp_path, argv)
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's code, whichever install made the script
    done = subprocess.run([str(script), *argv], capture_output=True, text=True, env=environment, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert lines[0] == (f"{folder}/ already holds the finished results of this run (the same config and seed give "
                        "the same result); --overwrite runs it again.")
    assert ("EDO-CS got past the wall but not to the goal: its closest policy ends 0.25 from the goal "
            "(best reward 0.5, 3 policies in the archive).") in lines
    assert f"EDO-CS's results in {folder}/:" in lines
    assert any(line.split() == ["metrics.json", *messages.FILE_NOTES["metrics_json"].split()] for line in lines)
    assert not any("archive.png" in line for line in lines)  # only the files that are there
    assert sorted(p.name for p in folder.iterdir()) == ["archive.json", "metrics.json"]  # nothing written



def test_the_seconds_of_compiling_are_said_on_screen(capsys):
    """Before the first progress bar a run compiles for tens of seconds: one line says so."""
    from edocs_jax.metrics import CompileNotice

    with CompileNotice():
        pass
    err = capsys.readouterr().err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip()]
    assert lines and all(line.startswith("compiling the warm-up and the loop (XLA, once per process) … 00:0")
                         for line in lines), err
    with CompileNotice(enabled=False):
        pass
    assert capsys.readouterr().err == ""


# -- a new user's list: every input a one-line error, and nothing left behind ------------------


def test_sizes_past_the_counters_or_the_memory_are_one_line_and_leave_no_folder(capsys, tmp_path, monkeypatch):
    from edocs_jax import sizes

    monkeypatch.setattr(sizes, "host_memory_bytes", lambda: 16 * 10**9)  # a 16 GB machine, whatever runs this
    common = ["--results-dir", str(tmp_path), *TINY_FLAGS]
    message = error_of([*common, "--num-generations", "100000000000005"], capsys)
    assert "--num-generations 100000000000005 is invalid: the run would play 1,620,000,000,000,089 episodes" in message
    message = error_of([*common, "--num-pairs", "100000000"], capsys)
    assert "--num-pairs 100000000 is invalid: one iteration would play" in message
    # P = 2·10⁵ + 10⁵ + 10¹⁰ + 10⁵ + 2·10⁵ + 2 parameters: 8 archived policies alone are 320 GB.
    message = error_of([*common, "--hidden-sizes", "100000", "100000"], capsys)
    assert "the run would hold at least 1.28 TB on one device (archive 320 GB, noise 960 GB" in message
    assert "10,000,600,002 parameters from --hidden-sizes 100000 100000" in message
    assert "more than the 16 GB of this machine's memory (CPU): lower --hidden-sizes, --archive-size or --num-pairs" \
        in message
    # The default policy (1 218 parameters on the maze) in 10⁷ archive slots: 48.7 GB.
    message = error_of(["--results-dir", str(tmp_path), "--archive-size", "10000000", "--compare", "none"], capsys)
    assert "the run would hold at least" in message and "(archive 48.7 GB," in message
    # K past the archive is the mistake told, not the generations rule that K breaks too.
    message = error_of([*common, "--num-selected", "30"], capsys)
    assert "--num-selected 30 is invalid: K must be <= --archive-size (l = 8)" in message
    error_of([*common, "--devices", "3"], capsys)
    error_of([*common, "--resume"], capsys)
    assert list(tmp_path.iterdir()) == []  # no empty results folder left by any of them


def test_an_empty_results_dir_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    message = error_of(["--results-dir", "", *TINY_FLAGS], capsys)
    assert "--results-dir '': name a folder (made if missing); the default is results" in message
    assert list(tmp_path.iterdir()) == []


def test_help_says_what_none_means_on_the_command_line(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "None: the results folder's checkpoints/" in text and "None: the results folder's metrics.jsonl" in text
    assert "None: the first multiple of --log-every from 10" in text
    assert "None: no checkpoints" not in text and "JSONL file that gets one line of metrics per iteration as the run " \
        "goes (appended and flushed after every chunk); None: none" not in text


def test_running_out_of_memory_is_one_line(capsys, tmp_path, monkeypatch):
    import jax

    from edocs_jax import api

    def exhausted(*args, **kwargs):
        raise jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 48.70GiB.\n"
                                         "BufferAssignment OOM Debugging.")

    monkeypatch.setattr(api, "train", exhausted)
    message = error_of(["--results-dir", str(tmp_path), *TINY_FLAGS], capsys)
    assert "the run ran out of memory on cpu (RESOURCE_EXHAUSTED: Out of memory while trying to allocate 48.70GiB.)" \
        in message and "lower --hidden-sizes" in message
    assert list(tmp_path.iterdir()) == []


def test_resume_after_a_changed_flag_names_the_stopped_run_and_the_flag(tmp_path, capsys):
    from edocs_jax import checkpoint, train

    argv = ["--results-dir", str(tmp_path), "--compare", "none", *TINY_FLAGS]
    config = cli.parse(argv)[1]
    folder = folders.run_folder(tmp_path, resolve(config, envs.make(config.env)))
    stopped = train(config.replace(checkpoint_dir=str(folder / "checkpoints")), on_chunk=lambda done, state: True)
    assert not stopped.finished and checkpoint.steps(folder / "checkpoints") == [2]

    message = error_of([*argv, "--sigma", "0.1", "--resume"], capsys)
    assert f"--resume: {tmp_path}/point_maze_edocs_seed0-" in message
    assert "holds no checkpoint of this config" in message
    assert f"The stopped run of point_maze EDO-CS in {folder}/ (saved at iteration 2)" in message
    assert "--sigma 0.05 there, 0.1 now." in message
    assert "run the same command with --sigma 0.05 (its values); to start this changed config afresh, leave out " \
           "--resume" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == [folder.name]  # nothing made for the changed config

    # --auto-resume starts the changed config afresh, and says so.
    assert cli.run([*argv, "--sigma", "0.1", "--auto-resume"]) != folder
    assert f"note: starting point_maze EDO-CS afresh in {tmp_path}/point_maze_edocs_seed0-" in capsys.readouterr().err
    # The way back the message names: the stopped run continues unchanged.
    assert cli.run([*argv, "--sigma", "0.05", "--resume"]) == folder
    assert json.loads((folder / "archive.json").read_text())["config"]["sigma"] == 0.05


def test_small_things_a_new_user_trips_on(tmp_path, monkeypatch):
    import signal

    assert messages.budget_line(Config(num_generations=50, generations_per_iteration=10)).startswith(
        "EDO-CS on point_maze, seed 0: 1 iteration of 5 policies × T' = 10 ES generations (50 in all)")
    assert " 40 iterations of " in messages.budget_line(Config())
    # A stop during the comparison says so, and that --resume runs only the comparison.
    from edocs_jax.cli.runs import Training
    from edocs_jax.stopping import RunInterrupted

    comparison = Training(active=True, checkpoint_dir="ck", comparison="vanilla_es")
    line = entry.stopped_line(RunInterrupted(signal.SIGINT), comparison, ["--seed", "1"])
    assert line.startswith("Stopped by SIGINT during the comparison run (Vanilla ES); the main run had finished, its "
                           "last checkpoint is in ck. Continue with: ")
    assert line.endswith("--seed 1 --resume (it runs only the comparison)")
    assert entry.stopped_line(KeyboardInterrupt(), Training(), []) == "Stopped by SIGINT."  # outside a run
    before_first = Training(active=True, checkpoint_dir=str(tmp_path / "no_checkpoints"))
    assert entry.stopped_line(RunInterrupted(signal.SIGTERM), before_first, []).startswith(
        "Stopped by SIGTERM before the first checkpoint: nothing was saved")
    # A read-only file system is told from a user's permissions.
    import os

    class ReadOnly:
        f_flag = os.ST_RDONLY

    assert folders.cannot_write(tmp_path) == f"this user cannot write into {tmp_path}"
    monkeypatch.setattr(os, "statvfs", lambda path: ReadOnly())
    assert folders.cannot_write(tmp_path) == f"{tmp_path} is on a read-only file system"


def test_resume_of_a_finished_run_shows_it_without_training(tmp_path, monkeypatch, capsys):
    from edocs_jax import api

    argv = ["--results-dir", str(tmp_path), "--compare", "none", *TINY_FLAGS]
    folder = finished_folder(tmp_path, argv)
    (folder / "checkpoints" / "4").mkdir(parents=True)
    monkeypatch.setattr("edocs_jax.checkpoint.steps", lambda directory: [4])

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(api, "train", no_training)
    assert cli.run([*argv, "--resume"]) == folder
    assert capsys.readouterr().out.startswith(f"{folder}/ already holds the finished results of this run")
