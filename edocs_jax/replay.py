"""Seeing the policies: the best policies of an archive as Brax HTML replays (``brax.io.html``).

A replay is one episode of a policy, rolled out exactly as the trainer evaluates it
(``policy.act`` over the observation statistics of the run, deterministic actions, the
run's episode length, cut after the first step whose ``done`` is set), and saved as a
self-contained HTML page that plays the episode in Brax's viewer (the page loads the
viewer's script from Brax's CDN). Only the bodies' transforms of each step are kept.

Envs without a physics state (the point-mass tasks) have nothing to replay; their
behaviours are seen in the archive plot instead (``edocs_jax.report``).
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.policy import ObsStats, Policy
from edocs_jax.program import build


def best_slots(archive: Any, k: int) -> np.ndarray:
    """Archive slots of the ``k`` highest-reward valid policies, best first (fewer if fewer are valid)."""
    valid = np.asarray(archive.valid)
    rewards = np.where(valid, np.asarray(archive.rewards), -np.inf)
    order = np.argsort(-rewards, kind="stable")
    return order[: min(int(k), int(valid.sum()))]


def episode_fn(env: Any, policy: Policy, episode_length: int) -> Callable[..., tuple[Any, Any, jax.Array, jax.Array]]:
    """A pure ``(params, obs_stats, key) -> (reset physics state, per-step transforms, return, live steps)``.

    The per-step transforms (``pipeline_state.x``) are stacked over ``episode_length``
    steps; only the first ``live steps`` of them belong to the episode.
    """

    def episode(flat: jax.Array, obs_stats: ObsStats, key: jax.Array):
        state = env.reset(key)

        def step(carry, _):
            state, alive = carry
            nxt = env.step(state, policy.act(flat, state.obs, obs_stats))
            out = (nxt.pipeline_state.x, jnp.where(alive, nxt.reward, 0.0), alive)
            return (nxt, alive & (nxt.done == 0)), out

        _, (xs, rewards, live) = jax.lax.scan(step, (state, jnp.ones((), bool)), None, length=episode_length)
        return state.pipeline_state, xs, jnp.sum(rewards), jnp.sum(live)

    return episode


def frames(first: Any, xs: Any, steps: int) -> list[Any]:
    """The states ``brax.io.html`` renders: the reset state, then one per live step (its transforms)."""
    return [first] + [first.replace(x=jax.tree.map(lambda a, i=i: a[i], xs)) for i in range(int(steps))]


def rollout(
    env: Any,
    policy: Policy,
    params: jax.Array,
    obs_stats: ObsStats,
    key: jax.Array,
    episode_length: int,
) -> tuple[list[Any], float, int]:
    """One episode of the policy ``params`` from ``env.reset(key)``: its frames, return and live steps."""
    first, xs, total, steps = jax.device_get(jax.jit(episode_fn(env, policy, episode_length))(params, obs_stats, key))
    return frames(first, xs, int(steps)), float(total), int(steps)


def save_replays(
    result: Any,
    env: Any = None,
    k: int = 3,
    directory: str | pathlib.Path = "replays",
    *,
    seed: int = 0,
    episode_length: int | None = None,
    prefix: str | None = None,
) -> list[pathlib.Path]:
    """Saves the ``k`` best archive policies of ``result`` (a ``TrainResult``) as HTML replays.

    ``env``: the env the run trained on (default: ``edocs_jax.envs.make(result.config.env)``); the
    policy network is rebuilt as ``train`` built it. Each policy runs one episode from the
    reset key ``jax.random.key(seed)`` for ``episode_length`` steps (default: the run's).
    Files are named ``<prefix>_rank<r>_slot<s>.html`` (prefix: the env name) under
    ``directory``; returns their paths, best policy first.
    """
    from brax.io import html  # only here: importing Brax's renderer is slow

    ctx, _ = build(result.config, env)
    if getattr(ctx.env, "sys", None) is None:
        raise ValueError(f"env {result.config.env!r} has no Brax system to render (only Brax physics envs replay)")
    length = int(episode_length or ctx.config.episode_length)
    stats = jax.device_put(result.state.obs_stats)
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    prefix = prefix or result.config.env
    run = jax.jit(episode_fn(ctx.env, ctx.policy, length))  # one compile for every policy
    paths = []
    for rank, slot in enumerate(best_slots(result.archive, k)):
        params = jnp.asarray(result.archive.params[slot])
        first, xs, _, steps = jax.device_get(run(params, stats, jax.random.key(seed)))
        path = directory / f"{prefix}_rank{rank}_slot{int(slot)}.html"
        html.save(str(path), ctx.env.sys, frames(first, xs, int(steps)))
        paths.append(path)
    return paths
