"""The MJX-Warp backend (edocs_jax.envs.warp): how it is chosen, sized and refused, on the CPU.

The Warp rollout itself is measured on the GPU (experiments/bench/bench_warp.py, whose agreement
figures are in BENCHMARKS.md); the slow test here checks it against MJX-JAX on the CPU,
where MuJoCo-Warp also runs, when warp-lang is installed."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import edocs_jax
from edocs_jax import Config, envs
from edocs_jax.envs import warp
from edocs_jax.program import make_env


def test_missing_warp_lang_is_a_clear_error_naming_the_extra(monkeypatch):
    monkeypatch.setattr(warp, "warp_installed", lambda: False)
    with pytest.raises(RuntimeError, match=r'warp-lang.*pip install "edocs-jax\[warp\]"'):
        envs.make("antwall", backend="mjx_warp")


def test_no_cuda_device_is_a_clear_error_naming_the_alternative(monkeypatch):
    monkeypatch.setattr(warp, "warp_installed", lambda: True)
    monkeypatch.setattr(warp, "cuda_available", lambda: False)
    with pytest.raises(RuntimeError, match="NVIDIA GPUs.*backend='mjx'"):
        envs.make("hopper", backend="mjx_warp")


def test_config_names_the_valid_backends_and_the_point_tasks_take_none(monkeypatch):
    with pytest.raises(ValueError, match="Config.backend = 'physx'.*mjx_warp"):
        Config(backend="physx")
    with pytest.raises(ValueError, match="Config.backend = 'mjx' is invalid for 'point_maze'"):
        edocs_jax.train(Config(backend="mjx", quiet=True))
    # A physics task with no backend named is built on MJX-JAX (README, BENCHMARKS.md).
    seen = {}
    monkeypatch.setattr(envs, "make", lambda name, **options: seen.update(name=name, **options))
    make_env(Config.paper("antwall"))
    assert seen["name"] == "antwall" and seen["backend"] == "mjx"
    assert "point_maze" not in envs.PHYSICS_TASKS and {"antwall", "humanoid", "ant_bwd"} <= envs.PHYSICS_TASKS


@pytest.mark.parametrize(
    "algo,seeds,worlds",
    [("edocs", 1, 5 * 2 * 100), ("edocs", 6, 6 * 5 * 2 * 100), ("vanilla_es", 6, 6 * 2 * 100)],
)
def test_the_contact_pool_is_sized_for_the_largest_batch_of_the_run(monkeypatch, algo, seeds, worlds):
    seen = {}
    monkeypatch.setattr(envs, "make", lambda name, **options: seen.update(name=name, **options))
    make_env(Config.paper("antwall", algo=algo, backend="mjx_warp"), num_seeds=seeds)
    assert seen == {"name": "antwall", "backend": "mjx_warp", "max_worlds": worlds}
    # The warm-up's l episodes when they outnumber a generation's rollouts.
    make_env(Config.paper("antwall", algo="vanilla_es", backend="mjx_warp", archive_size=300), num_seeds=2)
    assert seen["max_worlds"] == 2 * 300


def test_the_solver_options_an_env_sets_reach_the_warp_model():
    env = envs.make("antwall")  # Newton, 1 iteration, 4 line-search steps (Brax's Ant settings)
    model = warp.solver_model(env.sys)
    assert (model.opt.iterations, model.opt.ls_iterations) == (1, 4)
    assert env.sys.mj_model.opt.iterations != 1  # Brax leaves the MjModel at the XML's values
    contacts, rows = warp.capacity_per_world(model)
    assert contacts >= 4 and rows >= 4 * contacts  # a pyramidal cone of condim 3: 4 rows a contact


@pytest.mark.slow
@pytest.mark.skipif(not warp.warp_installed(), reason="needs warp-lang (pip install -e '.[warp]')")
def test_warp_and_jax_physics_agree_with_a_converged_solver_on_the_cpu():
    """With the solver converged (50 Newton iterations), both implementations step the same
    physics: the returns and final positions of random action sequences agree to float32
    rounding (with the tasks' single iteration they part within steps; module docstring of
    edocs_jax.envs.warp)."""
    batch, steps = 4, 5

    def converged(env):
        inner = warp.pipeline_env(env)
        inner.sys = inner.sys.tree_replace({"opt.iterations": 50, "opt.ls_iterations": 20})
        return env

    jax_env = converged(envs.make("antwall"))
    warp_env = warp.use_warp(converged(envs.make("antwall")), batch, allow_cpu=True)

    def rollout(env, keys, actions):
        def one(key, acts):
            def step(state, action):
                state = env.step(state, action)
                return state, state.reward
            final, rewards = jax.lax.scan(step, env.reset(key), acts)
            return rewards.sum(), final.info["descriptor"]
        return jax.vmap(one)(keys, actions)

    keys = jax.random.split(jax.random.key(0), batch)
    actions = jax.random.uniform(jax.random.key(1), (batch, steps, jax_env.action_size), minval=-1, maxval=1)
    (r_jax, d_jax), (r_warp, d_warp) = (jax.jit(lambda k, a, e=e: rollout(e, k, a))(keys, actions)
                                        for e in (jax_env, warp_env))
    np.testing.assert_allclose(r_warp, r_jax, rtol=1e-3)
    np.testing.assert_allclose(d_warp, d_jax, atol=1e-3)


@pytest.mark.slow
@pytest.mark.skipif(not warp.warp_installed(), reason="needs warp-lang (pip install -e '.[warp]')")
def test_the_solver_iteration_limit_does_not_print_but_the_capacity_overflows_still_would(capfd):
    """MuJoCo-Warp prints from inside the step each time its solver stops at the iteration
    limit: with one Newton iteration that is every step of every world. Only that warning
    is off; a contact or constraint-row overflow (which changes the physics) still prints."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    def stepped(mask):
        env = envs.make("halfcheetah_fwdbwd")
        inner = warp.pipeline_env(env)
        inner.sys = inner.sys.tree_replace({"opt.iterations": 1, "opt.ls_iterations": 1})
        warp.use_warp(env, 1, allow_cpu=True)
        physics = inner._pipeline
        assert physics.model.opt._impl.warn_overflow == warp.quiet_overflows()
        if mask is not None:
            physics.model = warp.with_overflow_warnings(physics.model, mask)
        state = jax.jit(env.reset)(jax.random.key(0))
        step = jax.jit(env.step)
        for sign in (1.0, -1.0, 1.0):
            state = step(state, sign * np.ones(env.action_size, np.float32))
        jax.block_until_ready(state.reward)
        return capfd.readouterr().out

    mask = warp.quiet_overflows()
    assert not mask & (OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    assert mask & OverflowType.NEFC and mask & OverflowType.NARROWPHASE
    assert "limit reached" not in stepped(None)
    assert "limit reached" in stepped(int(OverflowType.ALL))  # the check above can fail


def test_use_warp_swaps_the_physics_of_the_pipeline_env_under_the_task_wrappers(monkeypatch):
    class Physics:
        def __init__(self, sys, max_worlds, margin, graph_mode):
            self.max_worlds, self.graph_mode = max_worlds, graph_mode

    monkeypatch.setattr(warp, "check_warp", lambda allow_cpu=False: None)
    monkeypatch.setattr(warp, "WarpPhysics", Physics)
    env = envs.make("halfcheetah_fwdbwd")  # Task(Directional(Brax's HalfCheetah))
    inner = warp.pipeline_env(env)
    assert inner is not env and type(inner).__name__ == "Halfcheetah"
    warp.use_warp(env, 7)
    assert isinstance(inner._pipeline, Physics) and inner._pipeline.max_worlds == 7
    assert inner._pipeline.graph_mode is None  # MJX's default capture
    assert "_pipeline" not in vars(env) and "_pipeline" not in vars(env.env)  # not shadowed on a wrapper
    assert type(warp.pipeline_env(envs.make("antwall"))).__name__ == "AntWall"


@pytest.mark.slow  # not in CI, for its time (.ci/run)
@pytest.mark.skipif(not warp.warp_installed(), reason="needs warp-lang (pip install -e '.[warp]')")
def test_a_whole_edocs_run_trains_on_warp_physics_as_on_mjx_jax(monkeypatch):
    """The trainer's loop (vmapped perturbations, evaluation, warm-up, archive) compiles and
    runs with MJX-Warp physics (on the CPU, where MuJoCo-Warp also runs), spends the same
    env steps and reaches about the same rewards as on MJX-JAX over 5-step episodes (the
    Ant's one-iteration solvers differ by ~3e-3 there)."""
    monkeypatch.setattr(warp, "cuda_available", lambda: True)
    tiny = dict(episode_length=5, num_pairs=2, archive_size=6, num_generations=20, generations_per_iteration=2,
                num_selected=2, novelty_k=2, hidden_sizes=(4,), quiet=True)
    runs = {b: edocs_jax.train(Config.paper("antwall", backend=b, **tiny)) for b in ("mjx", "mjx_warp")}
    jax_run, warp_run = runs["mjx"].metrics, runs["mjx_warp"].metrics
    assert np.all(np.isfinite(warp_run["best_reward"])) and warp_run["nonfinite_episodes"][-1] == 0
    np.testing.assert_array_equal(warp_run["env_steps"], jax_run["env_steps"])
    np.testing.assert_allclose(warp_run["mean_reward"], jax_run["mean_reward"], rtol=2e-2)
