"""What each registered algorithm documents, in the terms the contract tests check
(tests/selection/test_contract.py), and the program those tests share.

:data:`CONTRACT` declares, for each algorithm, where its parents come from, what the novelty
of its perturbations is measured against, how its λ is set (and the phases of its bandit),
and how its novelty log is sized. :func:`probed` is the final state of an algorithm's tiny
point-maze run (tests/tiny.py: the same configs and cached results, so no program is compiled
twice), and one compiled program of ``select``, the perturbation novelty and four updates
(``loop.tell``: the insertion, then the algorithm's ``update``) on it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import edocs_jax as e
from edocs_jax import loop
from edocs_jax.program import build
from edocs_jax.state import Offspring
from tests.tiny import CASES, TINY, case_id, run


@dataclasses.dataclass(frozen=True)
class Declared:
    """What an algorithm documents, in the terms the contract checks."""

    parents: str  # "archive": valid archive slots; "population": agents in play of its population
    reference: str  # the perturbations' Div: "archive" (Eq. 1), "novelty_log" (Eq. 1), "population" (DvD's det)
    lambdas: str | float  # "ucb" (Eq. 7, pending counts), "thompson", "alternating", "halves", or one value
    phases: tuple[tuple[str, int | None], ...] = ()  # a bandit's phases and their draws (None: the rest)
    population: Callable[[Any], Any] | None = None  # the algorithm's Population in its state
    in_play: Callable[[Any], int] | None = None  # how many of its agents it may select (the first ones)
    log_rows: Callable[[e.Config, int], int] | None = None  # novelty log entries after a run of n iterations
    bandit_on_nonfinite: bool = False  # its own bandit still records the iteration of diverged offspring


THOMPSON_PHASES = (("first_arm", 1), ("uniform", 5), ("thompson", None))  # DvD-ES docstring


CONTRACT: dict[str, Declared] = {
    "edocs": Declared("archive", "archive", "ucb"),
    "vanilla_es": Declared("population", "archive", 0.0, population=lambda algo: algo, in_play=lambda algo: 1),
    "nsr_es": Declared(
        "population", "novelty_log", 0.5, population=lambda algo: algo.population,
        in_play=lambda algo: int(algo.run.agents),
        log_rows=lambda config, iterations: config.num_selected + iterations,  # K agents, then one per iteration
    ),
    "cvt_es": Declared("archive", "archive", 0.5),
    "me_es": Declared(
        "archive", "novelty_log", "alternating", phases=(("exploit", 1), ("explore", 1)),
        log_rows=lambda config, iterations: config.archive_size + config.num_selected * iterations,
    ),
    "dvd_es": Declared(
        "population", "population", "thompson", THOMPSON_PHASES, population=lambda algo: algo.population,
        in_play=lambda algo: algo.population.params.shape[0],
        bandit_on_nonfinite=True,  # the arm used gets its feedback from the (unchanged) population's mean
    ),
    "qd_rl": Declared("archive", "archive", "halves"),
    "edo_dos_pair": Declared("archive", "archive", "ucb"),
    "edo_dos_det": Declared("archive", "archive", "ucb"),
}


REFERENCES = {"archive", "novelty_log", "population"}


LAMBDA_RULES = {"ucb", "thompson", "alternating", "halves"}


def undeclared(names) -> list[str]:
    """The algorithm names that ``CONTRACT`` has no declaration for."""
    return [name for name in names if name not in CONTRACT]


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]


def assert_same(a, b, what: str) -> None:
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_array_equal(x, y, err_msg=what)


def with_log_room(state, rows: int):
    """The state with ``rows`` empty rows added to its novelty log (which a whole run fills),
    so that an update beyond the run shows what it appends."""
    log = state.algo.novelty_archive
    padded = log.replace(descriptors=jnp.concatenate([log.descriptors, jnp.zeros((rows, log.descriptors.shape[1]))]))
    return state.replace(algo=state.algo.replace(novelty_archive=padded))


def probed(case):
    """The run of ``case``, and one select / novelty / update program on its final state."""
    return _probed(case_id(case))


def with_full_archive(state, key):
    """The state with its archive made of l - 1 policies of distinct random behaviours and
    rewards and one empty slot (the last): more rows than k to measure novelty against, and
    a slot that must never be selected. The parameters are the run's archived ones."""
    archive = state.archive
    l = archive.capacity
    reward_key, descriptor_key = jax.random.split(key)
    first_valid = jnp.argmax(archive.valid)
    filler = archive.params[first_valid] + 0.01 * jnp.arange(l)[:, None]
    params = jnp.where(archive.valid[:, None], archive.params, filler)
    valid = jnp.arange(l) < l - 1
    return state.replace(archive=archive.replace(
        params=params,
        rewards=jnp.where(valid, jax.random.normal(reward_key, (l,)), -jnp.inf),
        descriptors=jnp.where(valid[:, None], jax.random.uniform(descriptor_key, archive.descriptors.shape,
                                                                  minval=-1.0, maxval=1.0), 0.0),
        valid=valid,
        order=jnp.where(valid, jnp.arange(l), 0).astype(jnp.int32),
        next_order=jnp.asarray(l - 1, jnp.int32),
    ))


@functools.cache
def _probed(wanted: str):
    name, options = next(c for c in CASES if case_id(c) == wanted)
    config = e.Config(algo=name, **TINY, **options)
    result = run(config)
    ctx, algorithm = build(config)
    state = with_full_archive(result.state, jax.random.key(3))
    if CONTRACT[name].reference == "novelty_log":
        state = with_log_room(state, ctx.num_parents)
    n, pairs, d = ctx.num_parents, 2 * config.num_pairs, ctx.descriptor_size
    descriptors = jax.random.uniform(jax.random.key(5), (n, pairs, d), minval=-1.0, maxval=1.0)
    child_descriptors = jax.random.uniform(jax.random.key(6), (n, d), minval=-1.0, maxval=1.0)

    @jax.jit
    def program(state, key):
        selection = algorithm.select(ctx, state, key)
        diversity = (algorithm.diversity or loop.novelty_diversity)(ctx, state, selection, descriptors)
        children = Offspring(
            params=selection.params + 1.0 + jnp.arange(n)[:, None],
            opt_state=selection.opt_state,
            rewards=selection.parent_rewards + 1.0 + jnp.arange(n),
            descriptors=child_descriptors,
            extras=jnp.zeros((n, state.archive.extras.shape[1])),
        )
        nan = jnp.full((n,), jnp.nan)
        variants = [
            children,
            children.replace(rewards=nan),
            children.replace(descriptors=children.descriptors.at[:, 0].set(jnp.nan)),
            children.replace(params=children.params.at[:, -1].set(jnp.inf)),
        ]
        # One update traced, vmapped over the four batches of offspring (compiles once).
        afters = jax.vmap(lambda c: loop.tell(ctx, algorithm, state, selection, c))(
            jax.tree.map(lambda *x: jnp.stack(x), *variants))
        after, *diverged = (jax.tree.map(lambda x, i=i: x[i], afters) for i in range(len(variants)))
        return selection, diversity, children, after, dict(zip(("reward", "descriptor", "params"), diverged))

    outputs = jax.device_get(program(state, jax.random.key(11)))
    return config, ctx, result, jax.device_get(state), np.asarray(descriptors), outputs
