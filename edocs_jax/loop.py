"""One iteration of Algorithm 1 (lines 8-22), shared by every algorithm.

    selection    -> algorithm.select: which policies to reproduce, with which λ (§3.2, §3.4)
    reproduction -> T' generations of every selected policy in parallel: OpenAI-ES (§3.3), or
                    the evosax strategy of ``Config.optimizer`` (edocs_jax.strategies)
    evaluation   -> each offspring's reward, behaviour and task scores
    update       -> line 21: the offspring into the archive (algorithm.insert), then
                    algorithm.update: its own state and the bandit (:func:`tell`)

An algorithm is a :class:`edocs_jax.selection.Algorithm`: its ``select``, ``insert`` and
``update`` (and, where it needs one, ``diversity``) are the only parts that differ between
EDO-CS and the baselines; everything here is the same for all of them.

All functions are pure over :class:`LoopState`; the static facts of a run (env, policy,
optimiser, resolved config) live in a :class:`Context` that the compiled functions
close over.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from edocs_jax import config as config_lib
from edocs_jax import es, qd, strategies
from edocs_jax import sharding as sharding_lib
from edocs_jax.bandits import ucb as bandit_lib
from edocs_jax.containers import archive as archive_lib
from edocs_jax.containers import novelty as novelty_lib
from edocs_jax.envs.base import STATE_BEHAVIORS, TaskSpec
from edocs_jax.policy import ObsStats
from edocs_jax.rollout import Episodes, action_descriptors, run_episodes
from edocs_jax.selection.base import Algorithm
from edocs_jax.state import Context, LoopState, Offspring, RunInputs, Selection, add_steps, total_steps, zero_steps


def nominal_budget(ctx: Context, iterations: jax.Array) -> dict[str, jax.Array]:
    """Episodes run so far, warm-up included, and those episodes × the episode length.

    ``env_steps`` counts live steps only (an episode that ends early counts its steps up to
    ``done``); ``nominal_env_steps`` is the budget as libraries that count evaluations ×
    episode length report it. Both are fixed by the config: every iteration runs
    N·T'·2n perturbation episodes and N·eval_episodes evaluation episodes.
    """
    config = ctx.config
    per_iteration = ctx.num_parents * (config.generations_per_iteration * 2 * config.num_pairs + config.eval_episodes)
    episodes = config.archive_size * config.eval_episodes + iterations.astype(jnp.int32) * per_iteration
    return {"episodes": episodes, "nominal_env_steps": episodes.astype(jnp.float32) * config.episode_length}


# -- evaluation -----------------------------------------------------------------------------


def evaluate(
    ctx: Context, state: LoopState, params: jax.Array, key: jax.Array
) -> tuple[Episodes, jax.Array, jax.Array, jax.Array]:
    """Evaluates each row of ``params`` on ``eval_episodes`` episodes.

    Returns the episodes and, per policy, the mean reward, mean descriptor and mean task
    scores.
    """
    config = ctx.config
    n, e = params.shape[0], config.eval_episodes
    repeated = jnp.repeat(params, e, axis=0)
    episodes = run_episodes(
        ctx.env,
        ctx.policy,
        repeated,
        state.obs_stats,
        jax.random.split(key, n * e),
        config.episode_length,
        ctx.spec.eval_metrics,
        config.behavior,
        state.behavior_states,
    )
    rewards = episodes.returns.reshape(n, e).mean(1)
    descriptors = episodes.descriptors.reshape(n, e, -1).mean(1)
    extras = episodes.extras.reshape(n, e, -1).mean(1)
    return episodes, rewards, descriptors, extras


# -- reproduction (§3.3) --------------------------------------------------------------------


# Div of Eq. (1) for every perturbation, (N, 2n, d) descriptors -> (N, 2n): its novelty
# against the archive, the diversity of an algorithm that names none (EDO-CS, QD-RL).
novelty_diversity = novelty_lib.novelty_against(lambda state: state.archive)


def reproduce(
    ctx: Context, algorithm: Algorithm, state: LoopState, selection: Selection, key: jax.Array
) -> tuple[jax.Array, Any, ObsStats, jax.Array, jax.Array]:
    """T' ES generations of every selected policy, side by side (Algorithm 1, lines 12-18).

    Returns the new params and optimiser states, the observation statistics (updated
    after each generation), and the live env steps and non-finite episodes it took.

    With an evosax strategy (``ctx.optimizer``, :class:`edocs_jax.strategies.Strategy`) each
    parent's strategy asks for the 2n candidates in place of the antithetic perturbations,
    is told their J of Eq. (2), and its mean is the new params.
    """
    config = ctx.config
    n_parents, n_pairs, num_params = ctx.num_parents, config.num_pairs, ctx.policy.num_params
    diversity_fn = algorithm.diversity or novelty_diversity
    strategy = ctx.optimizer if isinstance(ctx.optimizer, strategies.Strategy) else None

    def generation(carry, generation_key):
        params, opt_state, stats, steps, nonfinite = sharding_lib.replicate(ctx.mesh, carry)
        noise_key, episode_key = jax.random.split(generation_key)
        if strategy is None:
            noise = jax.vmap(lambda k: es.sample_noise(k, n_pairs, num_params))(jax.random.split(noise_key, n_parents))
            # With several devices (ctx.mesh), each regenerates the noise from the key and rolls
            # out its own slice of the batch; only returns and descriptors are gathered.
            noise = sharding_lib.replicate(ctx.mesh, noise)
            # (N·2n, P), es.perturb's order
            perturbed = sharding_lib.perturbations(ctx.mesh, params, noise, config.sigma)
        else:
            ask_keys, tell_keys = jax.random.split(noise_key, (2, n_parents))
            population, opt_state = jax.vmap(strategy.ask)(ask_keys, opt_state)  # (N, 2n, P)
            population = sharding_lib.replicate(ctx.mesh, population)
            perturbed = sharding_lib.shard_batch(ctx.mesh, population.reshape(-1, num_params))
        episodes = run_episodes(
            ctx.env,
            ctx.policy,
            perturbed,
            stats,
            sharding_lib.shard_batch(ctx.mesh, jax.random.split(episode_key, n_parents * 2 * n_pairs)),
            config.episode_length,
            (),
            config.behavior,
            state.behavior_states,
        )
        rewards = sharding_lib.replicate(ctx.mesh, episodes.returns).reshape(n_parents, 2 * n_pairs)
        descriptors = sharding_lib.replicate(ctx.mesh, episodes.descriptors).reshape(n_parents, 2 * n_pairs, -1)
        # Where λ is 0 for every parent (Vanilla ES; a run of λ = 0; ME-ES's exploit
        # iterations) Div weighs nothing in Eq. (2), and is not computed: the fitness is the
        # same bit for bit (es.shape makes every score finite, so 0·shape(Div) is 0).
        diversity = jax.lax.cond(
            jnp.any(selection.lambdas != 0),
            lambda: diversity_fn(ctx, state, selection, descriptors),
            lambda: jnp.zeros(rewards.shape, rewards.dtype),
        )
        fitness = jax.vmap(es.mixed_fitness, in_axes=(0, 0, 0, None))(
            rewards, diversity, selection.lambdas, config.fitness_shaping
        )
        if strategy is None:
            grads = jax.vmap(es.gradient, in_axes=(0, 0, None))(noise, fitness, config.sigma)
            if algorithm.scale_gradients is not None:
                grads = algorithm.scale_gradients(ctx, grads)
            params, opt_state = jax.vmap(lambda p, s, g: es.ascend(ctx.optimizer, p, s, g))(params, opt_state, grads)
        else:  # the strategy has no gradient estimate to scale (edocs_jax.strategies)
            opt_state = jax.vmap(strategy.tell)(tell_keys, population, fitness, opt_state)
            params = jax.vmap(strategy.mean)(opt_state)
        if config.normalize_observations:
            # The statistics drift over the run; the archive's rewards and descriptors are
            # never recomputed under the new ones (a stated choice: Config's docstring).
            stats = stats.merge(episodes.obs_dev_sum, episodes.obs_dev_sq_sum, episodes.obs_count)
        steps = steps + jnp.sum(episodes.steps)
        nonfinite = nonfinite + jnp.sum(episodes.nonfinite)
        return sharding_lib.replicate(ctx.mesh, (params, opt_state, stats, steps, nonfinite)), None

    init = (selection.params, selection.opt_state, state.obs_stats, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))
    keys = jax.random.split(key, config.generations_per_iteration)
    (params, opt_state, stats, steps, nonfinite), _ = jax.lax.scan(generation, init, keys)
    return params, opt_state, stats, steps, nonfinite


# -- one iteration --------------------------------------------------------------------------


def iteration(ctx: Context, algorithm: Algorithm, state: LoopState) -> tuple[LoopState, dict[str, jax.Array]]:
    """Algorithm 1, lines 8-22: select, reproduce, evaluate, update. Returns metrics too."""
    key, select_key, reproduce_key, eval_key = jax.random.split(state.key, 4)
    selection = algorithm.select(ctx, state, select_key)
    params, opt_state, stats, steps, nonfinite = reproduce(ctx, algorithm, state, selection, reproduce_key)
    state = state.replace(obs_stats=stats)
    episodes, rewards, descriptors, extras = evaluate(ctx, state, params, eval_key)
    offspring = Offspring(params, opt_state, rewards, descriptors, extras)
    state = tell(ctx, algorithm, state, selection, offspring)
    state = state.replace(
        key=key,
        iteration=state.iteration + 1,
        env_steps=add_steps(state.env_steps, steps + jnp.sum(episodes.steps)),
        nonfinite=state.nonfinite + nonfinite + jnp.sum(episodes.nonfinite, dtype=jnp.int32),
    )
    return state, iteration_metrics(ctx, state, selection, offspring)


def tell(ctx: Context, algorithm: Algorithm, state: LoopState, selection: Selection, offspring: Offspring) -> LoopState:
    """Algorithm 1, line 21: the offspring into the archive by the algorithm's ``insert``,
    then its ``update`` of its own state and the bandit, given the archive as it now is (as
    QDax's ``MAPElites.tell`` adds to the repertoire, then updates the emitter's state).

    What ``update`` needs of the archive before the insertion (EDO-CS's reward spread,
    §3.4) its ``select`` read and handed over in the :class:`Selection`.
    """
    state = state.replace(archive=algorithm.insert(ctx, state, offspring))
    algo, bandit = algorithm.update(ctx, state, selection, offspring)
    return state.replace(algo=algo, bandit=bandit)


def iteration_metrics(
    ctx: Context, state: LoopState, selection: Selection, offspring: Offspring
) -> dict[str, jax.Array]:
    """One row of the run's metrics: the archive after the update, and what was done.

    Where the task gives them (``TaskSpec``): ``coverage`` and ``qd_score`` of the archive on
    the task's grid (:mod:`edocs_jax.qd`), and ``reached_goal``, whether the archive's
    highest-reward policy ends within ``goal_radius`` of the goal. For an algorithm that
    clusters: ``cluster_labels``, the (l,) clusters its selection of this iteration used,
    over the archive *before* this iteration's update (the previous row's archive).
    """
    archive = state.archive
    rewards = jnp.where(archive.valid, archive.rewards, jnp.nan)
    metrics = {
        "iteration": state.iteration,
        "best_reward": jnp.nanmax(rewards),
        "mean_reward": jnp.nanmean(rewards),
        "archive_size": archive.size,
        "env_steps": total_steps(state.env_steps),
        **nominal_budget(ctx, state.iteration),
        "nonfinite_episodes": state.nonfinite,
        "lambdas": selection.lambdas,
        "selected": selection.indices,
        "offspring_rewards": offspring.rewards,
    }
    if selection.labels is not None:
        metrics["cluster_labels"] = selection.labels.astype(jnp.int32)
    qd_metrics = quality_diversity(ctx.spec, archive, ctx.config.behavior)
    return {**metrics, **task_scores(archive, ctx.spec.eval_metrics), **qd_metrics}


def best_reward_slot(archive: archive_lib.Archive) -> jax.Array:
    """The slot of the highest-reward valid policy (NaN rewards passed over, ties to the lowest slot)."""
    return jnp.argmax(jnp.where(archive.valid & ~jnp.isnan(archive.rewards), archive.rewards, -jnp.inf))


def quality_diversity(spec: TaskSpec, archive: archive_lib.Archive, behavior: str) -> dict[str, jax.Array]:
    """``coverage``, ``qd_score`` and ``reached_goal``, those the task's spec defines (see
    :func:`iteration_metrics`). The grid divides the bounds of the descriptor the env computes
    (its final state, or its feet's contact shares), so a run of the action characterization
    gets no coverage or QD-score."""
    metrics = {}
    if spec.qd_grid is not None and spec.descriptor_bounds is not None and behavior in STATE_BEHAVIORS:
        metrics.update(
            qd.grid_metrics(
                archive.descriptors, archive.rewards, archive.valid, spec.descriptor_bounds, spec.qd_grid,
                spec.reward_floor,
            )
        )
    if spec.goal_radius is not None:
        column = [metric.name for metric in spec.eval_metrics].index("goal_distance")
        slot = best_reward_slot(archive)
        distance = jnp.where(archive.valid[slot], archive.extras[slot, column], jnp.nan)
        metrics["reached_goal"] = qd.reached_goal(distance, spec.goal_radius)
    return metrics


def task_scores(archive: archive_lib.Archive, eval_metrics: tuple) -> dict[str, jax.Array]:
    """The task's scores of the archive, two ways (``envs.base.EpisodeMetric``): the extreme
    over the whole archive (``archive_<r>_<score>``), and the score of the highest-reward
    policy (``best_policy_<score>``), the policy whose reward is ``best_reward``.

    NaN rewards are passed over, as ``nanmax`` passes over them; a tie goes to the lowest slot.
    """
    best_slot = best_reward_slot(archive)
    scores = {}
    for i, metric in enumerate(eval_metrics):
        values = jnp.where(archive.valid, archive.extras[:, i], jnp.nan)
        scores[metric.archive_name] = jnp.nanmin(values) if metric.archive == "min" else jnp.nanmax(values)
        scores[metric.best_policy_name] = values[best_slot]
    return scores


# -- warm-up (Algorithm 1, lines 1-5) ------------------------------------------------------


def draw_behavior_states(key: jax.Array, samples: jax.Array, count: int) -> jax.Array:
    """The action characterization's ``count`` states (§4.3), drawn from ``samples`` (one
    observation per warm-up episode): without replacement, so no state counts twice, unless
    there are fewer samples than states."""
    picks = jax.random.choice(key, samples.shape[0], (count,), replace=samples.shape[0] < count)
    return samples[picks]


def warm_up(ctx: Context, algorithm: Algorithm, inputs: RunInputs | jax.Array) -> LoopState:
    """Algorithm 1, lines 1-5: the loop state of one run before its first iteration.

    l random policies are evaluated and added to an empty archive; the bandit, the
    observation statistics, the action characterization's states and the algorithm's own
    state are set up here too. Line 4's "Add into archive A" is read as the same insertion
    as everywhere else (``Algorithm.insert``; for EDO-CS §3.1's distance threshold), not as
    filling the l slots unconditionally: §3.1 states the rule for "whenever we want to add a
    new policy into the archive", and names no exception for the warm-up. So a random
    policy within the threshold of an archived one is compared with it and only the better
    one is kept, and the archive after the warm-up holds *at most* l policies (fewer where
    random policies behave alike). The algorithms' own states (the populations of Vanilla
    ES, NSR-ES and DvD-ES, the novelty logs) take the warm-up's policies as evaluated,
    before that insertion.

    One run's function of its inputs: a batch of runs is its caller's ``jax.vmap`` over
    stacked inputs (``edocs_jax.batch.RunBatch``), as PureJaxRL's ``train(rng)`` is vmapped
    over keys.

    Args:
      ctx: the run's static context.
      algorithm: the run's algorithm (its ``init`` and ``insert``).
      inputs: the run's :class:`~edocs_jax.state.RunInputs`; a key alone is
        ``RunInputs(key)``. Its ``arms`` (the bandit's values of λ) default to
        ``config.bandit_arms(ctx.config)``, its ``data`` to the config's
        ``Algorithm.run_data``: data, not program, so that runs differing only in them
        (Table 5's fixed λ; Vanilla ES beside NSR-ES) are one program.

    Returns:
      The loop state at iteration 0.
    """
    if not isinstance(inputs, RunInputs):
        inputs = RunInputs(key=inputs)
    key, arms, data = inputs.key, inputs.arms, inputs.data
    config = ctx.config
    arms = jnp.asarray(config_lib.bandit_arms(config) if arms is None else arms, jnp.float32)
    l = config.archive_size
    init_key, eval_key, states_key, algo_key, key = jax.random.split(key, 5)
    params = jax.vmap(ctx.policy.init_flat)(jax.random.split(init_key, l))
    stats = ObsStats.create(ctx.obs_size)
    placeholder_states = jnp.zeros((config.behavior_states, ctx.obs_size))
    state = LoopState(
        archive=archive_lib.init(l, ctx.policy.num_params, ctx.descriptor_size, len(ctx.spec.eval_metrics)),
        bandit=bandit_lib.init(arms),
        obs_stats=stats,
        behavior_states=placeholder_states,
        algo=None,
        key=key,
        iteration=jnp.zeros((), jnp.int32),
        env_steps=zero_steps(),
        nonfinite=jnp.zeros((), jnp.int32),
    )
    # The first rollouts use the final-state descriptor; the action characterization's
    # states are sampled from them (§4.3), then the warm-up policies are described.
    probe = dataclasses.replace(ctx, config=config.replace(behavior="final_state"))
    episodes, rewards, descriptors, extras = evaluate(probe, state, params, eval_key)
    if config.normalize_observations:
        stats = stats.merge(episodes.obs_dev_sum, episodes.obs_dev_sq_sum, episodes.obs_count)
    # Drawn once per run and kept (DvD-ES draws its states anew every iteration): the
    # archive's action descriptors stay comparable (Config's docstring says why).
    behavior_states = draw_behavior_states(states_key, episodes.samples, config.behavior_states)
    state = state.replace(obs_stats=stats, behavior_states=behavior_states)
    if config.behavior == "action":
        descriptors = action_descriptors(ctx.policy, params, stats, behavior_states)
    warm = Offspring(params, None, rewards, descriptors, extras)
    if data is None and algorithm.run_data is not None:
        data = algorithm.run_data(config)
    algo_state = algorithm.init(ctx, state, warm, algo_key, data)
    state = state.replace(algo=algo_state)
    state = state.replace(archive=algorithm.insert(ctx, state, warm))
    return state.replace(
        env_steps=add_steps(zero_steps(), jnp.sum(episodes.steps)),
        nonfinite=jnp.sum(episodes.nonfinite, dtype=jnp.int32),
    )
