"""The paper's settings per task as Config fields: ``paper_settings(env_name)``.

``Config.paper(env_name, **overrides)`` builds the Config from them.

From the paper (§4 and Appendix A.1, Tables 3 and 4), for every algorithm alike:

- K = 5 policies selected per iteration (the tables' "population size"), M = 2
  candidates per cluster, bandit arms λ ∈ {0, 0.5}, T = 3000 ES generations in all
  (every generation of every reproduced policy: 60 EDO-CS iterations of K = 5 policies
  at T' = 10, 300 Vanilla ES iterations; ``Config.num_generations``);
- per task, the archive size l, the generations per iteration T', the perturbation scale
  σ and the Adam step size η:

  ======================  ===  ==  ======  =====
  task                     l   T'    σ       η
  ======================  ===  ==  ======  =====
  antwall                  20  10  0.025   0.015
  halfcheetah_fwdbwd      100   5  0.03    0.02
  ant_fwdbwd              100  10  0.025   0.015
  hopper                   30   5  0.025   0.02
  walker2d                 30   5  0.025   0.03
  ant                      30  10  0.025   0.015
  humanoid                 20  10  0.0075  0.02
  ======================  ===  ==  ======  =====

- the behaviour characterization: the final (x, y) for AntWall and the FwdBwd tasks
  (§4.1, §4.2), actions on 20 sampled states for the four standard tasks (§4.3).

Not given by the paper (``Config``'s defaults, taken from the public code of DvD-ES,
NSR-ES and ME-ES; its docstring gives the source of each):

- 100 antithetic perturbation pairs per policy and generation; novelty k = 10;
- episodes of 1000 steps, 400 for AntWall (the registration of the public copy of DvD-ES's
  AntWall, ``edocs_jax.envs.antwall``);
- the policy, fitness shaping, observation normalisation, bandit constant and
  evaluation episodes are :class:`~edocs_jax.config.Config`'s defaults (a 32×32 tanh
  MLP, centered ranks, running mean/std, c = 2.83 (2·√2) on gains scaled to [-1, 1],
  one episode);
- the insertion threshold is the env's own (``edocs_jax.envs.task_spec``): 0.5 m for final
  positions, 0.05 RMS per action for the action characterization (``edocs_jax.envs.locomotion``).

The single-direction test tasks (``halfcheetah_fwd``, ``ant_bwd``, ...) get the values of
their robot's FwdBwd task, for users who train on one direction.

``overrides`` replace any field (``algo="nsr_es"``, ``seed=2016``, ``num_generations=...``).
Overriding ``behavior`` away from the task's needs ``insert_threshold`` too, since the
env's default threshold is in the units of the task's own characterization.
"""

from __future__ import annotations

from typing import Any

# K, M, the bandit's arms and the budget, the same for every task (§4).
COMMON: dict[str, Any] = {
    "num_selected": 5,
    "candidates_per_cluster": 2,
    "lambda_arms": (0.0, 0.5),
    "num_generations": 3000,
    "num_pairs": 100,
    "novelty_k": 10,
    "behavior_states": 20,
}

# Tables 3 and 4: l, T', σ, η; then the episode length and the behaviour characterization.
_TABLES: dict[str, tuple[int, int, float, float, int, str]] = {
    "antwall": (20, 10, 0.025, 0.015, 400, "final_state"),
    "halfcheetah_fwdbwd": (100, 5, 0.03, 0.02, 1000, "final_state"),
    "ant_fwdbwd": (100, 10, 0.025, 0.015, 1000, "final_state"),
    "hopper": (30, 5, 0.025, 0.02, 1000, "action"),
    "walker2d": (30, 5, 0.025, 0.03, 1000, "action"),
    "ant": (30, 10, 0.025, 0.015, 1000, "action"),
    "humanoid": (20, 10, 0.0075, 0.02, 1000, "action"),
}
# The single-direction test tasks borrow their robot's FwdBwd row.
for _robot in ("halfcheetah", "ant"):
    for _direction in ("fwd", "bwd"):
        _TABLES[f"{_robot}_{_direction}"] = _TABLES[f"{_robot}_fwdbwd"]

PAPER_TASKS: tuple[str, ...] = (
    "antwall",
    "halfcheetah_fwdbwd",
    "ant_fwdbwd",
    "hopper",
    "walker2d",
    "ant",
    "humanoid",
)
"""The tasks the paper trains on (§4), in its order."""


def tasks() -> tuple[str, ...]:
    """Every env name with a preset (the paper's tasks and their single-direction tests)."""
    return tuple(sorted(_TABLES))


def paper_settings(env_name: str) -> dict[str, Any]:
    """The Config fields the paper fixes for ``env_name`` (module docstring), as a dict."""
    if env_name not in _TABLES:
        raise ValueError(f"no paper preset for env {env_name!r}; presets exist for: {', '.join(tasks())}")
    archive_size, per_iteration, sigma, learning_rate, episode_length, behavior = _TABLES[env_name]
    return {
        "env": env_name,
        **COMMON,
        "archive_size": archive_size,
        "generations_per_iteration": per_iteration,
        "sigma": sigma,
        "learning_rate": learning_rate,
        "episode_length": episode_length,
        "behavior": behavior,
    }
