"""Episodes of many policies at once in a Brax Env: returns, behaviours and observation sums.

Each row of ``params`` is one policy, run for one episode of fixed length from its own
reset key; all rows step together (one vmap over the batch inside one ``lax.scan`` over
time), which is what fills an accelerator. After the first step whose ``done`` is set,
an episode stops counting: no more reward, observations or steps, and its final-state
behaviour is the descriptor of that step.

Behaviour characterizations (paper §2, §4.3):
- "final_state": ``State.info["descriptor"]`` at the end of the episode.
- "action": the policy's actions on a fixed set of states, concatenated. The states are
  sampled once, from the warm-up rollouts, and passed in as ``behavior_states``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from edocs_jax.policy import ObsStats, Policy


@flax.struct.dataclass
class Episodes:
    returns: jax.Array  # (B,) sum of rewards over live steps (NaN if any was NaN)
    descriptors: jax.Array  # (B, d) behaviour descriptors
    extras: jax.Array  # (B, m) the task's extra episode scores
    steps: jax.Array  # (B,) live steps
    obs_dev_sum: jax.Array  # (obs,) sum over all finite live observations of obs − stats.mean
    obs_dev_sq_sum: jax.Array  # (obs,) and of its square: what ObsStats.merge takes
    obs_count: jax.Array
    nonfinite: jax.Array  # (B,) whether the episode met a non-finite value
    samples: jax.Array  # (B, obs) one observation per episode, from a random live step


def run_episodes(
    env: Any,
    policy: Policy,
    params: jax.Array,
    stats: ObsStats,
    keys: jax.Array,
    episode_length: int,
    metric_specs: Sequence[Any] = (),
    behavior: str = "final_state",
    behavior_states: jax.Array | None = None,
) -> Episodes:
    """Runs one episode per row of ``params`` (B, P) with reset keys ``keys`` (B,)."""

    def one_episode(flat, key):
        reset_key, sample_key = jax.random.split(key)
        state = env.reset(reset_key)
        sample_step = jax.random.randint(sample_key, (), 0, episode_length)
        obs_size = state.obs.shape[-1]
        carry = dict(
            state=state,
            alive=jnp.ones((), bool),
            total=jnp.zeros(()),
            descriptor=state.info["descriptor"],
            sums={m.name: jnp.zeros(()) for m in metric_specs if m.episode == "sum"},
            finals={m.name: state.metrics[m.key] for m in metric_specs if m.episode == "final"},
            steps=jnp.zeros((), jnp.int32),
            obs_dev_sum=jnp.zeros(obs_size),
            obs_dev_sq_sum=jnp.zeros(obs_size),
            obs_count=jnp.zeros(()),
            nonfinite=jnp.zeros((), bool),
            sample=state.obs,
        )

        def step(carry, t):
            state, alive = carry["state"], carry["alive"]
            obs = state.obs
            obs_ok = alive & jnp.all(jnp.isfinite(obs))
            action = policy.act(flat, obs, stats)
            nxt = env.step(state, action)
            live = alive.astype(jnp.float32)
            deviation = obs - stats.mean
            reward_ok = jnp.isfinite(nxt.reward)
            new = dict(
                state=nxt,
                alive=alive & (nxt.done == 0),
                total=carry["total"] + jnp.where(alive, nxt.reward, 0.0),
                descriptor=jnp.where(alive, nxt.info["descriptor"], carry["descriptor"]),
                sums={
                    m.name: carry["sums"][m.name] + live * nxt.metrics[m.key]
                    for m in metric_specs
                    if m.episode == "sum"
                },
                finals={
                    m.name: jnp.where(alive, nxt.metrics[m.key], carry["finals"][m.name])
                    for m in metric_specs
                    if m.episode == "final"
                },
                steps=carry["steps"] + alive.astype(jnp.int32),
                obs_dev_sum=carry["obs_dev_sum"] + jnp.where(obs_ok, deviation, 0.0),
                obs_dev_sq_sum=carry["obs_dev_sq_sum"] + jnp.where(obs_ok, deviation**2, 0.0),
                obs_count=carry["obs_count"] + obs_ok.astype(jnp.float32),
                nonfinite=carry["nonfinite"] | (alive & ~(reward_ok & jnp.all(jnp.isfinite(obs)))),
                sample=jnp.where(obs_ok & (t == sample_step), obs, carry["sample"]),
            )
            return new, None

        carry, _ = jax.lax.scan(step, carry, jnp.arange(episode_length))
        extras = [
            carry["sums"][m.name] if m.episode == "sum" else carry["finals"][m.name] for m in metric_specs
        ]
        return carry, jnp.stack(extras) if extras else jnp.zeros((0,))

    carry, extras = jax.vmap(one_episode)(params, keys)
    if behavior == "action":
        descriptors = action_descriptors(policy, params, stats, behavior_states)
    else:
        descriptors = carry["descriptor"]
    # A simulator that blew up may leave a finite reward but an infinite behaviour, or
    # observations so large that their squares overflow: such episodes are non-finite
    # too, and the latter are kept out of the observation statistics.
    obs_sums_ok = jnp.all(jnp.isfinite(carry["obs_dev_sum"]), -1) & jnp.all(jnp.isfinite(carry["obs_dev_sq_sum"]), -1)
    nonfinite = carry["nonfinite"] | ~jnp.all(jnp.isfinite(descriptors), -1) | ~obs_sums_ok
    returns = jnp.where(nonfinite, jnp.nan, carry["total"])
    return Episodes(
        returns=returns,
        descriptors=descriptors,
        extras=extras,
        steps=carry["steps"],
        obs_dev_sum=jnp.sum(jnp.where(obs_sums_ok[:, None], carry["obs_dev_sum"], 0.0), 0),
        obs_dev_sq_sum=jnp.sum(jnp.where(obs_sums_ok[:, None], carry["obs_dev_sq_sum"], 0.0), 0),
        obs_count=jnp.sum(jnp.where(obs_sums_ok, carry["obs_count"], 0.0)),
        nonfinite=nonfinite,
        samples=carry["sample"],
    )


def action_descriptors(policy: Policy, params: jax.Array, stats: ObsStats, states: jax.Array) -> jax.Array:
    """§4.3's action-based behaviour: actions on ``states`` (S, obs), concatenated (B, S·a)."""

    def one(flat):
        return jax.vmap(lambda s: policy.act(flat, s, stats))(states).reshape(-1)

    return jax.vmap(one)(params)
