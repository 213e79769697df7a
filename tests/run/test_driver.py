"""The one host loop behind ``train`` and ``train_seeds`` (``edocs_jax.driver.drive``): the
same outputs for both, stopping (``on_chunk``, SIGINT, SIGTERM) with a checkpoint saved,
and the command line's checkpoints in its results folder, Ctrl-C included.

The runs are on the tiny point maze; the compiled programs are shared through the
session's persistent compilation cache (tests/conftest.py), which the command-line
subprocess inherits.
"""

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import edocs_jax
from edocs_jax import Config, api, batch, checkpoint, cli, driver, startup
from edocs_jax.api import train_seeds
from edocs_jax.driver import RunInterrupted

ROOT = Path(__file__).resolve().parents[2]
# tests/run/test_train.py's tiny run, 4 iterations in chunks of 2, and tests/tiny.py's vmapped one
# (tests/selection/test_contract.py): the same programs, loaded from the compilation cache when those ran first.
TINY = dict(num_generations=60, generations_per_iteration=5, num_pairs=8, archive_size=8, novelty_k=3,
            num_selected=3, episode_length=20, hidden_sizes=(8,), log_every=2, quiet=True)
SEEDS_TINY = dict(algo="nsr_es", num_generations=6, generations_per_iteration=1, num_selected=3, archive_size=6,
                  novelty_k=2, num_pairs=2, episode_length=8, hidden_sizes=(4,), kmeans_steps=3, kmeans_restarts=1,
                  log_every=2, quiet=True)
ITERATIONS = 6  # SEEDS_TINY's
SEEDS = (0, 5)


def assert_same_run(a, b):
    """Bit-for-bit equality of two runs' archives and metrics."""
    for name in ("params", "rewards", "descriptors", "valid"):
        np.testing.assert_array_equal(getattr(a.archive, name), getattr(b.archive, name), err_msg=name)
    assert a.metrics.keys() == b.metrics.keys()
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name], err_msg=name)


@pytest.fixture(scope="module")
def reference():
    """The uninterrupted one-seed run."""
    return edocs_jax.train(Config(**TINY))


def recorder():
    """A ``progress`` callback that keeps every row it gets, and the list it keeps them in."""
    rows = []
    return rows, rows.append


# -- one loop, the same outputs --------------------------------------------------------------


def test_train_and_train_seeds_give_the_same_outputs(tmp_path, capfd):
    one_rows, one_progress = recorder()
    chunks = []
    config = Config(**{**SEEDS_TINY, "quiet": False}, metrics_path=str(tmp_path / "one.jsonl"),
                    tensorboard_dir=str(tmp_path / "tb_one"))
    one = edocs_jax.train(config, progress=one_progress, on_chunk=lambda done, state: chunks.append(done))
    assert chunks == [2, 4, 6] and [int(r["iteration"]) for r in one_rows] == [2, 4, 6]
    lines = [json.loads(line) for line in (tmp_path / "one.jsonl").read_text().splitlines()]
    assert [line["iteration"] for line in lines] == list(range(1, ITERATIONS + 1))
    assert list((tmp_path / "tb_one").glob("events.out.tfevents.*"))
    assert "best=" in capfd.readouterr().err  # the progress bar

    seeds_rows, seeds_progress = recorder()
    seeds_chunks = []
    config = config.replace(metrics_path=str(tmp_path / "seeds.jsonl"), tensorboard_dir=str(tmp_path / "tb"))
    both = train_seeds(config, SEEDS, progress=seeds_progress,
                       on_chunk=lambda done, state: seeds_chunks.append(done))
    assert seeds_chunks == [2, 4, 6] and "best=" in capfd.readouterr().err
    assert seeds_rows[-1]["best_reward"].shape == (len(SEEDS),)
    np.testing.assert_array_equal(seeds_rows[-1]["best_reward"], both.metrics["best_reward"][:, -1])
    # JSONL: a line per iteration and seed, with the seed, in the order iteration, then seed.
    lines = [json.loads(line) for line in (tmp_path / "seeds.jsonl").read_text().splitlines()]
    assert [(line["iteration"], line["seed"]) for line in lines] == [
        (i, s) for i in range(1, ITERATIONS + 1) for s in SEEDS
    ]
    for i, seed in enumerate(SEEDS):
        mine = [line for line in lines if line["seed"] == seed]
        np.testing.assert_array_equal([line["best_reward"] for line in mine], both.metrics["best_reward"][i])
        assert [line["selected"] for line in mine] == both.metrics["selected"][i].tolist()
        assert list((tmp_path / "tb" / f"seed{seed}").glob("events.out.tfevents.*"))
    # The same timings from the same loop.
    expected = {"build_s", "warm_up_s", "to_compiled_loop_s", "first_chunk_s", "loop_s", "host_gap_s", "dispatch_s"}
    assert set(one.timings) == set(both.timings) == expected
    for timings in (one.timings, both.timings):  # two disjoint parts of the loop's time
        assert 0 < timings["host_gap_s"] and 0 < timings["dispatch_s"]  # each counted, chunk by chunk
        assert timings["host_gap_s"] + timings["dispatch_s"] <= timings["loop_s"]


def test_the_progress_bar_of_seeds_shows_all_steps_the_best_seed_and_the_smallest_archive():
    latest = {"env_steps": np.array([10.0, 30.0]), "best_reward": np.array([np.nan, -2.0]),
              "archive_size": np.array([5, 3]), "iteration": np.array([4, 4])}
    assert batch.seeds_summary(latest) == {"env_steps": 40.0, "best_reward": -2.0, "archive_size": 3}


def test_a_run_batch_signs_what_tells_its_members_apart_and_lays_out_their_rows():
    from edocs_jax.program import build

    ctx, algorithm = build(Config(**SEEDS_TINY))
    plain = checkpoint.run_signature(ctx)
    assert batch.RunBatch.single(0).signature(ctx) == plain
    assert batch.RunBatch(SEEDS).signature(ctx) == {**plain, "run": {**plain["run"], "seeds": [0, 5]}}
    variants = batch.RunBatch(SEEDS, arms=[(0, 0.5), (0.5, 0.5)], algos=["nsr_es", "vanilla_es"])
    assert variants.signature(ctx)["run"] | {"seeds": None} == {
        **plain["run"], "seeds": None, "arms": [[0.0, 0.5], [0.5, 0.5]], "algos": ["nsr_es", "vanilla_es"]}
    inputs = variants.inputs(ctx, algorithm)
    np.testing.assert_array_equal(inputs.arms, [[0.0, 0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(jax.random.key_data(inputs.key[1]), jax.random.key_data(jax.random.key(5)))
    np.testing.assert_array_equal(np.asarray(inputs.data.agents), [3, 1])  # NSR-ES's K agents, Vanilla ES's one
    assert batch.RunBatch(SEEDS).inputs(ctx, algorithm).arms is None  # the config's, as a run alone has
    with pytest.raises(ValueError, match="the program of nsr_es runs nsr_es, vanilla_es, not edocs"):
        batch.RunBatch(SEEDS, algos=["nsr_es", "edocs"]).inputs(ctx, algorithm)
    with pytest.raises(ValueError, match="1 rows of arms for 2 runs"):
        batch.RunBatch(SEEDS, arms=[(0.0, 0.5)])
    with pytest.raises(ValueError, match="an unstacked batch has one member, not 2"):
        batch.RunBatch(SEEDS, stacked=False)
    with pytest.raises(ValueError, match="an unstacked batch runs the config's arms and algorithm"):
        batch.RunBatch((0,), arms=[(0.0, 0.5)], stacked=False)
    # A chunk's (runs, log_every, ...) metrics become rows (kept, runs, ...); a plain run's stay as they are.
    chunk = {"x": np.arange(6).reshape(2, 3)}
    np.testing.assert_array_equal(batch.RunBatch(SEEDS).rows(chunk, 2)["x"], [[0, 3], [1, 4]])
    np.testing.assert_array_equal(batch.RunBatch.single(0).rows({"x": np.arange(3)}, 2)["x"], [0, 1])
    assert batch.RunBatch(SEEDS).row_shape((2, 3, 4)) == (2, 4) and batch.RunBatch.single(0).row_shape((3, 4)) == (4,)


# -- stopping: on_chunk and signals -----------------------------------------------------------


def test_on_chunk_stops_a_single_run_saved_and_a_resume_finishes_it(reference, tmp_path):
    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=4)
    stopped = edocs_jax.train(config, on_chunk=lambda done, state: done >= 2)
    assert not stopped.finished and len(stopped.metrics["iteration"]) == 2
    assert checkpoint.steps(config.checkpoint_dir) == [2]  # a stop saves, off the interval (4) too
    resumed = edocs_jax.train(config, resume=True)
    assert resumed.finished and resumed.resumed_from == 2
    assert_same_run(reference, resumed)


def send(signum, times=1, at=2):
    """An ``on_chunk`` callback that sends this process ``signum`` (``times`` times) after
    iteration ``at``: as if it came while that chunk ran."""

    def on_chunk(done, state):
        if done == at:
            for _ in range(times):
                os.kill(os.getpid(), signum)

    return on_chunk


@pytest.mark.parametrize("signum,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_chunk_saves_and_the_run_resumes(reference, tmp_path, signum, code):
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"), metrics_path=str(tmp_path / "m.jsonl"))
    rows, progress = recorder()
    with pytest.raises(RunInterrupted) as stop:
        edocs_jax.train(config, on_chunk=send(signum), progress=progress)
    assert (stop.value.signum, stop.value.iteration, stop.value.total, stop.value.exit_code) == (signum, 2, 4, code)
    assert stop.value.checkpoint_dir == str(Path(config.checkpoint_dir).absolute())
    assert checkpoint.steps(config.checkpoint_dir) == [2]  # not on the interval (10): saved for the stop
    assert [int(row["iteration"]) for row in rows] == [2]  # the chunk's outputs went out before it stopped
    assert len((tmp_path / "m.jsonl").read_text().splitlines()) == 2
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # the loop's handlers are gone
    resumed = edocs_jax.train(config, resume=True)
    assert resumed.resumed_from == 2
    assert_same_run(reference, resumed)


def test_a_second_signal_changes_nothing_the_chunk_still_ends_saved(tmp_path):
    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"))
    with pytest.raises(RunInterrupted) as stop:
        edocs_jax.train(config, on_chunk=send(signal.SIGINT, times=2))
    assert (stop.value.signum, stop.value.iteration) == (signal.SIGINT, 2)
    assert stop.value.checkpoint_dir == str(Path(config.checkpoint_dir).absolute())
    assert checkpoint.steps(config.checkpoint_dir) == [2]


def test_without_a_checkpoint_folder_a_signal_still_ends_the_chunk_with_nothing_saved():
    # Whatever an earlier test in this worker left in place, the run sets its own handlers and
    # gives them back.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(RunInterrupted) as stop:
            edocs_jax.train(Config(**TINY), on_chunk=send(signal.SIGTERM))
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (stop.value.signum, stop.value.iteration, stop.value.checkpoint_dir) == (signal.SIGTERM, 2, None)
    assert "nothing was saved" in str(stop.value)


def test_the_default_interval_saves_a_run_of_120_iterations_by_iteration_20():
    """A job restarted with --auto-resume after 20 of 120 iterations must not start afresh."""
    saved = []
    config, last = Config(), 0
    for done in range(config.log_every, 121, config.log_every):
        if driver.save_due(object(), config, last, done, 120):
            saved.append(last := done)
    assert saved and saved[0] <= 20 and saved[-1] == 120


# -- the command line -----------------------------------------------------------------------

# TINY as flags, with 40 iterations: room to be stopped after a checkpoint, well before the end.
FLAGS = ["--num-generations", "600", "--generations-per-iteration", "5", "--num-pairs", "8", "--archive-size", "8",
         "--novelty-k", "3", "--num-selected", "3", "--episode-length", "20", "--hidden-sizes", "8",
         "--log-every", "2", "--quiet", "--compare", "none"]


def results_of(folder):
    """A finished run's metrics.json, and archive.json without its timings and the config
    fields that change no result (its folders, how often it saved)."""
    archive = json.loads((folder / "archive.json").read_text())
    del archive["timings"]
    archive["config"] = {k: v for k, v in archive["config"].items() if k not in checkpoint.RESUMABLE_FIELDS}
    return json.loads((folder / "metrics.json").read_text()), archive


@pytest.mark.slow  # CI runs it (.ci/run)
def test_ctrl_c_on_the_command_line_saves_and_the_printed_command_resumes(tmp_path, capsys):
    # Checkpoints every chunk: the first comes early, and the saves leave time to stop it before the end.
    argv = ["--results-dir", str(tmp_path / "stopped"), *FLAGS, "--checkpoint-every", "2"]
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-m", "edocs_jax", *argv], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=environment, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 240
        folder = None
        while time.monotonic() < deadline and child.poll() is None:
            found = list((tmp_path / "stopped").glob("point_maze_edocs_seed0-*/checkpoints"))
            if found and checkpoint.steps(found[0]):  # at least one chunk done and saved
                folder = found[0]
                child.send_signal(signal.SIGINT)
                break
            time.sleep(0.02)
        out, err = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
    assert folder is not None, err[-2000:]
    assert child.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Stopped by SIGINT at iteration "), err
    saved = checkpoint.steps(folder)
    assert f"the checkpoint of iteration {saved[-1]} is in {folder}" in lines[0]
    assert 0 < saved[-1] < 40 and not (folder.parent / "metrics.json").exists()
    assert len((folder.parent / "metrics.jsonl").read_text().splitlines()) == saved[-1]
    # Without --resume the same command refuses to mix a fresh run into the saved one.
    with pytest.raises(SystemExit) as refused:
        cli.main(argv)
    assert refused.value.code == 2 and "--resume to continue it" in capsys.readouterr().err
    # The printed command continues it, to exactly the uninterrupted run's results.
    command = shlex.split(lines[0].split("Continue with: ")[1])
    assert command[:3] == [sys.executable, "-m", "edocs_jax"] and command[-1] == "--resume"  # works as printed
    assert cli.run(command[3:]) == folder.parent
    reference = cli.run(["--results-dir", str(tmp_path / "whole"), *FLAGS])
    assert results_of(folder.parent) == results_of(reference)
    assert (folder.parent / "metrics.jsonl").read_text() == (reference / "metrics.jsonl").read_text()


def interrupt_while_compiling(monkeypatch, how):
    """Makes the next run stop before its loop, as a Ctrl-C (or a SIGTERM) while it compiles."""

    def start_run(*args, **kwargs):
        if how == "sigterm":
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)  # the handler raises as soon as the signal is delivered
        raise KeyboardInterrupt

    monkeypatch.setattr(startup, "start_run", start_run)


def wait_for_left_work(timeout_s: float = 30.0) -> None:
    """Waits until no run's work is left on a thread of its own (a run stopped mid-compile
    leaves its thread to finish), so that it cannot overlap the next test: once, with such a
    thread still running, the main thread's ``ast.parse`` (tyro reading the options' help)
    failed with CPython's "AST constructor recursion depth mismatch"."""
    from edocs_jax import stopping

    deadline = time.monotonic() + timeout_s
    while stopping.working() and time.monotonic() < deadline:
        time.sleep(0.05)


@pytest.mark.parametrize("how,code", [("ctrl_c", 130), ("sigterm", 143)])
def test_a_run_stopped_before_its_first_checkpoint_leaves_nothing(tmp_path, monkeypatch, capsys, how, code):
    handler = signal.getsignal(signal.SIGTERM)
    wait_for_left_work()
    interrupt_while_compiling(monkeypatch, how)
    with pytest.raises(SystemExit) as stop:
        cli.main(["--results-dir", str(tmp_path), *FLAGS])
    wait_for_left_work()
    assert stop.value.code == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nothing was saved" in err
    assert list(tmp_path.iterdir()) == []  # no folder with an empty metrics.jsonl
    assert signal.getsignal(signal.SIGTERM) == handler  # the command line's own is gone


def test_checkpoint_every_saves_into_the_results_folder(tmp_path):
    out = cli.run(["--results-dir", str(tmp_path), *FLAGS, "--num-generations", "60", "--checkpoint-every", "2"])
    assert checkpoint.steps(out / "checkpoints") == [2, 4]


def test_the_default_interval_is_rounded_to_chunk_ends_and_a_given_one_honoured_or_refused(capsys):
    assert cli.parse(["--log-every", "4"])[1].checkpoint_every == 12  # the default 10, on a chunk end
    assert cli.parse(["--log-every", "5"])[1].checkpoint_every == 10
    assert cli.parse(["--log-every", "3", "--checkpoint-every", "12"])[1].checkpoint_every == 12
    # A value given is never rounded: 10 with --log-every 3 is refused, not saved every 12.
    for argv, nearest in ((["--log-every", "3", "--checkpoint-every", "10"], "9 or 12"),
                          (["--checkpoint-every", "7"], "10"), (["--log-every", "4", "--checkpoint-every", "2"], "4")):
        with pytest.raises(SystemExit) as exit_:
            cli.main(argv)
        assert exit_.value.code == 2
        err = " ".join(line.strip("│ ") for line in capsys.readouterr().err.splitlines())
        every, log_every = argv[-1], (argv[1] if argv[0] == "--log-every" else "10")
        assert f"--checkpoint-every {every} is invalid: must be a multiple of --log-every ({log_every})" in err
        assert f"({nearest} would do)" in err and "Traceback" not in err
    with pytest.raises(ValueError, match="checkpoint_every.*multiple of log_every"):
        Config(log_every=4, checkpoint_every=6, checkpoint_dir="ck")


class Called(Exception):
    pass


def test_overwrite_replaces_an_unfinished_runs_checkpoints(tmp_path, monkeypatch, capsys):
    from edocs_jax import envs
    from edocs_jax.cli.folders import run_folder
    from edocs_jax.program import resolve

    argv = ["--results-dir", str(tmp_path), *FLAGS]
    _, config = cli.parse(argv)
    folder = run_folder(tmp_path, resolve(config, envs.make("point_maze"))) / "checkpoints"
    (folder / "10").mkdir(parents=True)
    monkeypatch.setattr(checkpoint, "steps", lambda path: [10] if (Path(path) / "10").is_dir() else [])

    def train(*args, **kwargs):
        raise Called

    monkeypatch.setattr(api, "train", train)
    with pytest.raises(SystemExit):
        cli.main(argv)
    assert "holds the checkpoints of an unfinished run" in capsys.readouterr().err and folder.is_dir()
    with pytest.raises(Called):
        cli.main([*argv, "--overwrite"])
    assert not (folder / "10").exists()  # the folder itself is made again, empty, for the new run


def test_a_signal_inside_a_gc_callback_raises_nothing_there_and_still_stops_the_run():
    """A Ctrl-C while a run compiles can land in a garbage-collection callback (XLA has one).
    A handler that raised there would have its exception dropped (the run compiles on) or,
    from a callback that C++ made, thrown through C++ (SIGABRT). The guard's handler only notes
    the signal; the waiting thread raises it."""
    import concurrent.futures
    import gc

    from edocs_jax.stopping import StopGuard

    previous = signal.getsignal(signal.SIGINT)
    fired, raised = [], []

    def callback(phase, info):
        if phase == "start" and not fired:
            fired.append(True)
            try:
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):  # the handler runs here, inside the callback
                    pass
            except BaseException as error:  # noqa: BLE001 - what a raising handler would throw
                raised.append(error)

    gc.callbacks.append(callback)
    try:
        with StopGuard() as guard:
            gc.collect()
            assert fired and not raised and guard.received == signal.SIGINT
            pending = concurrent.futures.Future()  # a compile that never ends
            with pytest.raises(RunInterrupted) as stop:
                guard.wait(pending)
    finally:
        gc.callbacks.remove(callback)
    assert stop.value.signum == signal.SIGINT and stop.value.exit_code == 130
    assert signal.getsignal(signal.SIGINT) is previous
    # Waiting on work returns its result when no signal came.
    with StopGuard() as guard:
        done = concurrent.futures.Future()
        done.set_result("compiled")
        assert guard.wait(done) == "compiled"


def test_an_entry_points_guard_raises_the_first_signal_at_once_and_only_notes_the_next():
    from edocs_jax.stopping import StopGuard

    with StopGuard(raise_at_once=True) as outer:
        with pytest.raises(RunInterrupted) as first:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10**6):  # the handler raises at the next Python line
                pass
        os.kill(os.getpid(), signal.SIGINT)  # while the first is being handled: noted only
        for _ in range(10**5):
            pass
        assert first.value.signum == signal.SIGTERM and outer.received == signal.SIGTERM
        with StopGuard() as inner:  # a run's guard inside it sees the signals noted so far
            assert inner.received == signal.SIGTERM


@pytest.mark.slow  # CI runs it (.ci/run)
def test_ctrl_c_twice_while_compiling_stops_the_command_line_at_once_in_one_line(tmp_path):
    """AntWall takes tens of seconds to build and compile on a CPU: two Ctrl-C's a moment apart
    in that time end the process within seconds, in one line, exit 130, nothing left behind."""
    from tests.interrupt import assert_one_clean_stop, ctrl_c_twice

    argv = [sys.executable, "-m", "edocs_jax", "--env", "antwall", "--results-dir", str(tmp_path), "--compare", "none"]
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    # Three seconds after the budget line, printed just before the run builds and compiles.
    line = assert_one_clean_stop(*ctrl_c_twice(argv, environment, tmp_path, after_s=3, after_line="EDO-CS on antwall"))
    assert "nothing was saved" in line
    assert list(tmp_path.iterdir()) == []


def test_resume_with_nothing_to_resume_is_refused_before_anything_is_built_or_made(tmp_path):
    from edocs_jax import train
    from edocs_jax.checkpoint import CheckpointError

    folder = tmp_path / "missing" / "checkpoints"
    with pytest.raises(CheckpointError, match=f"No checkpoint to resume from in {folder}"):
        train(Config(checkpoint_dir=str(folder), quiet=True), resume=True)
    assert not (tmp_path / "missing").exists()
