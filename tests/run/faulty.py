"""The faulty point maze of the reliability tests, importable by the child processes they start."""

import jax
import jax.numpy as jnp

from edocs_jax import envs


class FaultyEnv:
    """point_maze where 30 % of episodes go wrong at a random step: a NaN reward, NaN
    observations from then on, an infinite behaviour from then on, or one observation of
    1e30 (whose square overflows)."""

    fraction = 0.3

    def __init__(self):
        self.inner = envs.make("point_maze")

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, key):
        key, draw, at, kind = jax.random.split(key, 4)
        state = self.inner.reset(key)
        hit = jax.random.uniform(draw) < self.fraction
        bad_step = jnp.where(hit, jax.random.randint(at, (), 1, 15), -1)
        info = {**state.info, "t": jnp.zeros((), jnp.int32), "bad_step": bad_step,
                "kind": jax.random.randint(kind, (), 0, 4)}
        return state.replace(info=info)

    def step(self, state, action):
        nxt = self.inner.step(state, action)
        t = state.info["t"] + 1
        bad_step, kind = state.info["bad_step"], state.info["kind"]
        now, since = t == bad_step, (bad_step >= 0) & (t >= bad_step)
        obs = jnp.where(since & (kind == 1), jnp.nan, nxt.obs)
        obs = jnp.where(now & (kind == 3), 1e30, obs)
        descriptor = jnp.where(since & (kind == 2), jnp.inf, nxt.info["descriptor"])
        return nxt.replace(
            reward=jnp.where(now & (kind == 0), jnp.nan, nxt.reward),
            obs=obs,
            info={**nxt.info, "t": t, "descriptor": descriptor},
        )


ENV = FaultyEnv()
