"""The policy: a deterministic tanh MLP over normalised observations, as flat vectors.

ES perturbs parameters as one flat vector per policy (paper Eq. 5), so the network's
parameter pytree is ravelled once (``jax.flatten_util.ravel_pytree``) and every policy in
the archive, every parent and every perturbation is a row of a (N, P) array.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

# Normalised observations are clipped, as the OpenAI-ES reference does, so that one
# outlying state cannot saturate every tanh unit.
OBS_CLIP = 5.0


class MLP(nn.Module):
    """``len(hidden_sizes)`` tanh layers, then a tanh output layer: actions in [-1, 1]."""

    hidden_sizes: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs
        for size in self.hidden_sizes:
            x = nn.tanh(nn.Dense(size)(x))
        return nn.tanh(nn.Dense(self.action_size)(x))


@flax.struct.dataclass
class ObsStats:
    """Running mean and spread of the observations, for normalisation (frozen within a generation).

    Kept as (count, mean, sum of squared deviations from the mean), merged with Chan et
    al.'s parallel update, rather than as raw sums of x and x²: in float32,
    E[x²] − E[x]² cancels catastrophically for an observation whose mean is large
    against its spread (a height of 0.55 ± 0.01 loses every digit of its variance), and
    raw sums over hundreds of millions of steps lose the later batches' increments.
    """

    count: jax.Array  # () number of observations
    mean: jax.Array  # (obs_size,)
    sq_dev: jax.Array  # (obs_size,) sum of squared deviations from ``mean``

    @classmethod
    def create(cls, obs_size: int) -> ObsStats:
        # One pseudo-observation of 0 with unit variance keeps the first std finite.
        return cls(jnp.ones(()), jnp.zeros(obs_size), jnp.ones(obs_size))

    def mean_std(self, std_floor: float = 1e-2) -> tuple[jax.Array, jax.Array]:
        var = jnp.maximum(self.sq_dev / self.count, 0.0)
        return self.mean, jnp.maximum(jnp.sqrt(var), std_floor)

    def merge(self, dev_sum: jax.Array, dev_sq_sum: jax.Array, count: jax.Array) -> ObsStats:
        """Adds ``count`` observations given as sums of ``x − self.mean`` and of its square.

        Sums of deviations from the current mean stay small, so nothing cancels. With
        N = n + m and S1, S2 those sums: mean' = mean + S1/N and
        sq_dev' = sq_dev + S2 − S1²/N (the squared deviations of all N observations from
        mean').
        """
        total = self.count + count
        shift = dev_sum / total
        sq_dev = self.sq_dev + dev_sq_sum - dev_sum * shift
        return ObsStats(total, self.mean + shift, jnp.maximum(sq_dev, 0.0))


@flax.struct.dataclass
class Policy:
    """A network and the map between its flat parameter vector and its pytree."""

    num_params: int = flax.struct.field(pytree_node=False)
    init_flat: Callable[[jax.Array], jax.Array] = flax.struct.field(pytree_node=False)
    act: Callable[[jax.Array, jax.Array, ObsStats], jax.Array] = flax.struct.field(pytree_node=False)


def count_params(obs_size: int, action_size: int, hidden_sizes: Sequence[int]) -> int:
    """The parameters of :func:`make_policy`'s network, counted from its shapes alone
    (``jax.eval_shape``: nothing is allocated, however large the network)."""
    network = MLP(tuple(hidden_sizes), action_size)
    shapes = jax.eval_shape(network.init, jax.random.key(0), jax.ShapeDtypeStruct((obs_size,), jnp.float32))
    return sum(math.prod(leaf.shape) for leaf in jax.tree.leaves(shapes))


def make_policy(obs_size: int, action_size: int, hidden_sizes: Sequence[int], normalize: bool = True) -> Policy:
    """Builds the MLP and its flat-vector ``init_flat(key)`` and ``act(flat, obs, stats)``."""
    network = MLP(tuple(hidden_sizes), action_size)
    template = network.init(jax.random.key(0), jnp.zeros(obs_size))
    flat_template, unravel = ravel_pytree(template)

    def init_flat(key: jax.Array) -> jax.Array:
        flat, _ = ravel_pytree(network.init(key, jnp.zeros(obs_size)))
        return flat

    def act(flat: jax.Array, obs: jax.Array, stats: ObsStats) -> jax.Array:
        if normalize:
            mean, std = stats.mean_std()
            obs = jnp.clip((obs - mean) / std, -OBS_CLIP, OBS_CLIP)
        return network.apply(unravel(flat), obs)

    return Policy(num_params=int(flat_template.shape[0]), init_flat=init_flat, act=act)
