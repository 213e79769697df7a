"""The program of a run: what it builds and what it compiles.

:func:`build` turns a :class:`~edocs_jax.config.Config` (and optionally an env object) into
the run's static :class:`~edocs_jax.state.Context` and its
:class:`~edocs_jax.selection.Algorithm`, filling the task-dependent fields from the env
(:func:`resolve`) and making the env on the config's physics (:func:`make_env`).
:func:`make_chunk` is the compiled part: ``config.log_every`` iterations of the one loop
(:func:`edocs_jax.loop.iteration`) in a ``lax.scan``, the iterations past the budget
skipped by ``lax.cond``, so that every chunk of a run has the same length and compiles
once. :func:`run_variants` gives each of several runs vmapped in one program its bandit
arms and its algorithm's run data.

:mod:`edocs_jax.startup` opens a run of the program (warm-up or restore, compile),
:mod:`edocs_jax.driver` runs its host loop (chunks, checkpoints, signals); the public
functions that call it are :mod:`edocs_jax.api`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from edocs_jax import distributed, envs, selection, sizes, strategies
from edocs_jax import sharding as sharding_lib
from edocs_jax.config import Config
from edocs_jax.loop import iteration
from edocs_jax.policy import count_params, make_policy
from edocs_jax.state import Context, LoopState


def resolve(config: Config, env: Any) -> Config:
    """Fills the task-dependent ``None`` fields from the env's defaults, and labels the run
    by the env used (``edocs_jax.envs.label``).

    The env's insertion threshold is in the units of its own behaviour characterization,
    so a config that picks another characterization must give its threshold too, except
    ``"feet_contact"``: the env computes that descriptor only when built for it
    (:func:`make_env`), and then it is the env's own, with its own threshold.
    """
    spec = envs.task_spec(env)
    if config.behavior == envs.FEET_CONTACT and spec.behavior != envs.FEET_CONTACT:
        raise ValueError(
            f"Config.behavior = 'feet_contact' is invalid for this env: its descriptor is not its feet's contact "
            f"shares (env.behavior is {spec.behavior!r}); make it with behavior='feet_contact', as "
            "edocs_jax.envs.make('playground/WalkerWalk', behavior='feet_contact')"
        )
    if config.insert_threshold is None and spec.insert_threshold is None:
        raise ValueError(envs.base.missing_threshold_message(spec))
    if config.behavior not in (None, spec.behavior) and config.insert_threshold is None:
        raise ValueError(
            f"Config.insert_threshold = None is invalid with behavior = {config.behavior!r}: the env's default "
            f"threshold ({spec.insert_threshold}) is a distance between {spec.behavior!r} descriptors; give "
            f"insert_threshold (>= 0) in units of {config.behavior!r} descriptors"
        )
    # Runs are labelled by the env actually used: an env object replaces the default name
    # (a user's own label, not a registered name, is kept).
    name = config.env if config.env not in envs.names() else envs.label(env)
    return config.replace(
        env=name,
        episode_length=config.episode_length or spec.episode_length,
        insert_threshold=spec.insert_threshold if config.insert_threshold is None else config.insert_threshold,
        behavior=config.behavior or spec.behavior,
    )


def make_env(config: Config, num_seeds: int = 1) -> Any:
    """``config.env`` on ``config.backend``'s physics. MJX-Warp's contact pool is sized for
    the largest batch the run steps at once: every seed's perturbation rollouts, evaluation
    or warm-up episodes (``edocs_jax.envs.warp``)."""
    envs.check_name(config.env)
    # The foot-contact descriptor is computed by the env when built for it (a Playground option).
    options = {"behavior": config.behavior} if config.behavior == envs.FEET_CONTACT else {}
    if config.env not in envs.PHYSICS_TASKS:
        if config.backend is not None:
            raise ValueError(
                f"Config.backend = {config.backend!r} is invalid for {config.env!r}: a pure-jnp task has no "
                "physics engine (backend must be None)"
            )
        return envs.make(config.env)
    backend = config.backend or envs.default_backend()
    if backend != envs.WARP_BACKEND:
        return envs.make(config.env, backend=backend, **options)
    num_parents = selection.get(config.algo).num_parents(config)
    episodes = config.eval_episodes * max(num_parents, config.archive_size)
    max_worlds = num_seeds * max(num_parents * 2 * config.num_pairs, episodes)
    return envs.make(config.env, backend=backend, max_worlds=max_worlds, **options)


def build(config: Config, env: Any = None, num_seeds: int = 1) -> tuple[Context, selection.Algorithm]:
    """The static context of a run and its algorithm; validates the env against the contract.

    Joins a multi-host run first when the environment asks for one, and makes the device
    mesh of ``config.devices`` (:mod:`edocs_jax.sharding`). ``num_seeds``: how many seeds
    run vmapped together (``edocs_jax.train_seeds``), for the physics' batch capacity.
    """
    distributed.initialize_distributed()  # before anything touches a device
    algorithm = selection.get(config.algo)
    num_parents = algorithm.num_parents(config)
    if env is None:
        env = make_env(config, num_seeds)
    (obs_size, action_size, descriptor_size), reset_state = envs.base.checked_reset_state(env)
    config = resolve(config, env)
    spec = envs.task_spec(env)
    mesh = sharding_lib.make_mesh(config.devices, num_parents * 2 * config.num_pairs)
    # Before the policy's parameters are made: a network too large for the device is refused
    # in one line rather than aborting the process inside XLA.
    sizes.check_run_fits(
        config, count_params(obs_size, action_size, config.hidden_sizes), num_parents,
        sizes.state_bytes(reset_state), num_seeds, sharding_lib.num_devices(mesh),
    )
    policy = make_policy(obs_size, action_size, config.hidden_sizes, config.normalize_observations)
    if config.behavior == "action":
        descriptor_size = config.behavior_states * action_size
    ctx = Context(
        config=config,
        env=env,
        spec=spec,
        policy=policy,
        optimizer=strategies.make_optimizer(config, policy.num_params, num_parents),
        obs_size=obs_size,
        action_size=action_size,
        descriptor_size=descriptor_size,
        num_parents=num_parents,
        num_iterations=selection.num_iterations(algorithm, config),
        mesh=mesh,
    )
    return ctx, algorithm


def make_chunk(
    ctx: Context, algorithm: selection.Algorithm, batched: bool = False
) -> Callable[[LoopState], tuple[LoopState, dict]]:
    """A pure function running ``log_every`` iterations of the loop, those past the budget skipped.

    With ``batched`` the iteration is vmapped over the state's leading axis inside the scan,
    and the skip's predicate is the first run's iteration count (all runs run in step). So
    the predicate stays unbatched and an iteration past the budget computes nothing, where a
    ``lax.cond`` under ``vmap`` would compute both branches.

    Args:
      ctx: the run's static context.
      algorithm: the run's algorithm.
      batched: whether the loop state carries a leading axis of runs side by side
        (:class:`edocs_jax.batch.RunBatch`'s ``stacked``).

    Returns:
      ``chunk(state) -> (state, metrics)``; the metrics are (log_every, ...) per name, or
      (runs, log_every, ...) when batched: the layout of the one-run chunk vmapped.
    """
    one = lambda state: iteration(ctx, algorithm, state)  # noqa: E731

    # Jitted so that it is traced once: the shapes of its metrics (for the skipped
    # iterations' zeros) come from the same trace as the scan's body, which otherwise
    # doubles the time to trace a chunk (most of the MJX tasks' time before compiling).
    step = jax.jit(jax.vmap(one) if batched else one)

    def chunk(state: LoopState):
        skipped = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(step, state)[1])

        def guarded(state, _):
            done = state.iteration[0] if batched else state.iteration
            return jax.lax.cond(done < ctx.num_iterations, step, lambda s: (s, skipped), state)

        state, metrics = jax.lax.scan(guarded, state, None, length=ctx.config.log_every)
        if batched:
            metrics = jax.tree.map(lambda m: jnp.swapaxes(m, 0, 1), metrics)
        return state, metrics

    return chunk


__all__ = ["build", "make_chunk", "make_env", "resolve"]
