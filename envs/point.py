"""Tiny pure-jnp point-mass tasks with the Brax Env contract, for fast CPU tests.

A point moves in the square [-1, 1]^2; its action in [-1, 1]^2 is a velocity, scaled by
``max_step`` per step. Walls are axis-aligned boxes; a move into a wall is undone axis by
axis, so the point slides along walls and never passes through one (a step is shorter
than the thinnest wall). The observation is the position, the descriptor the position too,
so the final-state behaviour is the final (x, y), as for the paper's locomotion tasks.

- ``PointMaze``: the deceptive task, a small AntWall (paper §4.1). The goal lies behind a
  U-shaped trap that opens towards the start; the return is how much closer to the goal
  the point ends, so following the reward alone walks into the trap.
- ``FourPeaks``: the multi-modal field of the paper's Figure 1: four optima in the
  centres of the four quadrants, of different heights; the per-step reward is the field
  at the point.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from edocs_jax.envs.base import EpisodeMetric


class PointMass(Env):
    """A point in [-1, 1]^2 driven by velocity actions, among axis-aligned box walls."""

    episode_length = 50
    behavior = "final_state"
    insert_threshold = 0.05
    descriptor_bounds = ((-1.0, -1.0), (1.0, 1.0))
    # The coverage / QD-score grid (edocs_jax.qd): cells of 0.1, the maze's insertion distance.
    qd_grid = (20, 20)

    def __init__(
        self,
        start: tuple[float, float] = (0.0, 0.0),
        walls: tuple[tuple[float, float, float, float], ...] = (),
        max_step: float = 0.1,
        start_noise: float = 0.01,
    ):
        # A wall is (x_low, y_low, x_high, y_high).
        self.start = jnp.asarray(start, jnp.float32)
        self.walls = tuple(walls)
        self._walls = jnp.asarray(walls, jnp.float32).reshape(-1, 4)
        self.max_step = float(max_step)
        self.start_noise = float(start_noise)

    # -- the task, overridden by subclasses -------------------------------------------
    def reward(self, position: jax.Array, previous: jax.Array) -> jax.Array:
        raise NotImplementedError

    def task_metrics(self, position: jax.Array) -> dict[str, jax.Array]:
        return {}

    # -- the Brax Env interface -------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        noise = jax.random.uniform(rng, (2,), minval=-1.0, maxval=1.0) * self.start_noise
        position = self.start + noise
        return State(
            pipeline_state=None,
            obs=position,
            reward=jnp.zeros(()),
            done=jnp.zeros(()),
            metrics=self.task_metrics(position),
            info={"descriptor": position},
        )

    def step(self, state: State, action: jax.Array) -> State:
        velocity = jnp.clip(action, -1.0, 1.0) * self.max_step
        position = self._move(state.obs, velocity)
        return state.replace(
            obs=position,
            reward=self.reward(position, state.obs),
            metrics=self.task_metrics(position),
            info={**state.info, "descriptor": position},
        )

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jnp"

    # -- motion -----------------------------------------------------------------------
    def inside_wall(self, position: jax.Array) -> jax.Array:
        """Whether ``position`` lies inside any wall (False when there are none)."""
        w = self._walls
        inside = (
            (position[0] >= w[:, 0]) & (position[0] <= w[:, 2])
            & (position[1] >= w[:, 1]) & (position[1] <= w[:, 3])
        )
        return jnp.any(inside)

    def _move(self, position: jax.Array, velocity: jax.Array) -> jax.Array:
        # Axis by axis: a blocked axis keeps its old coordinate, so the point slides.
        moved_x = position.at[0].add(velocity[0])
        moved_x = jnp.clip(moved_x, -1.0, 1.0)
        position = jnp.where(self.inside_wall(moved_x), position, moved_x)
        moved_y = position.at[1].add(velocity[1])
        moved_y = jnp.clip(moved_y, -1.0, 1.0)
        return jnp.where(self.inside_wall(moved_y), position, moved_y)

    def draw(self, ax: Any) -> None:
        """Draws the walls (grey boxes) onto a matplotlib axis."""
        from matplotlib.patches import Rectangle

        for i, (x0, y0, x1, y1) in enumerate(self.walls):  # labelled once, for the legend
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.4", label=None if i else "wall"))
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")


class PointMaze(PointMass):
    """The deceptive point maze: the start lies in the mouth of a U-shaped trap that
    opens towards it, and the goal lies behind the trap's back wall.

    Walls: the back of the U at x in [0.3, 0.4], y in [-0.5, 0.5], and two arms at |y| in
    [0.4, 0.5] reaching back to x = -0.6, past the start (-0.3, 0). The goal is (0.7, 0).

    The per-step reward is the progress towards the goal, d(t-1) - d(t), so an episode's
    return is d(0) - d(T): how much closer the point ends than it started, the final-distance
    fitness of the classic deceptive mazes of novelty search. Walking at the goal ends
    against the back wall, 0.4 from it (return about 0.6); reaching it (return about 1.0)
    means first walking away, out of the mouth and around an arm (about 26 steps of 50).
    """

    goal = (0.7, 0.0)
    # The colour scale of archive plots (edocs_jax.report.reward_norm), the same for every run:
    # a return d(0) - d(T) is at most d(0) = 1.0 (the start to the goal) and at least d(0)
    # minus the farthest corner's distance from the goal, about -0.97.
    reward_scale = (-1.0, 1.0)
    # Ending 0.1 apart is a different behaviour; finer thresholds fill the archive with
    # near-copies of the trapped policy and slow the escape.
    insert_threshold = 0.1
    # Every point within 0.25 of the goal lies behind the back wall (x > 0.45): reaching
    # this region means the trap was escaped.
    goal_radius = 0.25
    # The return d(0) - d(T) is at least 1.0 - 1.97 (the start is 1.0 from the goal, no point
    # of the square is farther than 1.97 from it), so every QD-score term is positive.
    reward_floor = -1.0
    # The back wall's far face: a point beyond it got around the trap (as AntWall's past_wall),
    # whether or not it also reached the goal.
    wall_far_x = 0.4
    eval_metrics = (
        EpisodeMetric("goal_distance", "goal_distance", episode="final", archive="min"),
        EpisodeMetric("reached_goal", "reached_goal", episode="final", archive="any"),
        EpisodeMetric("past_wall", "past_wall", episode="final", archive="any"),
    )

    def __init__(self, **options: Any):
        walls = (
            (0.30, -0.50, 0.40, 0.50),  # back of the U, between the start and the goal
            (-0.60, 0.40, 0.40, 0.50),  # upper arm
            (-0.60, -0.50, 0.40, -0.40),  # lower arm
        )
        super().__init__(start=(-0.3, 0.0), walls=walls, **options)
        self._goal = jnp.asarray(self.goal, jnp.float32)

    def distance(self, position: jax.Array) -> jax.Array:
        return jnp.linalg.norm(self._goal - position)

    def reward(self, position: jax.Array, previous: jax.Array) -> jax.Array:
        return self.distance(previous) - self.distance(position)

    def task_metrics(self, position: jax.Array) -> dict[str, jax.Array]:
        distance = self.distance(position)
        return {
            "goal_distance": distance,
            "reached_goal": (distance < self.goal_radius).astype(jnp.float32),
            "past_wall": (position[0] > self.wall_far_x).astype(jnp.float32),
        }

    def draw(self, ax: Any) -> None:
        super().draw(ax)
        ax.plot(*self.goal, marker="*", color="gold", markersize=16, markeredgecolor="k", linestyle="", label="goal")
        ax.plot(*self.start.tolist(), marker="o", color="k", linestyle="", label="start")


class FourPeaks(PointMass):
    """Four Gaussian optima of heights 1, 0.8, 0.6 and 0.4 at (+-0.5, +-0.5) (Figure 1).

    The highest peak is in the lower-right quadrant, as in the paper's figure; a set of
    policies is good when it holds a policy near every peak.
    """

    centres = ((0.5, -0.5), (-0.5, -0.5), (-0.5, 0.5), (0.5, 0.5))
    heights = (1.0, 0.8, 0.6, 0.4)
    width = 0.2
    reward_floor = 0.0  # the field is positive everywhere

    def __init__(self, **options: Any):
        super().__init__(start=(0.0, 0.0), walls=(), **options)
        self._centres = jnp.asarray(self.centres, jnp.float32)
        self._heights = jnp.asarray(self.heights, jnp.float32)

    def field(self, position: jax.Array) -> jax.Array:
        squared = jnp.sum((position - self._centres) ** 2, axis=-1)
        return jnp.sum(self._heights * jnp.exp(-squared / (2 * self.width**2)))

    def reward(self, position: jax.Array, previous: jax.Array) -> jax.Array:
        return self.field(position)

    def draw(self, ax: Any) -> None:
        import numpy as np

        grid = np.linspace(-1, 1, 101)
        xs, ys = np.meshgrid(grid, grid)
        points = jnp.stack([xs.ravel(), ys.ravel()], axis=-1)
        values = np.asarray(jax.vmap(self.field)(points)).reshape(xs.shape)
        ax.contourf(xs, ys, values, levels=20, cmap="Greys", alpha=0.5)
        super().draw(ax)
