"""NSR-ES (Conti et al. 2018; paper Table 1): novelty-proportional selection from K agents.

A (K, 1) algorithm. A meta-population of K agents (the first K warm-up policies, random
ones) persists through the run, each with its own Adam state. Every iteration:

- selection: one agent m is drawn with probability P(m) = N(θ_m, A) / Σ_j N(θ_j, A),
  its novelty N being Eq. (1)'s mean distance from its behaviour to its k nearest
  neighbours in the novelty archive A (its own entry there skipped). Novelties are
  recomputed against the current archive every iteration, as the formula reads; the
  public ME-ES/NSR-ES code keeps each agent's novelty from its last update instead;
- reproduction: T' ES generations on the average of the reward and novelty ranks,
  (1 − w)·rank(R) + w·rank(N) with w = 0.5 (NSR-ES's fixed weight; NSRA-ES would adapt
  it), the novelty of each perturbation measured against A;
- update: the offspring replaces its parent in the meta-population, and its behaviour is
  added to A. A holds the initial agents' behaviours and every updated agent's, never
  dropping one (its capacity is K + the run's number of iterations).

Vanilla ES is the case w = 0 with one agent in play: the first agent, always selected, on
reward alone. So the novelty weight and the agents in play are data of the state
(:func:`run_data`), not of the program, and ``edocs_jax.train_variants`` runs Vanilla
ES's seeds beside NSR-ES's in this one program (the one-parent runs are latency-bound, so a
wider batch of rollouts costs little more than one). Each such Vanilla ES run equals its run
alone (``vanilla_es``'s own program), as ``tests/run/test_variants.py`` checks: its agent 0 is
Vanilla ES's one agent, updated the same way, and w = 0 leaves only the reward's ranks in
the ES objective.

One iteration here is T' ES generations of the selected agent, as for every algorithm in
this loop (the original re-selects an agent after every generation). NSR-ES reproduces one
policy per iteration, so it runs K times as many iterations as EDO-CS for the same budget
(paper §4). Its offspring also enter the loop's archive by §3.1's rule, for reporting
(best policy so far), as for Vanilla ES; that archive plays no part in its selection.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from edocs_jax.containers import behavior_log
from edocs_jax.containers import novelty as novelty_lib
from edocs_jax.selection import common
from edocs_jax.selection.base import Algorithm, Updated, one_parent
from edocs_jax.state import Context, LoopState, Offspring, Selection

NOVELTY_WEIGHT = 0.5  # w of NSR-ES: the reward and novelty ranks averaged


@flax.struct.dataclass
class RunData:
    """What sets a run of this program apart, as data: NSR-ES (w = 0.5, K agents) or Vanilla
    ES (w = 0, one agent)."""

    novelty_weight: jax.Array  # () w
    agents: jax.Array  # () int: the first ``agents`` of the K agents are in play


def run_data(config: Any) -> RunData:
    """The run's data for ``config.algo``: ``nsr_es``, or ``vanilla_es`` run in this program."""
    if config.algo == "vanilla_es":
        return RunData(jnp.zeros((), jnp.float32), jnp.ones((), jnp.int32))
    return RunData(jnp.full((), NOVELTY_WEIGHT, jnp.float32), jnp.full((), config.num_selected, jnp.int32))


@flax.struct.dataclass
class NSRState:
    population: common.Population  # the K agents
    novelty_archive: behavior_log.BehaviorLog  # A
    run: RunData


def init(ctx: Context, state: LoopState, warm: Offspring, key: jax.Array, data: RunData) -> NSRState:
    k = ctx.config.num_selected
    population = common.population_from(ctx, warm, k)
    log = behavior_log.log_init(k + ctx.num_iterations, ctx.descriptor_size)
    return NSRState(population, behavior_log.log_add(log, population.descriptors), data)


def selection_probabilities(ctx: Context, algo: NSRState) -> jax.Array:
    """(K,) P(m) ∝ novelty of agent m against the novelty archive, over the agents in play
    (uniform over them if all their novelties are 0; 0 for the others)."""
    log = algo.novelty_archive
    novelty = novelty_lib.novelty(
        algo.population.descriptors, log.descriptors, log.valid, ctx.config.novelty_k, exclude_self=True
    )
    in_play = jnp.arange(novelty.shape[0]) < algo.run.agents
    novelty = jnp.where(in_play & jnp.isfinite(novelty), jnp.maximum(novelty, 0.0), 0.0)
    total = jnp.sum(novelty)
    uniform = jnp.where(in_play, 1.0 / algo.run.agents.astype(novelty.dtype), 0.0)
    return jnp.where(total > 0, novelty / jnp.where(total > 0, total, 1.0), uniform)


def select(ctx: Context, state: LoopState, key: jax.Array) -> Selection:
    algo = state.algo
    probabilities = selection_probabilities(ctx, algo)
    agent = jax.random.choice(key, probabilities.shape[0], (1,), p=probabilities)
    return common.population_selection(algo.population, agent, jnp.full((1,), algo.run.novelty_weight))


# Novelty of every perturbation against the novelty log, (1, 2n, d) -> (1, 2n).
diversity = novelty_lib.novelty_against(lambda state: state.algo.novelty_archive)


def update(ctx: Context, state: LoopState, selection: Selection, offspring: Offspring) -> Updated:
    algo = state.algo
    population = common.replace_agents(algo.population, selection.indices, offspring)
    log = behavior_log.log_add(algo.novelty_archive, offspring.descriptors, common.finite_offspring(offspring))
    return Updated(NSRState(population, log, algo.run), state.bandit)


NSR_ES = Algorithm(
    name="nsr_es",
    display_name="NSR-ES",
    num_parents=one_parent,
    init=init,
    select=select,
    update=update,
    diversity=diversity,
    run_data=run_data,
    hosts=("vanilla_es",),
)
