"""Reliability: checkpoint and resume (bit for bit, after SIGKILL), refusals with clear
messages, non-finite values from the simulator, the env contract, and progress outputs.

Every run here is on a point maze whose episodes go wrong 30 % of the time (NaN rewards
and observations, infinite behaviours, overflowing observations), so resuming is tested
with non-finite values in the state and metrics, and the fault handling on every run.
Programs compiled once in this module are loaded from a persistent compilation cache
afterwards (a fresh temporary one per session), so the runs here compile the tiny
trainer about twice in all.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import edocs_jax
from edocs_jax import Config, checkpoint, envs, es
from edocs_jax.checkpoint import CheckpointError
from edocs_jax.metrics import ProgressBar
from edocs_jax.program import build
from tests.helpers import assert_same_run, leaves
from tests.run.faulty import ENV

ROOT = Path(__file__).resolve().parents[2]
TINY = dict(num_generations=120, generations_per_iteration=5, num_pairs=8, archive_size=8, novelty_k=3,
            num_selected=3, episode_length=20, hidden_sizes=(8,), log_every=2, quiet=True)
ITERATIONS = 8


def run(config, **options):
    """``train`` on the faulty maze: every run here meets non-finite values."""
    return edocs_jax.train(config, env=ENV, **options)


@pytest.fixture(scope="module", autouse=True)
def compilation_cache(tmp_path_factory):
    from jax.experimental.compilation_cache import compilation_cache as cc

    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes")
    before = {name: getattr(jax.config, name) for name in names}
    path = tmp_path_factory.mktemp("jax_cache")
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    cc.reset_cache()
    yield path
    for name, value in before.items():
        jax.config.update(name, value)
    cc.reset_cache()


class Interrupted(Exception):
    pass


def stop_at(iteration):
    def progress(latest):
        if int(latest["iteration"]) >= iteration:
            raise Interrupted

    return progress


@pytest.fixture(scope="module")
def reference():
    """The uninterrupted run."""
    return run(Config(**TINY))


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run checkpointed every 4 iterations and stopped after iteration 6: its checkpoint is of iteration 4."""
    root = tmp_path_factory.mktemp("interrupted")
    config = Config(**TINY, checkpoint_dir=str(root / "ck"), checkpoint_every=4, metrics_path=str(root / "m.jsonl"))
    with pytest.raises(Interrupted):
        run(config, progress=stop_at(6))
    assert checkpoint.steps(root / "ck") == [4]
    return config, root


def copy_of(interrupted, tmp_path):
    """The interrupted run's checkpoints copied to ``tmp_path``, and its config pointed at them."""
    config, root = interrupted
    shutil.copytree(root / "ck", tmp_path / "ck")
    return config.replace(checkpoint_dir=str(tmp_path / "ck"), metrics_path=str(tmp_path / "m.jsonl"))


# -- checkpoint and resume ------------------------------------------------------------------


def test_resumed_run_equals_the_uninterrupted_one_bit_for_bit(reference, interrupted, tmp_path, capfd):
    config = copy_of(interrupted, tmp_path)
    shutil.copy(interrupted[1] / "m.jsonl", tmp_path / "m.jsonl")
    assert len((tmp_path / "m.jsonl").read_text().splitlines()) == 6  # streamed before the stop
    # log_every (the chunk length) may differ on resume: each iteration is the same loop body.
    resumed = run(config.replace(log_every=4, tensorboard_dir=str(tmp_path / "tb")), resume=True)
    assert resumed.resumed_from == 4 and "warm_up_s" not in resumed.timings
    assert_same_run(reference, resumed)
    assert checkpoint.steps(config.checkpoint_dir) == [4, 8]  # every 4 iterations, and at the end
    # The JSONL stream was cut back to the checkpoint, then continued: one line per iteration.
    lines = [json.loads(line) for line in (tmp_path / "m.jsonl").read_text().splitlines()]
    assert [line["iteration"] for line in lines] == list(range(1, ITERATIONS + 1))
    np.testing.assert_array_equal([line["best_reward"] for line in lines], reference.metrics["best_reward"])
    assert [line["selected"] for line in lines] == reference.metrics["selected"].tolist()
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    # quiet: no progress bar.
    assert "it/s" not in capfd.readouterr().err
    # Resuming a finished run runs nothing and returns the same result.
    again = run(config, resume=True)
    assert again.resumed_from == ITERATIONS and "first_chunk_s" not in again.timings
    assert_same_run(reference, again)


CHILD = textwrap.dedent(
    """
    import json, sys, time
    sys.path.insert(0, sys.argv[2])
    import edocs_jax
    from edocs_jax import Config
    from tests.run.faulty import ENV

    options = json.loads(sys.argv[1])
    options["hidden_sizes"] = tuple(options["hidden_sizes"])

    def progress(latest):
        print("iteration", int(latest["iteration"]), flush=True)
        time.sleep(0.5)

    edocs_jax.train(Config(**options), env=ENV, progress=progress)
    print("finished", flush=True)
    """
)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_run_killed_mid_way_resumes_from_its_last_checkpoint(reference, compilation_cache, tmp_path):
    every = 4
    options = {**TINY, "quiet": False, "checkpoint_dir": str(tmp_path / "ck"), "checkpoint_every": every,
               "metrics_path": str(tmp_path / "m.jsonl")}
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu",
                   "JAX_COMPILATION_CACHE_DIR": str(compilation_cache),
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    with open(tmp_path / "stderr.txt", "w") as stderr:
        command = [sys.executable, str(script), json.dumps(options), str(ROOT)]
        child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, text=True, env=environment,
                                 cwd=tmp_path)
        seen = 0
        try:
            for line in child.stdout:
                if line.startswith("iteration"):
                    seen = int(line.split()[1])
                    if seen >= 6:
                        child.send_signal(signal.SIGKILL)
                        break
            child.wait(timeout=120)
        finally:
            if child.poll() is None:
                child.kill()
    assert child.returncode == -signal.SIGKILL, (tmp_path / "stderr.txt").read_text()[-2000:]
    assert "best=" in (tmp_path / "stderr.txt").read_text()  # the progress bar, as quiet is off
    saved = checkpoint.steps(tmp_path / "ck")
    assert saved and saved[-1] >= seen - every  # at most checkpoint_every iterations lost
    # The metrics stream holds whole lines only.
    for line in (tmp_path / "m.jsonl").read_text().splitlines():
        json.loads(line)
    names = ("checkpoint_dir", "checkpoint_every", "metrics_path")
    resumed = run(Config(**TINY).replace(**{k: options[k] for k in names}), resume=True)
    assert resumed.resumed_from == saved[-1]
    assert_same_run(reference, resumed)
    assert len((tmp_path / "m.jsonl").read_text().splitlines()) == ITERATIONS


def test_a_save_cut_short_is_ignored(interrupted, tmp_path):
    config = copy_of(interrupted, tmp_path)
    # What orbax leaves when a process dies mid-save: a temporary step directory.
    shutil.copytree(tmp_path / "ck" / "4", tmp_path / "ck" / "8.orbax-checkpoint-tmp-1234")
    assert checkpoint.steps(config.checkpoint_dir) == [4]
    ctx, _ = build(config, ENV)
    store = checkpoint.Checkpointer(config.checkpoint_dir)
    try:
        step, _ = store.check(checkpoint.run_signature(ctx), str(jax.random.key_impl(jax.random.key(0))))
    finally:
        store.close()
    assert step == 4


def test_resuming_with_a_different_computation_is_refused_naming_the_fields(interrupted, tmp_path):
    config = copy_of(interrupted, tmp_path)
    start = time.perf_counter()
    with pytest.raises(CheckpointError) as error:
        run(config.replace(seed=1, sigma=0.1), resume=True)
    message = str(error.value)
    assert "Config.seed: 0 in the checkpoint, 1 now" in message
    assert "Config.sigma: 0.05 in the checkpoint, 0.1 now" in message
    assert "log_every" in message  # the fields that may differ are listed
    assert "num_pairs" not in message
    assert time.perf_counter() - start < 20  # refused before anything is compiled
    # The env of the checkpoint is part of what must agree.
    with pytest.raises(CheckpointError, match="env_type"):
        edocs_jax.train(config, envs.make("point_maze"), resume=True)


def test_resume_needs_a_checkpoint_and_a_fresh_run_needs_an_empty_folder(interrupted, tmp_path):
    config = copy_of(interrupted, tmp_path)
    with pytest.raises(CheckpointError, match="already holds checkpoints"):
        run(config)
    with pytest.raises(CheckpointError, match="No checkpoint to resume from"):
        run(config.replace(checkpoint_dir=str(tmp_path / "empty")), resume=True)
    with pytest.raises(ValueError, match="checkpoint_dir"):
        run(Config(**TINY), resume=True)
    with pytest.raises(ValueError, match="resume"):
        run(config, resume="yes")


def corrupt_arrays(step_dir):
    for path in (step_dir / "state").rglob("*"):
        if path.is_file() and path.parent.name == "d":
            path.write_bytes(b"not an array" * 3)


def empty_data_files(step_dir):
    """Zero-byte data files, as a disk that filled up mid-save leaves them."""
    for path in step_dir.rglob("*"):
        if path.is_file() and path.parent.name == "d":
            path.write_bytes(b"")


def corrupt_meta(step_dir):
    for path in (step_dir / "meta").rglob("*"):
        if path.is_file() and path.name != "commit_success.txt":
            path.write_text("{ half a json")


def remove_state(step_dir):
    shutil.rmtree(step_dir / "state")


@pytest.mark.parametrize("damage", [corrupt_arrays, empty_data_files, corrupt_meta, remove_state])
def test_a_corrupt_checkpoint_is_a_clear_error(interrupted, tmp_path, damage):
    config = copy_of(interrupted, tmp_path)
    damage(tmp_path / "ck" / "4")
    with pytest.raises(CheckpointError) as error:
        run(config, resume=True)
    message = str(error.value)
    assert message.startswith(f"The checkpoint {tmp_path / 'ck' / '4'} (iteration 4) could not be read; it is corrupt")
    assert message.endswith(". There is no earlier checkpoint; start afresh with resume=False in an empty "
                            "checkpoint_dir.")
    assert len(message) < 1200


class Unraisable:
    """What sys.unraisablehook receives."""

    def __init__(self, error: BaseException):
        self.exc_type, self.exc_value, self.exc_traceback = type(error), error, None
        self.err_msg, self.object = None, None


def test_a_failed_restore_drops_only_the_closed_event_loop_tracebacks(monkeypatch):
    """Orbax's reads still in flight after a failed restore call back into its closed event
    loop; those RuntimeErrors print tracebacks around the one-line error unless dropped."""
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    checkpoint.quiet_closed_loop_callbacks()
    checkpoint.quiet_closed_loop_callbacks()  # once per process: not a chain of hooks
    other = Unraisable(RuntimeError("something else"))
    sys.unraisablehook(Unraisable(RuntimeError("Event loop is closed")))
    sys.unraisablehook(Unraisable(ValueError("Event loop is closed")))
    sys.unraisablehook(other)
    assert len(seen) == 2 and seen[0].exc_type is ValueError and seen[1] is other


def test_the_state_round_trips_through_a_checkpoint_with_typed_keys_and_empty_arrays(reference, tmp_path):
    """Orbax saves the state pytree, each array named by its path; typed keys go as their key
    data and zero-size arrays (no extra task scores) as empty nodes, and all come back."""
    state = reference.state.replace(archive=reference.state.archive.replace(extras=jnp.zeros((8, 0))))
    assert checkpoint.stored(state).archive.extras is None
    store = checkpoint.Checkpointer(tmp_path / "ck")
    try:
        store.save(ITERATIONS, state, reference.metrics, {"config": {}, "run": {}})
        step, meta = store.check({"config": {}, "run": {}}, checkpoint.key_impl(state))
        rows = {k: jax.ShapeDtypeStruct(v.shape[1:], v.dtype) for k, v in reference.metrics.items()}
        back = store.restore(jax.eval_shape(lambda s: s, state), rows, step, meta).state
    finally:
        store.close()
    for x, y in zip(leaves(state), leaves(back), strict=True):
        np.testing.assert_array_equal(x, y)
    assert jax.dtypes.issubdtype(back.key.dtype, jax.dtypes.prng_key) and back.archive.extras.shape == (8, 0)
    assert "archive" in (tmp_path / "ck" / str(ITERATIONS) / "state" / "_METADATA").read_text()


# -- faults ---------------------------------------------------------------------------------


def episodes_of(config):
    """Episodes a run takes: the warm-up's, then per iteration the perturbations' and the offspring's."""
    k = config.num_selected
    per_iteration = k * 2 * config.num_pairs * config.generations_per_iteration + k * config.eval_episodes
    return config.archive_size * config.eval_episodes + ITERATIONS * per_iteration


def test_non_finite_values_never_enter_the_archive_es_or_bandit_and_are_counted(reference):
    config, archive, state, metrics = reference.config, reference.archive, reference.state, reference.metrics
    valid = archive.valid
    assert valid.sum() >= config.num_selected
    for field in (archive.params, archive.rewards, archive.descriptors, archive.extras):
        assert np.all(np.isfinite(np.asarray(field)[valid]))
    # Counted: about 30 % of all episodes, never decreasing.
    counts = metrics["nonfinite_episodes"]
    assert np.all(np.diff(counts) >= 0)
    assert 0.1 < counts[-1] / episodes_of(config) < 0.5
    # The bandit, observation statistics and the rest of the state stay finite.
    for name, tree in (("bandit", state.bandit), ("obs_stats", state.obs_stats),
                       ("behavior_states", state.behavior_states)):
        for leaf in leaves(tree):
            assert np.all(np.isfinite(leaf)), name
    assert 0 < float(state.bandit.counts.sum()) <= config.num_selected * ITERATIONS
    assert np.all(np.isfinite(metrics["best_reward"])) and np.all(np.isfinite(metrics["mean_reward"]))
    assert np.isfinite(metrics["offspring_rewards"]).mean() > 0.5  # the ES keeps producing finite policies


def test_auto_resume_starts_afresh_without_a_checkpoint(interrupted, tmp_path):
    config = copy_of(interrupted, tmp_path).replace(checkpoint_dir=str(tmp_path / "new"))
    with pytest.raises(Interrupted):
        run(config, resume="auto", progress=stop_at(2))
    assert checkpoint.steps(tmp_path / "new") == []  # stopped before its first checkpoint
    # Afresh: the metrics stream starts at iteration 1 (the stop came after the chunk of 1-2).
    lines = [json.loads(line) for line in (tmp_path / "m.jsonl").read_text().splitlines()]
    assert [line["iteration"] for line in lines] == [1, 2]


def test_shaping_ranks_every_non_finite_score_lowest_and_the_step_stays_finite():
    scores = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1.0, 2.0, 0.5])
    fitness = es.shape(scores, "centered_ranks")
    assert set(np.argsort(np.asarray(fitness))[:3]) == {0, 1, 2}
    assert float(fitness[4]) == 0.5
    assert np.all(np.isfinite(np.asarray(es.shape(scores, "none"))))
    noise = jax.random.normal(jax.random.key(0), (3, 5))
    mixed = es.mixed_fitness(scores, jnp.array([jnp.inf, jnp.nan, 1.0, 2.0, 3.0, 4.0]), jnp.array(0.5),
                             "centered_ranks")
    assert np.all(np.isfinite(np.asarray(es.gradient(noise, mixed, 0.05))))


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(set(edocs_jax.ALGORITHMS) - {"edocs"}))
def test_every_algorithm_keeps_non_finite_values_out(algo):
    config = Config(**TINY, algo=algo)
    result = run(config)
    valid = result.archive.valid
    for field in (result.archive.params, result.archive.rewards, result.archive.descriptors):
        assert np.all(np.isfinite(np.asarray(field)[valid]))
    assert result.metrics["nonfinite_episodes"][-1] > 0
    for leaf in leaves(result.state.obs_stats) + leaves(result.state.bandit):
        assert np.all(np.isfinite(leaf))
    for leaf in leaves(result.state.algo):
        if np.issubdtype(leaf.dtype, np.floating):
            assert not np.any(np.isnan(leaf)), algo


@pytest.mark.slow
def test_diverged_parameters_never_enter_the_archive():
    result = edocs_jax.train(Config(**TINY, learning_rate=1e38))  # Adam steps of 1e38 overflow to inf
    assert result.metrics["nonfinite_episodes"][-1] > 0  # the diverged policies met non-finite values
    valid = result.archive.valid
    assert np.all(np.isfinite(result.archive.params[valid]))
    assert np.all(np.isfinite(result.archive.rewards[valid]))


# -- the env contract -----------------------------------------------------------------------


class Wrapper:
    """point_maze with one part of the State bent out of the contract."""

    def __init__(self, **options):
        self.inner = envs.make("point_maze", **options)

    @property
    def action_size(self):
        return self.inner.action_size

    def reset(self, key):
        return self.inner.reset(key)

    def step(self, state, action):
        return self.inner.step(state, action)


class VectorReward(Wrapper):
    def step(self, state, action):
        nxt = self.inner.step(state, action)
        return nxt.replace(reward=jnp.stack([nxt.reward, nxt.reward]))


class StepAddsInfo(Wrapper):
    def step(self, state, action):
        nxt = self.inner.step(state, action)
        return nxt.replace(info={**nxt.info, "extra": jnp.zeros(())})


class IntegerObs(Wrapper):
    def reset(self, key):
        state = self.inner.reset(key)
        return state.replace(obs=state.obs.astype(jnp.int32))


class NoActions(Wrapper):
    action_size = 0


class BadBehavior(Wrapper):
    behavior = "pixels"


class StepChangesDtype(Wrapper):
    def step(self, state, action):
        nxt = self.inner.step(state, action)
        return nxt.replace(done=nxt.done.astype(jnp.int32))


@pytest.mark.parametrize(
    "env,match",
    [
        (VectorReward(), "State.reward .* must be a scalar"),
        (StepAddsInfo(), r"another structure.*\['extra'\]"),
        (IntegerObs(), "State.obs .* float dtype"),
        (NoActions(), "action_size is 0"),
        (BadBehavior(), "env.behavior"),
        (StepChangesDtype(), "env.step changes State.done"),
    ],
)
def test_an_env_breaking_the_contract_is_refused_before_anything_runs(env, match):
    with pytest.raises(ValueError, match=match) as error:
        build(Config(**TINY), env)
    if "behavior" not in match:
        assert envs.CONTRACT in str(error.value)


def test_every_tiny_env_keeps_the_contract():
    # (observation, action, descriptor) sizes: both tiny tasks are a point on a plane.
    for name in ("point_maze", "four_peaks"):
        assert envs.check_contract(envs.make(name)) == (2, 2, 2), name
    # The check reads the wrapped env's shapes, not a fixed answer.
    assert envs.check_contract(WideObservation()) == (5, 2, 2)


class WideObservation(Wrapper):
    """point_maze with three zeros appended to the observation."""

    def reset(self, key):
        state = self.inner.reset(key)
        return state.replace(obs=jnp.concatenate([state.obs, jnp.zeros(3)]))

    def step(self, state, action):
        nxt = self.inner.step(state.replace(obs=state.obs[:2]), action)
        return nxt.replace(obs=jnp.concatenate([nxt.obs, jnp.zeros(3)]))


# -- progress and streams -------------------------------------------------------------------


def test_the_progress_bar_takes_any_summary(capsys):
    with ProgressBar(3, unit="run", desc="sweep") as bar:
        bar.update(1, {"best_reward": 1.5, "env_steps": 100.0})
        bar.update(1, seed=3)
        bar.update(1)
    err = capsys.readouterr().err
    assert "sweep" in err and "3/3" in err and "best=1.5" in err and "seed=3" in err
    assert "nan" not in err  # no rate before there are two updates to measure it from


def test_tensorboard_without_its_package_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import tensorboardX now fails
    with pytest.raises(ImportError, match="tensorboard_dir .* needs the tensorboardX package"):
        edocs_jax.train(Config(**TINY, tensorboard_dir=str(tmp_path)))


def test_metrics_lines_are_json_with_null_for_non_finite():
    from edocs_jax.metrics import metrics_lines

    text = metrics_lines({"iteration": np.array([1, 2]), "best_reward": np.array([np.nan, 1.0]),
                          "lambdas": np.array([[0.0, 0.5], [0.5, 0.5]])})
    rows = [json.loads(line) for line in text.splitlines()]
    assert rows == [{"iteration": 1, "best_reward": None, "lambdas": [0.0, 0.5]},
                    {"iteration": 2, "best_reward": 1.0, "lambdas": [0.5, 0.5]}]


class Called(Exception):
    pass


@pytest.mark.parametrize("flags,resume", [([], False), (["--resume"], True), (["--auto-resume"], "auto")])
def test_the_command_line_resumes_and_streams_metrics(monkeypatch, tmp_path, flags, resume):
    from edocs_jax import api, cli

    seen = {}

    def fake_train(config, env=None, resume=False, **options):
        seen.update(config=config, resume=resume)
        raise Called

    monkeypatch.setattr(api, "train", fake_train)
    if resume:  # --resume needs a checkpoint to find; a fresh run, an empty folder
        monkeypatch.setattr(checkpoint, "steps", lambda folder: [10])
    with pytest.raises(Called):
        cli.main(["--results-dir", str(tmp_path), "--num-generations", "100", *flags])
    out = Path(seen["config"].metrics_path).parent
    assert out.parent == tmp_path and out.name.startswith("point_maze_edocs_seed0-")
    assert seen["resume"] == resume
    assert seen["config"].metrics_path == str(out / "metrics.jsonl")
    assert seen["config"].checkpoint_dir == str(out / "checkpoints")  # every run can be resumed


# -- train_seeds: checkpoints of the stacked run ------------------------------------------------

SEEDS = (0, 3)


@pytest.fixture(scope="module")
def seeds_reference():
    from edocs_jax.api import train_seeds

    return train_seeds(Config(**TINY), SEEDS, env=ENV)


def test_train_seeds_resumes_bit_for_bit_from_its_checkpoint(seeds_reference, tmp_path):
    from edocs_jax.api import train_seeds

    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=4, checkpoint_keep=5)
    full = train_seeds(config, SEEDS, env=ENV)
    assert full.resumed_from is None and checkpoint.steps(config.checkpoint_dir) == [4, 8]
    assert_same_run(seeds_reference, full)  # saving changes nothing
    assert full.metrics["best_reward"].shape == (len(SEEDS), ITERATIONS)
    # As if the run had been killed after its checkpoint of iteration 4.
    shutil.rmtree(tmp_path / "ck" / "8")
    resumed = train_seeds(config, SEEDS, env=ENV, resume=True)
    assert resumed.resumed_from == 4 and "warm_up_s" not in resumed.timings
    assert_same_run(seeds_reference, resumed)
    assert checkpoint.steps(config.checkpoint_dir) == [4, 8]
    assert resumed.run(1).resumed_from == 4
    np.testing.assert_array_equal(resumed.run(1).metrics["best_reward"], seeds_reference.metrics["best_reward"][1])


def test_train_seeds_refuses_other_seeds_a_full_folder_and_a_single_run_checkpoint(tmp_path):
    from edocs_jax.api import train_seeds

    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=4)
    train_seeds(config, SEEDS, env=ENV)
    with pytest.raises(CheckpointError, match=r"seeds: \[0, 3\] in the checkpoint, \[0, 1\] now"):
        train_seeds(config, (0, 1), env=ENV, resume=True)
    with pytest.raises(CheckpointError, match="already holds checkpoints"):
        train_seeds(config, SEEDS, env=ENV)
    with pytest.raises(ValueError, match="resume needs Config.checkpoint_dir"):
        train_seeds(Config(**TINY), SEEDS, env=ENV, resume=True)
    single = Config(**TINY, checkpoint_dir=str(tmp_path / "single"), checkpoint_every=4)
    run(single)
    with pytest.raises(CheckpointError, match="seeds"):
        train_seeds(single, SEEDS, env=ENV, resume=True)


# -- checkpoints of the earlier formats -------------------------------------------------------


def as_format_1(folder: Path, step: int, abstract_state) -> None:
    """Rewrites the checkpoint of ``step`` in ``folder`` in format 1: the state a flat dict of
    ``leaf_<i>`` in the order of ``jax.tree.leaves``, zero-size arrays left out."""
    import orbax.checkpoint as ocp

    store = checkpoint.Checkpointer(folder)
    meta = store.read_meta(step)
    rows = {k: jax.ShapeDtypeStruct(tuple(v["shape"][1:]), v["dtype"]) for k, v in meta["metrics"].items()}
    restored = store.restore(abstract_state, rows, step, meta)
    store.close()
    flat = {f"leaf_{i:05d}": array for i, array in enumerate(leaves(restored.state)) if array.size}
    history = {k: v for k, v in restored.metrics.items() if v.size}
    shutil.rmtree(folder / str(step))
    manager = ocp.CheckpointManager(folder, options=ocp.CheckpointManagerOptions(enable_async_checkpointing=False))
    manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(flat), history=ocp.args.StandardSave(
        history), meta=ocp.args.JsonSave({**meta, "format": 1})))
    manager.wait_until_finished()
    manager.close()


def test_a_checkpoint_of_format_1_resumes_bit_for_bit(reference, interrupted, tmp_path):
    """Format 1, the state as a flat dict of ``leaf_<i>`` (the partial paper runs that
    experiments/paper.py packs in results/paper/partial.tgz), is read by
    ``checkpoint_legacy.read_flat_state``: the run resumes as from the current format."""
    config = copy_of(interrupted, tmp_path)
    as_format_1(tmp_path / "ck", 4, jax.eval_shape(lambda s: s, reference.state))
    assert json.loads((tmp_path / "ck" / "4" / "meta" / "metadata").read_text())["format"] == 1
    assert "leaf_00000" in (tmp_path / "ck" / "4" / "state" / "_METADATA").read_text()
    resumed = run(config, resume=True)
    assert resumed.resumed_from == 4
    assert_same_run(reference, resumed)


@pytest.mark.slow
@pytest.mark.parametrize("algo,optimizer", [(a, "openai_es") for a in sorted(edocs_jax.ALGORITHMS)] + [
    ("edocs", "SNES"), ("vanilla_es", "CMA-ES")])
def test_every_algorithms_state_round_trips_through_a_checkpoint(algo, optimizer, tmp_path):
    """Every algorithm's own state (populations, optimiser states, grids, novelty logs), and an
    evosax strategy's, is a pytree that orbax saves and restores bit for bit."""
    if optimizer != "openai_es":
        pytest.importorskip("evosax")
    config = Config(**{**TINY, "num_generations": 30}, algo=algo, optimizer=optimizer,
                    checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=2)
    result = run(config)
    store = checkpoint.Checkpointer(config.checkpoint_dir)
    try:
        saved = store.read_meta(store.steps()[-1])["signature"]
        step, meta = store.check(saved, checkpoint.key_impl(result.state))
        rows = {k: jax.ShapeDtypeStruct(v.shape[1:], v.dtype) for k, v in result.metrics.items()}
        restored = store.restore(jax.eval_shape(lambda s: s, result.state), rows, step, meta)
    finally:
        store.close()
    assert saved["config"]["algo"] == algo and step == len(result.metrics["best_reward"])
    for x, y in zip(leaves(result.state), leaves(restored.state), strict=True):
        np.testing.assert_array_equal(x, y)
    for name, rows in result.metrics.items():
        np.testing.assert_array_equal(restored.metrics[name], rows, err_msg=name)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_checkpoint_of_the_older_metric_names_resumes_under_the_new_ones(reference, tmp_path, monkeypatch):
    """A checkpoint of the earlier metric names (the archive's extreme of a score x as
    ``best_x``; none of ``checkpoint.ADDED_METRICS``) resumes under the current ones:
    ``archive_<r>_x`` from its ``best_x`` rows, ``best_policy_x`` and the added metrics NaN
    (the labels -1) up to its iteration, the run's own from there."""
    from edocs_jax import loop

    scores_now, metrics_now = loop.task_scores, loop.iteration_metrics

    def older_scores(archive, eval_metrics):  # the archive's extremes under the earlier names
        scores = scores_now(archive, eval_metrics)
        return {metric.legacy_name: scores[metric.archive_name] for metric in eval_metrics}

    def older_metrics(*args):  # without coverage, qd_score, reached_goal and cluster_labels
        return {k: v for k, v in metrics_now(*args).items() if k not in checkpoint.ADDED_METRICS}

    config = Config(**TINY, checkpoint_dir=str(tmp_path / "ck"), checkpoint_every=4)
    with monkeypatch.context() as patch:
        patch.setattr(loop, "task_scores", older_scores)
        patch.setattr(loop, "iteration_metrics", older_metrics)
        with pytest.raises(Interrupted):
            run(config, progress=stop_at(6))
    assert checkpoint.steps(config.checkpoint_dir) == [4]
    history = checkpoint.Checkpointer(config.checkpoint_dir).read_history()
    assert "archive_any_past_wall" in history and "best_policy_past_wall" not in history
    assert not checkpoint.ADDED_METRICS & set(history)
    added = checkpoint.ADDED_METRICS & set(reference.metrics)
    assert added == {"coverage", "qd_score", "reached_goal", "cluster_labels"}  # the maze has them all
    resumed = run(config, resume=True)
    for x, y in zip(leaves(reference.archive), leaves(resumed.archive), strict=True):
        np.testing.assert_array_equal(x, y)
    assert resumed.metrics.keys() == reference.metrics.keys()
    for name, rows in reference.metrics.items():
        if name.startswith("best_policy_") or name in added:
            missing = resumed.metrics[name][:4]
            assert (missing == -1).all() if name == "cluster_labels" else np.isnan(missing).all(), name
            np.testing.assert_array_equal(resumed.metrics[name][4:], rows[4:], err_msg=name)
        else:
            np.testing.assert_array_equal(resumed.metrics[name], rows, err_msg=name)
