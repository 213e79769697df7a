"""The bandits that choose λ, the weight of diversity in the reproduction objective:

- :mod:`~edocs_jax.bandits.ucb`: EDO-CS's UCB bandit (§3.4);
- :mod:`~edocs_jax.bandits.thompson`: DvD-ES's Thompson sampling.
"""

from edocs_jax.bandits import thompson, ucb

__all__ = ["thompson", "ucb"]
