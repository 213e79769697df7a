"""The containers of behaviours an algorithm keeps beside its policies:

- :mod:`~edocs_jax.containers.archive`: the loop's archive A of §3.1 (l slots of policies,
  their rewards, behaviours and task scores; the distance-threshold insertion);
- :mod:`~edocs_jax.containers.novelty`: Eq. (1)'s novelty against a reference;
- :mod:`~edocs_jax.containers.behavior_log`: the novelty log of NSR-ES and ME-ES;
- :mod:`~edocs_jax.containers.grid`: the MAP-Elites grid of CVT-ES and ME-ES, in the
  archive's slots.
"""

from edocs_jax.containers import archive, behavior_log, grid, novelty

__all__ = ["archive", "behavior_log", "grid", "novelty"]
