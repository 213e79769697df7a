"""End to end on the tiny tasks: EDO-CS against Vanilla ES on the deceptive maze,
reproducibility, and the env contract."""

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import edocs_jax
from edocs_jax import Config, envs
from tests.result_script import run_result_script

ROOT = Path(__file__).resolve().parents[2]

TINY = dict(num_generations=60, generations_per_iteration=5, num_pairs=8, archive_size=8, novelty_k=3,
            num_selected=3, episode_length=20, hidden_sizes=(8,), log_every=2, quiet=True)


def test_train_returns_the_documented_result():
    config = Config(**TINY)
    result = edocs_jax.train(config)
    iterations = config.num_generations // (config.generations_per_iteration * config.num_selected)
    archive = result.archive
    assert archive.params.shape[0] == config.archive_size
    assert archive.rewards.shape == (config.archive_size,)
    assert archive.descriptors.shape == (config.archive_size, 2)
    assert archive.valid.dtype == bool and archive.order.shape == (config.archive_size,)
    m = result.metrics
    for name in ("best_reward", "mean_reward", "archive_size", "env_steps"):
        assert m[name].shape == (iterations,), name
        assert np.all(np.isfinite(m[name])), name
    assert m["lambdas"].shape == (iterations, 3) and m["selected"].shape == (iterations, 3)
    assert set(np.unique(m["lambdas"])) <= {0.0, 0.5}
    assert np.all(np.diff(m["env_steps"]) > 0)
    # The paper evicts the oldest policy, even the best, so best_reward may fall; it is
    # always the best of the archive as it stands.
    assert m["best_reward"][-1] == pytest.approx(archive.rewards[archive.valid].max())
    assert m["archive_size"][-1] == archive.valid.sum()
    assert int(result.state.iteration) == iterations
    # The task's scores, over the whole archive and of its best-reward policy, from the final
    # archive by NumPy (extras' columns follow the env's eval_metrics).
    names = [metric.name for metric in envs.task_spec(envs.make("point_maze")).eval_metrics]
    assert names == ["goal_distance", "reached_goal", "past_wall"]
    extras = np.asarray(archive.extras)[archive.valid]
    best = np.argmax(np.asarray(archive.rewards)[archive.valid])
    assert m["archive_min_goal_distance"][-1] == pytest.approx(extras[:, 0].min())
    assert m["archive_any_reached_goal"][-1] == extras[:, 1].max()
    assert m["archive_any_past_wall"][-1] == extras[:, 2].max()
    for i, name in enumerate(names):
        assert m[f"best_policy_{name}"][-1] == pytest.approx(extras[best, i]), name
    # No point-maze episode ends early, so the live steps the rollouts counted are whole
    # episodes: the episodes reported are those counted, and the nominal steps equal the live ones.
    np.testing.assert_array_equal(m["episodes"] * config.episode_length, m["env_steps"])
    np.testing.assert_array_equal(m["nominal_env_steps"], m["env_steps"])
    # A short summary, not the arrays.
    assert repr(result) == (
        f"TrainResult(algo='edocs', env='point_maze', seed=0, iterations={iterations} of {iterations}, "
        f"best_reward={float(archive.rewards[archive.valid].max()):.4g}, archive={int(archive.valid.sum())} of 8 "
        "slots filled, not saved (edocs_jax.report.write_results saves it))"
    )
    # README's roll-out of the best policy: one episode from another reset key ends near the
    # behaviour the archive holds for it (the point maze's start moves a little with the key).
    from edocs_jax.program import build
    from edocs_jax.rollout import run_episodes

    ctx, _ = build(result.config)
    episode = run_episodes(ctx.env, ctx.policy, result.best_params[None], result.state.obs_stats,
                           jax.random.split(jax.random.key(0), 1), ctx.config.episode_length)
    slot = int(np.argmax(np.where(archive.valid, archive.rewards, -np.inf)))
    np.testing.assert_array_equal(result.best_params, archive.params[slot])
    distance = np.linalg.norm(np.asarray(episode.descriptors[0]) - archive.descriptors[slot])
    assert distance < result.config.insert_threshold


class EndsAtStep:
    """four_peaks whose every episode ends at step ``stop`` (``done`` set on that step),
    so each episode runs exactly ``stop`` live steps, whatever the policy."""

    def __init__(self, stop):
        self.inner, self.stop = envs.make("four_peaks"), stop

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, key):
        state = self.inner.reset(key)
        return state.replace(info={**state.info, "t": jnp.zeros((), jnp.int32)})

    def step(self, state, action):
        nxt = self.inner.step(state, action)
        t = state.info["t"] + 1
        return nxt.replace(done=(t >= self.stop).astype(nxt.done.dtype), info={**nxt.info, "t": t})


def test_env_steps_are_the_live_steps_actually_run():
    """T' = 2, K = 2, 3 iterations, episodes of 7 live steps out of 10: the warm-up's l·e
    evaluation episodes, then per iteration K·T'·2n perturbation and K·e evaluation episodes,
    each of 7 steps, counted by hand."""
    stop, length = 7, 10
    config = Config(algo="edocs", env="four_peaks", num_selected=2, generations_per_iteration=2,
                    num_generations=12, num_pairs=3, eval_episodes=2, archive_size=4, novelty_k=2,
                    episode_length=length, hidden_sizes=(4,), log_every=3, quiet=True)
    env = EndsAtStep(stop)
    result = edocs_jax.train(config, env=env)
    m = result.metrics
    # Every episode runs 7 live steps, so the live steps count the episodes run: 8 in the
    # warm-up (l = 4 policies, e = 2 each), then 28 an iteration (2·2·6 + 2·2).
    counted = m["env_steps"] / stop
    np.testing.assert_array_equal(counted, [36, 64, 92])
    np.testing.assert_array_equal(m["episodes"], counted)
    np.testing.assert_array_equal(m["nominal_env_steps"], counted * length)


def test_iterations_not_a_multiple_of_the_chunk_are_run_exactly():
    config = Config(**{**TINY, "num_generations": 105, "log_every": 3})  # 7 iterations, chunks of 3
    result = edocs_jax.train(config)
    assert len(result.metrics["best_reward"]) == 7
    np.testing.assert_array_equal(result.metrics["iteration"], np.arange(1, 8))


def test_a_seeds_iterations_do_not_depend_on_the_chunking_or_the_run_length():
    """Seed 3's first four iterations, run in chunks of 2 (a run of 4 iterations) and in
    chunks of 3 (a run of 7), are the same bit for bit; seed 4's differ."""
    four = edocs_jax.train(Config(**TINY, seed=3))
    seven = edocs_jax.train(Config(**{**TINY, "num_generations": 105, "log_every": 3}, seed=3))
    other = edocs_jax.train(Config(**TINY, seed=4))
    for key in ("best_reward", "mean_reward", "offspring_rewards", "selected", "lambdas", "env_steps"):
        np.testing.assert_array_equal(four.metrics[key], seven.metrics[key][:4], err_msg=key)
    assert not np.array_equal(four.metrics["offspring_rewards"], other.metrics["offspring_rewards"])
    assert not np.array_equal(np.asarray(four.archive.params), np.asarray(other.archive.params))


def test_vanilla_es_reproduces_one_policy_for_k_times_the_iterations():
    config = Config(**TINY, algo="vanilla_es")
    result = edocs_jax.train(config)
    assert len(result.metrics["best_reward"]) == 3 * 4  # K x (T / T')
    assert result.metrics["lambdas"].shape == (12, 1) and np.all(result.metrics["lambdas"] == 0)
    edocs = edocs_jax.train(Config(**TINY))
    # Sample-fair: the same environment steps, up to the evaluation episodes.
    ratio = result.metrics["env_steps"][-1] / edocs.metrics["env_steps"][-1]
    assert 0.95 < ratio < 1.05


def test_action_based_behavior_on_a_tiny_task():
    result = edocs_jax.train(Config(**TINY, behavior="action", behavior_states=4, insert_threshold=0.05))
    assert result.archive.descriptors.shape == (8, 4 * 2)
    assert np.all(np.abs(result.archive.descriptors[result.archive.valid]) <= 1.0)


def test_another_behavior_needs_its_own_insertion_threshold():
    # point_maze's threshold (0.1) is a distance between final positions, not actions.
    with pytest.raises(ValueError, match="Config.insert_threshold.*'final_state'"):
        edocs_jax.train(Config(**TINY, behavior="action"))


def test_a_user_env_object_replaces_the_named_one():
    env = envs.make("four_peaks")
    result = edocs_jax.train(Config(**TINY, env="my_label"), env=env)
    assert result.metrics["best_reward"][-1] > 0  # four_peaks rewards are positive
    assert result.config.env == "my_label"  # the user's own label is kept


class OwnMaze:
    """A user's env: point_maze's dynamics under another class, without task attributes."""

    def __init__(self):
        self.inner = envs.make("point_maze")
        self.action_size = 2

    def reset(self, key):
        return self.inner.reset(key)

    def step(self, state, action):
        return self.inner.step(state, action)


def test_runs_are_labelled_by_the_env_used_and_a_missing_threshold_is_not_guessed():
    from edocs_jax.program import resolve

    assert resolve(Config(), envs.make("four_peaks")).env == "four_peaks"  # not the default "point_maze"
    with pytest.raises(ValueError, match="Config.insert_threshold = None is invalid for this env") as error:
        resolve(Config(), OwnMaze())
    assert "behaviour distance" in str(error.value)
    bounded = OwnMaze()
    bounded.descriptor_bounds = ((-1.0, -1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="a twentieth of the env's smallest descriptor range, 0.1,"):
        resolve(Config(), bounded)
    config = resolve(Config(insert_threshold=0.1), OwnMaze())
    assert config.env == "own_maze" and config.insert_threshold == 0.1


def test_the_contract_never_reads_observation_size():
    """On MJX envs Brax computes observation_size with an un-jitted reset (tens of seconds on a CPU)."""

    class NoObservationSize(OwnMaze):
        @property
        def observation_size(self):
            raise AssertionError("observation_size was read")

    assert envs.check_contract(NoObservationSize()) == (2, 2, 2)


def test_the_archive_plot_names_what_the_env_draws():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name in ("point_maze", "antwall"):
        fig, ax = plt.subplots()
        envs.make(name).draw(ax)
        assert ax.get_legend_handles_labels()[1] == ["wall", "goal", "start"], name
        plt.close(fig)


def test_the_archive_plots_legend_lies_off_the_points_and_the_axes():
    import types

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import report

    # Points in every corner of the maze, where a legend inside the axes would cover some.
    corners = np.array([[x, y] for x in (-0.95, 0.0, 0.95) for y in (-0.95, 0.0, 0.95)], np.float32)
    archive = types.SimpleNamespace(valid=np.ones(9, bool), descriptors=corners, rewards=np.arange(9.0))
    fig = report.archive_figure(archive, envs.make("point_maze"))
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["wall", "goal", "start", "best policy"]
    box = legend.get_window_extent()
    assert not box.overlaps(ax.get_window_extent()) and not box.overlaps(ax.xaxis.label.get_window_extent())
    png = report.plot_archive(archive, envs.make("point_maze"))
    assert png.startswith(b"\x89PNG")
    plt.close("all")


def test_the_archive_plots_name_the_algorithm_and_share_the_tasks_colour_scale():
    import types

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import report

    run = types.SimpleNamespace(algo="vanilla_es", env="point_maze", seed=3)
    assert report._run_title(run) == "Vanilla ES on point_maze, seed 3"
    maze = envs.make("point_maze")
    assert maze.reward_scale == (-1.0, 1.0)
    # Two archives of different reward ranges: one colour scale, the task's.
    corners = np.array([[-1.0, -1.0], [1.0, 1.0], [0.7, 0.0]], np.float32)  # the square's corners, the goal
    scales = []
    for rewards in (np.array([0.1, 0.2, 0.3]), np.array([-0.9, 0.5, 0.97])):
        archive = types.SimpleNamespace(valid=np.ones(3, bool), descriptors=corners, rewards=rewards)
        fig = report.archive_figure(archive, maze)
        ax = fig.axes[0]
        points = ax.collections[-2]  # the archive's points; the last collection is the best policy's ring
        scales.append((points.norm.vmin, points.norm.vmax))
        # Markers at the square's bounds lie inside the axes, not on their edge.
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 < -1.05 and x1 > 1.05 and y0 < -1.05 and y1 > 1.05
        # The best policy is ringed (no fill), under the goal's star.
        ring = ax.collections[-1]
        assert ring.get_label() == "best policy" and len(ring.get_facecolor()) == 0
        np.testing.assert_allclose(ring.get_offsets(), corners[[int(np.argmax(rewards))]])
        goal = next(line for line in ax.get_lines() if line.get_label() == "goal")
        assert goal.get_zorder() > ring.get_zorder() > points.get_zorder()
        plt.close(fig)
    assert scales == [(-1.0, 1.0), (-1.0, 1.0)]
    # A task without a scale of its own: the range of every run drawn.
    assert (report.reward_norm(object(), [0.1, 0.2], [-0.5, np.nan]).vmin,
            report.reward_norm(object(), [0.1, 0.2], [-0.5, np.nan]).vmax) == (-0.5, 0.2)


def test_the_comparison_figure_sets_both_archives_side_by_side_on_one_scale():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import report

    runs = [("EDO-CS", np.array([[0.7, 0.0], [0.9, 0.3]]), np.array([0.97, 0.5])),
            ("Vanilla ES", np.array([[0.3, 0.0]]), np.array([0.6]))]
    four_peaks = envs.make("four_peaks")  # no reward_scale: the runs' range
    fig = report.comparison_figure(runs, four_peaks, "the point")
    maps = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in maps] == ["EDO-CS: 2 policies", "Vanilla ES: 1 policies"]
    from matplotlib.collections import PathCollection

    points = [c for ax in maps for c in ax.collections
              if isinstance(c, PathCollection) and c.get_label() != "best policy"]
    assert [len(c.get_offsets()) for c in points] == [2, 1]
    norms = {(c.norm.vmin, c.norm.vmax) for c in points}
    assert norms == {(0.5, 0.97)}
    assert len(fig.axes) == 3  # the two maps and one colour bar
    assert fig.get_suptitle() == "the point"
    assert report.figure_png(fig).startswith(b"\x89PNG")
    plt.close("all")


class NoDescriptor:
    """Breaks the contract: State.info has no descriptor."""

    action_size = 2

    def __init__(self):
        self.inner = envs.make("point_maze")

    def reset(self, key):
        state = self.inner.reset(key)
        return state.replace(info={})

    def step(self, state, action):
        return self.inner.step(state.replace(info={"descriptor": state.obs}), action).replace(info={})


class MatrixDescriptor(NoDescriptor):
    def reset(self, key):
        state = self.inner.reset(key)
        return state.replace(info={"descriptor": jnp.zeros((2, 2))})


@pytest.mark.parametrize("env,match", [(NoDescriptor(), "no 'descriptor'"), (MatrixDescriptor(), "shape"),
                                       (object(), "no callable reset")])
def test_env_breaking_the_contract_is_refused_with_the_contract(env, match):
    with pytest.raises(ValueError, match=match) as error:
        edocs_jax.train(Config(**TINY), env=env)
    assert "State.info['descriptor']" in str(error.value)


# The paper's §4.1 claim on the deceptive point maze: within the same budget of ES
# generations, EDO-CS gets past the trap in most of 8 seeds, Vanilla ES in few. A change in
# the last bits of any float (the number of seeds vmapped included) sends single runs
# elsewhere: at T = 1000 (in all, K = 5), EDO-CS escaped in 3 to 6 of 8 seeds depending on
# such bits, at T = 1500 in 7 of 8 under XLA's default CPU flags and under
# --xla_backend_optimization_level=1, but in 5 of 8 with the tests' fusion-emitter flag
# (three seeds stop 0.30 from the goal, at the edge of its 0.25 radius); Vanilla ES in 1 of 8
# throughout. So these two run under the user's flags. The two algorithms are two tests, so
# that two workers run them side by side.
MAZE_BUDGET = dict(num_generations=1500, num_pairs=50, log_every=10, quiet=True)
MAZE_SEEDS = list(range(8))


MAZE_RUN = """
import json, sys
from edocs_jax import Config
from edocs_jax.api import train_seeds
budget, seeds, algo = json.loads(sys.argv[1])
runs = train_seeds(Config(algo=algo, **budget), seeds)
print("RESULT " + json.dumps({"episodes": runs.metrics["episodes"][:, -1].tolist(),
                              "distance": runs.metrics["archive_min_goal_distance"][:, -1].tolist()}))
"""


def closest_goal_distances(algo: str, tmp_path: Path) -> np.ndarray:
    """Per seed, how far from the goal the archive's closest policy ends; checks the run's budget.

    Run as a user runs it: in a subprocess under the user's XLA flags, not the test session's
    compile-speed flags (tests/conftest.py says why)."""
    environment = {**os.environ, "XLA_FLAGS": os.environ.get("EDOCS_USER_XLA_FLAGS", ""),
                   "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    result = run_result_script(MAZE_RUN, [json.dumps([MAZE_BUDGET, MAZE_SEEDS, algo])], environment, tmp_path,
                               timeout=1200)
    # Sample-fair: every algorithm spends the same perturbation episodes (T · 2n), plus its
    # offspring's evaluation episodes (under 5 % more).
    perturbation_episodes = MAZE_BUDGET["num_generations"] * 2 * MAZE_BUDGET["num_pairs"]
    episodes = np.asarray(result["episodes"])
    assert np.all((episodes >= perturbation_episodes) & (episodes < 1.05 * perturbation_episodes)), episodes
    return np.asarray(result["distance"])


@pytest.mark.slow  # CI runs it (.ci/run)
def test_edocs_escapes_the_deceptive_maze_in_most_seeds(tmp_path):
    distance = closest_goal_distances("edocs", tmp_path)
    assert np.sum(distance < envs.make("point_maze").goal_radius) >= 6, distance


@pytest.mark.slow  # CI runs it (.ci/run)
def test_vanilla_es_stays_trapped_in_the_deceptive_maze_in_most_seeds(tmp_path):
    distance = closest_goal_distances("vanilla_es", tmp_path)
    assert np.sum(distance < envs.make("point_maze").goal_radius) <= 2, distance


def test_step_counter_is_exact_past_float32_and_int32_limits():
    from edocs_jax.state import add_steps, total_steps, zero_steps

    counter = zero_steps()
    for _ in range(3):  # 3 x (2^31 - 2^24 - 1) steps: beyond int32, and odd counts
        counter = add_steps(counter, jnp.asarray(2**31 - 2**24 - 1, jnp.int32))
    high, low = (int(x) for x in counter)
    assert high * 2**24 + low == 3 * (2**31 - 2**24 - 1)
    assert float(total_steps(counter)) == pytest.approx(3 * (2**31 - 2**24 - 1), rel=1e-7)


def test_a_chunk_traces_its_iteration_once(monkeypatch):
    """The skipped iterations' metric shapes come from the scan body's own trace: tracing an
    MJX iteration is most of the time before compiling, so a second trace would double it."""
    from edocs_jax import program
    from edocs_jax.loop import warm_up

    traced, iteration = [], program.iteration

    def counting(ctx, algorithm, state):
        traced.append(1)
        return iteration(ctx, algorithm, state)

    ctx, algorithm = program.build(Config(**{**TINY, "log_every": 3}))
    monkeypatch.setattr(program, "iteration", counting)
    state = jax.eval_shape(lambda key: warm_up(ctx, algorithm, key), jax.random.key(0))
    _, metrics = jax.eval_shape(program.make_chunk(ctx, algorithm), state)
    assert len(traced) == 1
    assert metrics["best_reward"].shape == (3,)  # one row per iteration of the chunk
