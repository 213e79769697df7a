"""The paper's environments (§4) on Brax/MJX: contract, physics, rewards and behaviours.

MJX programs compile in 10-40 s each on a laptop CPU, so the default suite compiles two:
an AntWall run (random rollouts, plus bodies shoved at the wall) and a short
HalfCheetahFwdBwd run; every env's contract is checked by shape inference only. The
physics runs of the other envs, their backends, the action characterization on Hopper
and the replays are marked ``slow`` (``pytest -m slow``).
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax import Config, envs
from edocs_jax.envs.base import BEHAVIORS
from edocs_jax.policy import ObsStats, make_policy
from edocs_jax.presets import PAPER_TASKS, tasks
from edocs_jax.rollout import run_episodes

ROOT = Path(__file__).resolve().parents[2]

PAPER_ENVS = (
    "antwall",
    "halfcheetah_fwdbwd",
    "halfcheetah_fwd",
    "halfcheetah_bwd",
    "ant_fwdbwd",
    "ant_fwd",
    "ant_bwd",
    "hopper",
    "walker2d",
    "ant",
    "humanoid",
)
STEPS = 40  # steps of every short run
RANDOM_ROWS = 2  # rows of random actions from env.reset in every run
FAST_RUNS = ("antwall",)  # the physics run of the default suite; CI runs HalfCheetahFwdBwd's too (.ci/run)

# AntWall shoves: (x, y, vx) of a torso dropped from z = 1.5 m, legs limp (zero actions).
SHOVES = ((2.5, 0.0, 10.0), (2.5, 1.0, 10.0), (2.5, -1.0, 10.0), (2.5, 1.7, 10.0), (2.5, 4.0, 10.0))


def slow_unless(name: str, fast: tuple[str, ...] = FAST_RUNS):
    return pytest.param(name, marks=() if name in fast else pytest.mark.slow)


@functools.cache
def make(name: str):
    return envs.make(name)


@functools.cache
def contract(name: str) -> tuple[int, int, int]:
    return envs.check_contract(make(name))


@functools.cache
def run(name: str) -> dict[str, np.ndarray]:
    """A short run of ``name``: ``RANDOM_ROWS`` rows of uniform random actions from
    ``env.reset``, and for AntWall also the :data:`SHOVES` (zero actions).

    Rows run one by one through one unbatched program per env (reset, or AntWall's
    ``reset_to``, then a scan of steps), which compiles in about half the time of a
    vmapped one on CPU.
    """
    env = make(name)
    shoves = SHOVES if name == "antwall" else ()
    rows = RANDOM_ROWS + len(shoves)
    actions = jax.random.uniform(jax.random.key(1), (RANDOM_ROWS, STEPS, env.action_size), minval=-1, maxval=1)
    actions = jnp.concatenate([actions, jnp.zeros((len(shoves), STEPS, env.action_size))])

    def simulate(key, shove, use_shove, actions):
        start = env.reset(key)
        if shoves:  # AntWall: a torso dropped from 1.5 m at (x, y), moving at vx
            x, y, vx = shove
            q = env.sys.init_q.at[0].set(x).at[1].set(y).at[2].set(1.5)
            shoved = env.reset_to(q, jnp.zeros(env.sys.qd_size()).at[0].set(vx))
            start = jax.tree.map(lambda a, b: jnp.where(use_shove, a, b), shoved, start)

        def step(state, action):
            nxt = env.step(state, action)
            return nxt, (
                nxt.obs,
                nxt.reward,
                nxt.done,
                nxt.info["descriptor"],
                nxt.metrics,
                nxt.pipeline_state.x.pos[0],
            )

        _, trajectory = jax.lax.scan(step, start, actions)
        return (start.obs, start.info["descriptor"], start.pipeline_state.x.pos[0]), trajectory

    simulate = jax.jit(simulate)
    keys = jax.random.split(jax.random.key(0), rows)
    starts = [(0.0, 0.0, 0.0)] * RANDOM_ROWS + list(shoves)
    outs = [
        jax.device_get(simulate(keys[i], jnp.asarray(starts[i]), i >= RANDOM_ROWS, actions[i])) for i in range(rows)
    ]
    stack = lambda *x: np.stack(x)  # noqa: E731 - rows -> (B, ...)
    (obs0, descriptor0, torso0), (obs, reward, done, descriptor, metrics, torso) = jax.tree.map(stack, *outs)
    return {
        "obs0": obs0,
        "descriptor0": descriptor0,
        "torso0": torso0,
        "obs": obs,
        "reward": reward,
        "done": done,
        "descriptor": descriptor,
        "torso": torso,  # (B, T, 3) torso position after each step
        "actions": np.asarray(actions),
        "metrics": metrics,
        "dt": float(env.dt),
    }


# -- registry and contract (shape inference only: no compile) --------------------------------


def test_every_paper_env_is_registered():
    assert set(PAPER_ENVS) <= set(envs.names())
    with pytest.raises(ValueError, match="known envs: .*antwall"):
        envs.make("antwal")


# The single-direction tasks are their FwdBwd task with another reward: slow, to keep the
# default suite within a minute of CPU.
SAME_AS_FWDBWD = ("halfcheetah_fwd", "halfcheetah_bwd", "ant_fwd", "ant_bwd")


@pytest.mark.parametrize("name", [slow_unless(n, tuple(set(PAPER_ENVS) - set(SAME_AS_FWDBWD))) for n in PAPER_ENVS])
def test_contract_and_task_facts(name):
    env = make(name)
    obs_size, action_size, descriptor_size = contract(name)
    assert obs_size > 0 and action_size > 0 and descriptor_size == 2  # the torso's (x, y)
    spec = envs.task_spec(env)
    assert spec.episode_length == (400 if name == "antwall" else 1000)
    assert spec.behavior == ("action" if name in ("hopper", "walker2d", "ant", "humanoid") else "final_state")
    assert spec.behavior in BEHAVIORS
    assert spec.insert_threshold > 0
    low, high = spec.descriptor_bounds
    assert len(low) == len(high) == descriptor_size and all(a < b for a, b in zip(low, high, strict=True))
    assert env.backend == "mjx"
    if "fwd" in name or "bwd" in name:
        assert [(m.name, m.key, m.episode, m.archive) for m in spec.eval_metrics] == [
            ("fwd", "fwd", "sum", "max"),
            ("bwd", "bwd", "sum", "max"),
        ]
    if name == "antwall":
        assert {m.name: m.archive for m in spec.eval_metrics} == {"goal_distance": "min", "past_wall": "any"}
        assert callable(env.draw)


def test_action_threshold_is_005_rms_per_action():
    from edocs_jax.envs.locomotion import action_threshold

    env = make("hopper")
    assert envs.task_spec(env).insert_threshold == pytest.approx(0.05 * np.sqrt(20 * env.action_size))
    assert action_threshold(6) == pytest.approx(0.05 * np.sqrt(120))


def test_unknown_backend_and_behavior_are_rejected():
    with pytest.raises(ValueError, match="supports: mjx, generalized, positional, spring"):
        envs.make("hopper", backend="warp")
    with pytest.raises(ValueError, match="supports"):
        envs.make("antwall", backend="nope")
    with pytest.raises(ValueError, match="behavior"):
        envs.make("ant", behavior="final")
    assert envs.task_spec(envs.make("walker2d", behavior="final_state")).behavior == "final_state"


@pytest.mark.slow
@pytest.mark.parametrize("backend", ("generalized", "positional", "spring"))
@pytest.mark.parametrize("name", PAPER_ENVS)
def test_other_backends_keep_the_contract(name, backend):
    env = envs.make(name, backend=backend)
    assert env.backend == backend
    assert envs.check_contract(env)[2] == 2


# -- reset and step ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", [slow_unless(n) for n in PAPER_ENVS])
def test_reset_and_step_are_finite(name):
    out = run(name)
    obs_size, action_size, _ = contract(name)
    rows = out["reward"].shape[0]
    assert out["obs0"].shape == (rows, obs_size) and out["obs"].shape == (rows, STEPS, obs_size)
    assert out["descriptor"].shape == (rows, STEPS, 2) and out["reward"].shape == (rows, STEPS)
    for key in ("obs0", "descriptor0", "obs", "reward", "descriptor"):
        assert np.all(np.isfinite(out[key])), key
    # The descriptor is the torso's (x, y), after reset and after every step.
    np.testing.assert_allclose(out["descriptor0"], out["torso0"][:, :2], atol=1e-6)
    np.testing.assert_allclose(out["descriptor"], out["torso"][..., :2], atol=1e-6)
    # Random actions move the torso.
    assert np.all(np.abs(out["descriptor"][:RANDOM_ROWS, -1] - out["descriptor0"][:RANDOM_ROWS]).sum(-1) > 1e-3)


# -- AntWall (§4.1) ---------------------------------------------------------------------------


def test_antwall_wall_blocks_the_ant():
    out = run("antwall")
    x = out["torso"][RANDOM_ROWS:, :, 0]  # (shoves, T)
    inside_u, into_arm, beside = x[:3], x[3], x[4]
    # Inside the U, a torso shoved at 10 m/s stops before the back wall's near face (x = 4.7)...
    assert np.all(inside_u.max(1) < 4.7), inside_u.max(1)
    # ...and one shoved at an arm stops before the arm's near face (x = 4.0)...
    assert into_arm.max() < 4.0, into_arm.max()
    # ...while the same shove beside the U carries it past the wall's far face (x = 5.3).
    assert beside.max() > 5.3, beside.max()
    past = out["metrics"]["past_wall"][RANDOM_ROWS:, -1]
    np.testing.assert_array_equal(past, [0, 0, 0, 0, 1])


def test_antwall_reward_is_minus_goal_distance_minus_control_cost():
    out = run("antwall")
    xy, actions = out["descriptor"], out["actions"]
    distance = np.linalg.norm(np.array([15.0, 0.0]) - xy, axis=-1)
    expected = -distance - 0.5 * np.sum(actions**2, -1)
    np.testing.assert_allclose(out["reward"], expected, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(out["metrics"]["goal_distance"], distance, rtol=1e-5, atol=1e-5)
    assert not out["done"].any()  # AntWall never ends early
    # The position is observed (q, which leads Brax's body transforms by one physics substep).
    np.testing.assert_allclose(out["obs"][:RANDOM_ROWS, :, :2], xy[:RANDOM_ROWS], atol=0.05)


def test_antwall_draw():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    make("antwall").draw(ax)
    assert len(ax.patches) == 3 and ax.get_xlim() == (-10.0, 20.0)
    plt.close(fig)


# -- FwdBwd (§4.2) ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", [slow_unless(n) for n in PAPER_ENVS if "fwd" in n or "bwd" in n])
def test_directional_rewards(name):
    out = run(name)
    robot, direction = name.rsplit("_", 1)
    x = np.concatenate([out["torso0"][:, None, 0], out["torso"][..., 0]], 1)
    speed = np.diff(x, axis=1) / out["dt"]  # v_x of every step, from the torso's positions
    ctrl = (0.1 if robot == "halfcheetah" else 0.5) * np.sum(out["actions"] ** 2, -1)
    survive = 0.0 if robot == "halfcheetah" else 1.0  # Brax's Ant keeps its survival bonus
    live = np.cumsum(out["done"], 1) - out["done"] == 0  # up to the first done step
    fwd, bwd = out["metrics"]["fwd"], out["metrics"]["bwd"]
    np.testing.assert_allclose(fwd[live], (speed + survive - ctrl)[live], rtol=1e-4, atol=2e-3)
    np.testing.assert_allclose(bwd[live], (-speed + survive - ctrl)[live], rtol=1e-4, atol=2e-3)
    reward = out["reward"]
    if direction == "fwdbwd":
        # The bimodal reward is the larger of the two test rewards: |v_x| minus the control cost.
        np.testing.assert_allclose(reward, np.maximum(fwd, bwd), rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(reward[live], (np.abs(speed) + survive - ctrl)[live], rtol=1e-4, atol=2e-3)
    else:
        np.testing.assert_allclose(reward, out["metrics"][direction], rtol=1e-6, atol=1e-5)
    assert np.abs(speed).max() > 0.01  # random actions move it, so the check is not vacuous


# -- action-based behaviour (§4.3) ------------------------------------------------------------


@pytest.mark.parametrize("name", ["point_maze", pytest.param("hopper", marks=pytest.mark.slow)])
def test_action_descriptor_is_deterministic_for_a_fixed_policy(name):
    env = make(name)
    obs_size, action_size, _ = contract(name)
    policy = make_policy(obs_size, action_size, (8,))
    params = jax.vmap(policy.init_flat)(jax.random.split(jax.random.key(0), 2))
    params = jnp.concatenate([params, params])  # policies 0, 1, 0, 1
    stats = ObsStats.create(obs_size)
    states = jax.random.normal(jax.random.key(1), (20, obs_size))

    @jax.jit
    def episodes(keys):
        return run_episodes(env, policy, params, stats, keys, 5, (), "action", states)

    first = jax.device_get(episodes(jax.random.split(jax.random.key(2), 4)))
    second = jax.device_get(episodes(jax.random.split(jax.random.key(3), 4)))
    assert first.descriptors.shape == (4, 20 * action_size)
    # The same policy has the same behaviour whatever its episodes did...
    np.testing.assert_array_equal(first.descriptors, second.descriptors)
    np.testing.assert_array_equal(first.descriptors[:2], first.descriptors[2:])
    # §4.3: the policy's actions on the S states, state after state, one policy at a time.
    for row, flat in zip(first.descriptors, params):
        actions = [np.asarray(policy.act(flat, state, stats)) for state in states]
        np.testing.assert_allclose(row, np.concatenate(actions), atol=1e-6)
    # ...and different policies behave differently.
    assert np.linalg.norm(first.descriptors[0] - first.descriptors[1]) > 0.1
    assert np.all(np.isfinite(first.returns)) and not first.nonfinite.any()
    assert np.all(np.isfinite(first.samples)) and first.samples.shape == (4, obs_size)
    assert np.all(np.abs(first.descriptors) <= 1.0)  # tanh actions


# -- presets (Tables 3 and 4) -----------------------------------------------------------------


def test_paper_presets():
    expected = {  # l, T', sigma, eta (Tables 3-4)
        "antwall": (20, 10, 0.025, 0.015),
        "halfcheetah_fwdbwd": (100, 5, 0.03, 0.02),
        "ant_fwdbwd": (100, 10, 0.025, 0.015),
        "hopper": (30, 5, 0.025, 0.02),
        "walker2d": (30, 5, 0.025, 0.03),
        "ant": (30, 10, 0.025, 0.015),
        "humanoid": (20, 10, 0.0075, 0.02),
    }
    assert set(PAPER_TASKS) == set(expected) and set(PAPER_ENVS) == set(tasks())
    for name, (l, t_prime, sigma, eta) in expected.items():
        config = Config.paper(name)
        assert (config.archive_size, config.generations_per_iteration, config.sigma, config.learning_rate) == (
            l,
            t_prime,
            sigma,
            eta,
        )
        assert (config.num_selected, config.candidates_per_cluster, config.num_generations) == (5, 2, 3000)
        assert (config.num_pairs, config.novelty_k, config.lambda_arms) == (100, 10, (0.0, 0.5))
        assert config.episode_length == (400 if name == "antwall" else 1000)
        assert config.behavior == make(name).behavior
        assert config.insert_threshold is None  # the env's own
    assert Config.paper("ant_bwd").sigma == Config.paper("ant_fwdbwd").sigma
    assert Config.paper("hopper", seed=2016, algo="vanilla_es").seed == 2016


def test_paper_preset_errors():
    with pytest.raises(ValueError, match="presets exist for: .*antwall"):
        Config.paper("point_maze")
    with pytest.raises(ValueError, match="unknown Config field"):
        Config.paper("antwall", sigmaa=0.1)
    with pytest.raises(ValueError, match="insert_threshold"):
        Config.paper("hopper", behavior="final_state")
    assert Config.paper("hopper", behavior="final_state", insert_threshold=0.5).behavior == "final_state"
    with pytest.raises(ValueError, match="Config.sigma"):
        Config.paper("antwall", sigma=-1.0)


# -- replays ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_save_replays(tmp_path):
    from types import SimpleNamespace

    from edocs_jax.containers import archive as archive_lib
    from edocs_jax.replay import best_slots, save_replays

    config = Config.paper("antwall", episode_length=5, num_pairs=2)
    env = make("antwall")
    obs_size, action_size, _ = envs.check_contract(env)
    policy = make_policy(obs_size, action_size, config.hidden_sizes)
    params = jax.vmap(policy.init_flat)(jax.random.split(jax.random.key(0), 3))
    archive = archive_lib.init(config.archive_size, policy.num_params, 2)
    archive, _ = archive_lib.insert_many(
        archive, params, jnp.array([1.0, 3.0, 2.0]), jnp.array([[0.0, 0], [1, 0], [2, 0]]), jnp.zeros((3, 0)), 0.5
    )
    result = SimpleNamespace(config=config, archive=archive, state=SimpleNamespace(obs_stats=ObsStats.create(obs_size)))
    assert list(best_slots(archive, 5)) == [1, 2, 0]
    paths = save_replays(result, env, k=2, directory=tmp_path)
    assert [p.name for p in paths] == ["antwall_rank0_slot1.html", "antwall_rank1_slot2.html"]
    assert all(p.stat().st_size > 1000 and "<html" in p.read_text().lower() for p in paths)


QUIET_SCRIPT = """
import edocs_jax
import brax.envs  # a user writing an env of their own, after importing edocs_jax
import mujoco
from mujoco import mjx
edocs_jax.envs.make("halfcheetah_fwdbwd")  # Brax's asset: a deprecated compiler attribute
# The user's own model, with a MuJoCo warning of its own: a Python warning, no log file.
mujoco.MjModel.from_xml_string('<mujoco><compiler settotalmass="3"/><worldbody><body><freejoint/>'
                               '<geom size=".1"/></body></worldbody></mujoco>')
"""


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory):
    """The script above, in a fresh process in an empty working folder."""
    cwd = tmp_path_factory.mktemp("cwd")
    environment = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    environment.pop(envs.quiet.WARP_ENV_VAR, None)
    done = subprocess.run([sys.executable, "-c", QUIET_SCRIPT], capture_output=True, text=True, env=environment,
                          cwd=cwd)
    assert done.returncode == 0, done.stderr
    return done, cwd


def test_importing_edocs_jax_first_keeps_mujocos_warp_lines_quiet_for_brax_and_mjx(quiet_run):
    done, _ = quiet_run
    assert "Failed to import" not in done.stdout + done.stderr


def test_mujoco_warnings_are_python_warnings_and_no_log_file_is_written(quiet_run):
    done, cwd = quiet_run
    assert list(cwd.iterdir()) == []  # no MUJOCO_LOG.TXT in the working folder
    assert "WARNING" not in done.stdout
    # Brax's own asset's deprecation is silenced; the user's model's warning is shown, once.
    assert done.stderr.count("MujocoWarning: MuJoCo: compiler attribute 'settotalmass' is deprecated") == 1
