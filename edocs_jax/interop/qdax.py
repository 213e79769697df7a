"""Our archives as QDax MAP-Elites repertoires and back, and a QDax scoring function built on our rollout.

QDax (Chalumeau, Lim et al., ``qdax==0.5.0``, the ``qdax`` extra: ``pip install "edocs-jax[qdax]"``)
keeps a population in a ``MapElitesRepertoire``: C cells given by their centroids, cell j
holding one genotype, its fitness (shape (C, 1)) and its descriptor, an empty cell marked by
a fitness of −inf. Its ``qdax.utils.metrics.default_qd_metrics(repertoire, qd_offset)``
reports

- ``coverage`` = 100 · (filled cells) / C, and
- ``qd_score`` = Σ over filled cells (fitness + ``qd_offset``),

the figures :mod:`edocs_jax.qd` computes on our archives with ``qd_offset`` = −``reward_floor``.

:func:`to_qdax_repertoire` places an archive's valid policies into the task's grid
(``TaskSpec.qd_grid`` cells over ``TaskSpec.descriptor_bounds``), whose centroids come from
QDax's own ``compute_euclidean_centroids`` (in QDax's cell order: the first descriptor
dimension varies fastest, the transpose of our row-major order for two dimensions); each
cell keeps its best policy (the lowest slot among equal rewards), and the rest of the
grid stays empty at −inf. A descriptor's cell is the one :func:`edocs_jax.qd.grid_cells`
gives it, so that QDax's figures of the repertoire are ours: out-of-bounds descriptors go to
the nearest edge cell (as QDax's nearest-centroid lookup puts them), and a descriptor exactly
on a cell border goes to the upper cell, where QDax's ``get_cells_indices`` (the first of
two equally near centroids) may pick the other one. The descriptors are stored as they are,
not clipped. The archive's task scores (``Archive.extras``) travel as the repertoire's
``extra_scores``, keyed by the task's eval metric names.

:func:`from_qdax_repertoire` gives our archive arrays back: the filled cells in QDax's cell
order, their genotypes flattened (a pytree genotype row by row, in ``ravel_pytree``'s leaf
order), so that a QDax run's repertoire can seed one of ours, or be measured and plotted with
our tools. Converting an archive to a repertoire and back keeps each cell's best policy,
every array of it unchanged; a repertoire converted to an archive and back is the same
repertoire.

:func:`scoring_function` is a QDax ``scoring_fn`` (genotypes, key) -> (fitnesses,
descriptors, extra_scores) that runs each genotype for one episode through
:func:`edocs_jax.rollout.run_episodes`, exactly as our trainer evaluates a policy
(``edocs_jax.loop.evaluate`` with ``eval_episodes`` = 1), so that QDax's algorithms and
ours are scored by one function.

``qdax`` is imported only when one of these functions runs; this module never imports
``qdax.tasks.brax.v1`` (it needs ``brax.v1``, which Brax 0.14 does not have).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax import envs, qd
from edocs_jax.containers.archive import Archive
from edocs_jax.envs.base import STATE_BEHAVIORS
from edocs_jax.policy import ObsStats
from edocs_jax.rollout import run_episodes

if TYPE_CHECKING:  # the repertoire type, for annotations only: qdax stays an optional import
    from qdax.core.containers.mapelites_repertoire import MapElitesRepertoire

    from edocs_jax.state import Context

INSTALL_HINT = 'QDax is an optional extra of edocs-jax: pip install "edocs-jax[qdax]" (qdax==0.5.0)'

Bounds = tuple[tuple[float, ...], tuple[float, ...]]
ScoringFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array, dict[str, jax.Array]]]


def _repertoires() -> Any:
    """QDax's ``mapelites_repertoire`` module, or an ImportError that says how to install it."""
    try:
        from qdax.core.containers import mapelites_repertoire
    except ImportError as error:
        raise ImportError(f"{INSTALL_HINT} ({error})") from error
    return mapelites_repertoire


# -- the grid ------------------------------------------------------------------------------------


def grid_centroids(bounds: Bounds, cells: Sequence[int]) -> jax.Array:
    """(C, d) the centroids of the regular grid of ``cells`` over ``bounds``, in QDax's order,
    by QDax's ``compute_euclidean_centroids``."""
    low, high = (np.asarray(b, np.float32) for b in bounds)
    return _repertoires().compute_euclidean_centroids(tuple(int(c) for c in cells), low, high)


def qdax_cell_order(centroids: jax.Array, bounds: Bounds, cells: Sequence[int]) -> np.ndarray:
    """(C,) our row-major cell (:func:`edocs_jax.qd.grid_cells`) of each of QDax's centroids.

    A centroid lies at its cell's centre, so its cell is unambiguous; a ValueError when the
    centroids are not one per cell of the grid (another grid's, or a CVT's).
    """
    cells = tuple(int(c) for c in cells)
    order = np.asarray(qd.grid_cells(jnp.asarray(centroids, jnp.float32), bounds[0], bounds[1], cells))
    if order.shape != (math.prod(cells),) or len(set(order.tolist())) != order.size:
        raise ValueError(
            f"the repertoire's {len(order)} centroids are not one per cell of the {cells} grid over {bounds}"
        )
    return order


def task_grid(env: Any) -> tuple[Bounds, tuple[int, ...], float]:
    """The task's coverage / QD-score grid: its ``descriptor_bounds``, ``qd_grid`` and ``reward_floor``."""
    spec = envs.task_spec(env)
    if spec.descriptor_bounds is None or spec.qd_grid is None or spec.reward_floor is None:
        raise ValueError(
            f"{envs.label(env)} has no QD grid (descriptor_bounds, qd_grid and reward_floor): pass bounds= and cells="
        )
    return spec.descriptor_bounds, spec.qd_grid, spec.reward_floor


def _env_of(result: Any, env: Any) -> Any:
    if env is not None:
        return env
    from edocs_jax.program import make_env

    config = result.config
    if config.env not in envs.names():
        raise ValueError(
            f"the run's env {config.env!r} is not a registered name: pass the env object (env=) or bounds= and cells="
        )
    return make_env(config)


# -- our archive -> QDax -----------------------------------------------------------------------------


def to_qdax_repertoire(
    result: Any,
    env: Any = None,
    *,
    bounds: Bounds | None = None,
    cells: Sequence[int] | None = None,
    extra_names: Sequence[str] | None = None,
) -> MapElitesRepertoire:
    """A QDax ``MapElitesRepertoire`` of ``result``'s archive on the task's grid (module docstring).

    ``result``: a :class:`~edocs_jax.api.TrainResult` (or an :class:`~edocs_jax.containers.archive.Archive`,
    with ``bounds`` and ``cells`` given). ``env``: the run's env, by default made from
    ``result.config.env``; it gives the grid (``descriptor_bounds``, ``qd_grid``) and the names
    of the task scores, unless ``bounds``, ``cells`` and ``extra_names`` are given. Genotypes
    are the flat parameter vectors, (C, P); fitnesses (C, 1), −inf in empty cells; the
    descriptors of empty cells are 0, as in QDax's ``MapElitesRepertoire.init_default``.
    """
    archive = result if isinstance(result, Archive) else result.archive
    task_env = None
    if bounds is None or cells is None or extra_names is None:
        if env is not None or not isinstance(result, Archive):
            task_env = _env_of(result, env)
    if bounds is None or cells is None:
        if task_env is None:
            raise ValueError("to_qdax_repertoire of a bare Archive needs bounds= and cells= (or env=)")
        grid_bounds, grid_cells, _ = task_grid(task_env)
        bounds = grid_bounds if bounds is None else bounds
        cells = grid_cells if cells is None else cells
    if extra_names is None and task_env is not None:
        extra_names = [metric.name for metric in envs.task_spec(task_env).eval_metrics]
    cells = tuple(int(c) for c in cells)
    params = jnp.asarray(archive.params, jnp.float32)
    rewards = jnp.asarray(archive.rewards, jnp.float32)
    descriptors = jnp.asarray(archive.descriptors, jnp.float32)
    extras = jnp.asarray(archive.extras, jnp.float32)
    names = tuple(extra_names) if extra_names is not None else tuple(f"extra_{i}" for i in range(extras.shape[1]))
    if len(names) != extras.shape[1]:
        raise ValueError(f"extra_names has {len(names)} names for the archive's {extras.shape[1]} task scores")

    centroids = grid_centroids(bounds, cells)
    num_cells = centroids.shape[0]
    position = np.empty(num_cells, np.int32)  # our row-major cell -> QDax's index
    position[qdax_cell_order(centroids, bounds, cells)] = np.arange(num_cells, dtype=np.int32)

    ok = jnp.asarray(archive.valid, bool) & jnp.isfinite(rewards) & jnp.all(jnp.isfinite(descriptors), axis=-1)
    own_cell = qd.grid_cells(jnp.where(ok[:, None], descriptors, 0.0), bounds[0], bounds[1], cells)
    cell = jnp.where(ok, own_cell, num_cells)
    # By cell, then the best reward first, then the lowest slot: the first of each cell is its elite.
    slots = jnp.arange(rewards.shape[0])
    order = jnp.lexsort((slots, -jnp.where(ok, rewards, 0.0), cell))
    sorted_cell = cell[order]
    first = jnp.concatenate([jnp.ones((1,), bool), sorted_cell[1:] != sorted_cell[:-1]]) & (sorted_cell < num_cells)
    target = jnp.where(first, jnp.asarray(position)[jnp.minimum(sorted_cell, num_cells - 1)], num_cells)

    def scatter(default: jax.Array, values: jax.Array) -> jax.Array:
        return default.at[target].set(values[order], mode="drop")  # index num_cells: not an elite, dropped

    genotypes = scatter(jnp.zeros((num_cells, params.shape[1]), params.dtype), params)
    fitnesses = scatter(jnp.full((num_cells, 1), -jnp.inf, jnp.float32), rewards[:, None])
    placed = scatter(jnp.zeros((num_cells, descriptors.shape[1]), jnp.float32), descriptors)
    scores = {name: scatter(jnp.zeros((num_cells,), jnp.float32), extras[:, i]) for i, name in enumerate(names)}
    return _repertoires().MapElitesRepertoire(
        genotypes=genotypes,
        fitnesses=fitnesses,
        descriptors=placed,
        centroids=centroids,
        extra_scores=scores,
        keys_extra_scores=names,
    )


# -- QDax -> our archive -----------------------------------------------------------------------------


def flat_genotypes(genotypes: Any) -> jax.Array:
    """(C, P) each row of a genotype pytree (leaves (C, ...)) flattened as ``ravel_pytree`` flattens one."""
    leaves = jax.tree.leaves(genotypes)
    rows = leaves[0].shape[0]
    return jnp.concatenate([jnp.reshape(leaf, (rows, -1)) for leaf in leaves], axis=1)


def from_qdax_repertoire(
    repertoire: MapElitesRepertoire, capacity: int | None = None, extra_names: Sequence[str] | None = None
) -> Archive:
    """Our :class:`~edocs_jax.containers.archive.Archive` of a QDax repertoire's filled cells.

    The filled cells (fitness above −inf) take the first slots, in QDax's cell order, with
    insertion orders 0, 1, ...; the archive has ``capacity`` slots (by default one per cell),
    the rest empty as ``edocs_jax.containers.archive.init`` leaves them. ``extra_names``: the
    repertoire's extra scores that become the archive's task scores (``Archive.extras``), by
    default its ``keys_extra_scores`` in their order. A ValueError when ``capacity`` is below
    the filled cells.
    """
    fitnesses = jnp.reshape(jnp.asarray(repertoire.fitnesses, jnp.float32), (-1,))
    num_cells = fitnesses.shape[0]
    filled = fitnesses > -jnp.inf  # QDax's empty cell: fitness == -inf
    count = int(jnp.sum(filled))
    capacity = num_cells if capacity is None else int(capacity)
    if capacity < count:
        raise ValueError(f"capacity {capacity} is below the repertoire's {count} filled cells")
    names = tuple(repertoire.keys_extra_scores) if extra_names is None else tuple(extra_names)
    extras = (
        jnp.stack([jnp.reshape(jnp.asarray(repertoire.extra_scores[n], jnp.float32), (num_cells,)) for n in names], 1)
        if names
        else jnp.zeros((num_cells, 0), jnp.float32)
    )
    # Filled cells first (a stable sort keeps QDax's order among them), then padding.
    index = jnp.argsort(~filled, stable=True)
    index = jnp.concatenate([index, jnp.zeros((max(capacity - num_cells, 0),), index.dtype)])[:capacity]
    valid = (jnp.arange(capacity) < count)

    def take(values: jax.Array, empty: float) -> jax.Array:
        rows = values[index]
        mask = valid.reshape((capacity,) + (1,) * (rows.ndim - 1))
        return jnp.where(mask, rows, jnp.asarray(empty, rows.dtype))

    return Archive(
        params=take(flat_genotypes(repertoire.genotypes), 0.0),
        rewards=take(fitnesses, -jnp.inf),
        descriptors=take(jnp.asarray(repertoire.descriptors, jnp.float32), 0.0),
        extras=take(extras, 0.0),
        valid=valid,
        order=jnp.where(valid, jnp.arange(capacity, dtype=jnp.int32), 0),
        next_order=jnp.asarray(count, jnp.int32),
    )


# -- QDax's metrics and scoring -----------------------------------------------------------------------


def qdax_metrics(repertoire: MapElitesRepertoire, reward_floor: float) -> dict[str, jax.Array]:
    """QDax's own ``default_qd_metrics`` of ``repertoire`` with ``qd_offset`` = −``reward_floor``:
    ``coverage`` (percent), ``qd_score`` and ``max_fitness``."""
    try:
        from qdax.utils.metrics import default_qd_metrics
    except ImportError as error:
        raise ImportError(f"{INSTALL_HINT} ({error})") from error
    return default_qd_metrics(repertoire, -float(reward_floor))


def scoring_function(ctx: Context, stats: ObsStats | None = None) -> ScoringFn:
    """A QDax ``scoring_fn(genotypes, key) -> (fitnesses, descriptors, extra_scores)`` on our rollout.

    ``ctx``: a run's context (``edocs_jax.program.build(config)[0]``): its env, policy network
    and episode length. Each row of ``genotypes`` (B, P), a flat parameter vector, runs one
    episode from its own key of ``jax.random.split(key, B)``, through
    :func:`edocs_jax.rollout.run_episodes` with the observation statistics ``stats``
    (by default the fresh ones, mean 0 and spread 1, which the policy of
    ``normalize_observations=False`` ignores). Fitnesses (B,) are the episode returns, −inf
    for an episode that met a non-finite value (so QDax never adds it; its descriptor is then
    0); ``extra_scores`` holds the task's eval metrics by name and ``env_steps``, each
    episode's live steps.
    """
    if ctx.config.behavior not in STATE_BEHAVIORS:
        # The descriptor must be the env's (final state or feet contact): QDax's scoring has no behaviour states.
        raise ValueError(
            f"scoring_function needs a behaviour the env computes ({', '.join(STATE_BEHAVIORS)}), not "
            f"{ctx.config.behavior!r}"
        )
    stats = ObsStats.create(ctx.obs_size) if stats is None else stats
    metric_specs = ctx.spec.eval_metrics
    names = [metric.name for metric in metric_specs]

    def score(genotypes: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        flat = flat_genotypes(genotypes)
        keys = jax.random.split(key, flat.shape[0])
        episodes = run_episodes(
            ctx.env, ctx.policy, flat, stats, keys, ctx.config.episode_length, metric_specs, "final_state"
        )
        bad = episodes.nonfinite
        fitnesses = jnp.where(bad, -jnp.inf, episodes.returns)
        descriptors = jnp.where(bad[:, None], 0.0, episodes.descriptors)
        extra = {name: episodes.extras[:, i] for i, name in enumerate(names)}
        extra["env_steps"] = episodes.steps
        return fitnesses, descriptors, extra

    return score


def plot_repertoire(repertoire: MapElitesRepertoire, bounds: Bounds, **options: Any) -> tuple[Any, Any]:
    """QDax's ``plot_2d_map_elites_repertoire`` of a 2-D ``repertoire`` over ``bounds``.

    QDax 0.5.0's Voronoi helper sizes its far cells with ``ndarray.ptp``, which NumPy 2 removed;
    this hands it the same radius (the centroids' whole range) so that QDax's own drawing runs.

    Args:
        repertoire: a repertoire of 2-D descriptors (``to_qdax_repertoire``'s).
        bounds: the descriptor space's (low, high), each a pair; ``minval``/``maxval`` of the plot.
        **options: passed on to QDax's function (``vmin``, ``vmax``, ``ax``, ``title``...).

    Returns:
        QDax's (figure, axes).
    """
    import functools
    from unittest import mock

    try:
        from qdax.utils import plotting
    except ImportError as error:
        raise ImportError(f"{INSTALL_HINT} ({error})") from error
    centroids = np.asarray(repertoire.centroids)
    if centroids.shape[1] != 2:
        raise ValueError(f"plot_repertoire draws 2-D descriptors; this repertoire's are {centroids.shape[1]}-D")
    voronoi = functools.partial(plotting.get_voronoi_finite_polygons_2d, radius=float(np.ptp(centroids)))
    with mock.patch.object(plotting, "get_voronoi_finite_polygons_2d", voronoi):
        return plotting.plot_2d_map_elites_repertoire(
            centroids, repertoire.fitnesses, minval=np.asarray(bounds[0]), maxval=np.asarray(bounds[1]),
            repertoire_descriptors=repertoire.descriptors, **options)


__all__ = [
    "flat_genotypes",
    "from_qdax_repertoire",
    "grid_centroids",
    "plot_repertoire",
    "qdax_cell_order",
    "qdax_metrics",
    "scoring_function",
    "task_grid",
    "to_qdax_repertoire",
]
