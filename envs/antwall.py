"""AntWall, the deceptive task of the paper (§4.1), on Brax (MJX by default).

Brax's Ant faces a U-shaped wall that opens towards it; the goal (15, 0) lies behind the
wall. The per-step reward is minus the torso's distance to the goal, minus the control
cost, so a policy that follows the reward walks straight into the U and stays there
(about 11 m from the goal); reaching the goal means walking away from it first, around an arm.

Geometry, as DvD-ES's ``antwall.xml`` (``envs/assets/antwall.xml``, derived from Brax's
``ant.xml``): boxes at (4.5, ±1.7) of half-size (0.5, 0.3, 3) (the arms) and at (5, 0) of
half-size (0.3, 2, 3) (the back). DvD-ES draws its target marker at x = 12 but rewards
the distance to (15, 0); here the marker and the reward agree on (15, 0).

Choices the paper leaves open, taken here:

- episodes of 400 steps (as the public copy of DvD-ES's AntWall registers it, below) at
  Brax's Ant timing (dt = 0.05 s), so an episode is 20 s;
- no termination and no survival bonus: with a negative per-step reward, ending the
  episode early (by flipping over) would pay, a shortcut the task must not have;
- the observation is Brax's Ant observation with the torso's (x, y) in front, since the
  policy navigates (``observe_position=False`` gives Brax's own);
- control cost 0.5·‖a‖² per step, as Brax's Ant;
- the walls block the feet and the torso (collision groups in the XML).

The reward's scale, against the paper and the public code (checked for this env; the
paper's AntWall runs use it as it is, so it is stated here rather than changed):

- the paper (§4.1) says only that the reward "is a mixture of distance away from the target
  and costs for joint torques", with no weights and no episode length;
- DvD-ES's repository (jparkerholder/DvD_ES, every commit up to a5e6f66) ships
  ``simpleenvs/assets/antwall.xml`` but no AntWall env: its ``simpleenvs/__init__.py``
  registers only ``point-v0``. The one public AntWall env found for that XML (a copy of
  DvD-ES's ``simpleenvs`` package, ``antwall.py``: class ``AntWallEnv``) rewards
  −‖(15, 0) − torso (x, y)‖ per step with no torque cost, never terminates, and is
  registered as ``antwall-v0`` with 400 steps (its ``__init__.py``); its XML steps RK4 at
  0.01 s with 5 frames a step, as here 0.05 s a step. QD-RL's public code was not found.
- so the paper's weights are unknown, and its AntWall figures (−529 to −1 082 for the best
  policies) cannot be converted to this reward: an ant standing at the start scores
  −15·400 = −6 000 on the distance term alone (a random policy about −6 300 here), and one
  trapped in the U (about 11 m from the goal) about −4 400. Absolute AntWall rewards are
  not comparable with the paper's; orderings of algorithms, ``past_wall`` and
  ``reached_goal`` (the best policy within ``goal_radius`` = 1 m of the goal) are.

Descriptor: the torso's (x, y) (``State.info["descriptor"]``, every step). Task scores
(``eval_metrics``): the final distance to the goal (the archive's least is reported) and
whether the ant ended past the wall, beyond its far face x = 5.3 (the archive's most).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from brax import base
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from etils import epath

from edocs_jax.envs import quiet
from edocs_jax.envs.base import EpisodeMetric
from edocs_jax.envs.locomotion import BACKENDS, check_backend

ASSET = epath.Path(__file__).parent / "assets" / "antwall.xml"

# (centre x, centre y, half-size x, half-size y) of the three boxes, as in the XML.
WALLS = ((4.5, 1.7, 0.5, 0.3), (4.5, -1.7, 0.5, 0.3), (5.0, 0.0, 0.3, 2.0))
GOAL = (15.0, 0.0)
WALL_FAR_X = 5.3  # the back wall's far face: an ant beyond it got past the wall


class AntWall(PipelineEnv):
    """Brax's Ant before a U-shaped wall, goal behind it (paper §4.1; module docstring)."""

    episode_length = 400
    behavior = "final_state"
    # Final positions closer than 0.5 m are "the same place": offspring of a policy stuck
    # in the U compete with each other instead of evicting old archive members, while
    # places on either side of a wall arm (0.6 m thick) stay apart.
    insert_threshold = 0.5
    # A 30 m square around the start and the wall, holding the goal; grids clip to it.
    descriptor_bounds = ((-10.0, -15.0), (20.0, 15.0))
    # The coverage / QD-score grid (edocs_jax.qd): 0.5 m cells, the insertion distance.
    qd_grid = (60, 60)
    # Inside the bounds the torso is at most 29.2 m from the goal (the corners (-10, ±15)) and
    # the control cost at most 0.5·8 per step, so 400 steps score above -400·33.2 = -13 280.
    reward_floor = -13_300.0
    # reached_goal: the best policy ends within 1 m of (15, 0), the half-width of DvD-ES's
    # 2 m target marker. The paper's "optimal policy" of Figure 2 is read as this.
    goal_radius = 1.0
    eval_metrics = (
        EpisodeMetric("goal_distance", "goal_distance", episode="final", archive="min"),
        EpisodeMetric("past_wall", "past_wall", episode="final", archive="any"),
    )
    goal = GOAL
    walls = WALLS

    def __init__(
        self,
        backend: str = "mjx",
        ctrl_cost_weight: float = 0.5,
        reset_noise_scale: float = 0.1,
        observe_position: bool = True,
        **kwargs: Any,
    ):
        check_backend(backend, BACKENDS)
        with quiet.brax_loading():
            sys = mjcf.load(ASSET)
        n_frames = 5
        # The same per-backend settings as Brax's Ant.
        if backend in ("spring", "positional"):
            sys = sys.tree_replace({"opt.timestep": 0.005})
            n_frames = 10
        if backend == "mjx":
            sys = sys.tree_replace(
                {
                    "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
                    "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
                    "opt.iterations": 1,
                    "opt.ls_iterations": 4,
                }
            )
        if backend == "positional":
            sys = sys.replace(actuator=sys.actuator.replace(gear=200 * jnp.ones_like(sys.actuator.gear)))
        kwargs["n_frames"] = kwargs.get("n_frames", n_frames)
        super().__init__(sys=sys, backend=backend, **kwargs)
        self._ctrl_cost_weight = float(ctrl_cost_weight)
        self._reset_noise_scale = float(reset_noise_scale)
        self._observe_position = bool(observe_position)
        self._goal = jnp.asarray(GOAL, jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        """Brax's Ant reset: uniform noise on positions, normal noise on velocities."""
        rng_q, rng_qd = jax.random.split(rng)
        scale = self._reset_noise_scale
        q = self.sys.init_q + jax.random.uniform(rng_q, (self.sys.q_size(),), minval=-scale, maxval=scale)
        qd = scale * jax.random.normal(rng_qd, (self.sys.qd_size(),))
        return self.reset_to(q, qd)

    def reset_to(self, q: jax.Array, qd: jax.Array) -> State:
        """The state at joint positions ``q`` and velocities ``qd`` (for tests and replays)."""
        pipeline_state = self.pipeline_init(q, qd)
        xy = pipeline_state.x.pos[0, :2]
        zero = jnp.zeros(())
        metrics = {"reward_distance": zero, "reward_ctrl": zero, **self._task_metrics(xy)}
        return State(pipeline_state, self._get_obs(pipeline_state), zero, zero, metrics, {"descriptor": xy})

    def step(self, state: State, action: jax.Array) -> State:
        """One step: reward −‖goal − xy‖ − 0.5·‖a‖²; never terminates (module docstring)."""
        pipeline_state = self.pipeline_step(state.pipeline_state, action)
        xy = pipeline_state.x.pos[0, :2]
        distance = jnp.linalg.norm(self._goal - xy)
        ctrl_cost = self._ctrl_cost_weight * jnp.sum(jnp.square(action))
        # Updated, not rebuilt: wrappers (Brax's EpisodeWrapper) keep their own entries here.
        metrics = {**state.metrics, "reward_distance": -distance, "reward_ctrl": -ctrl_cost, **self._task_metrics(xy)}
        return state.replace(
            pipeline_state=pipeline_state,
            obs=self._get_obs(pipeline_state),
            reward=-distance - ctrl_cost,
            metrics=metrics,
            info={**state.info, "descriptor": xy},
        )

    def _task_metrics(self, xy: jax.Array) -> dict[str, jax.Array]:
        return {
            "goal_distance": jnp.linalg.norm(self._goal - xy),
            "past_wall": (xy[0] > WALL_FAR_X).astype(jnp.float32),
        }

    def _get_obs(self, pipeline_state: base.State) -> jax.Array:
        q = pipeline_state.q if self._observe_position else pipeline_state.q[2:]
        return jnp.concatenate([q, pipeline_state.qd])

    def draw(self, ax: Any) -> None:
        """Draws the walls (grey), the goal (gold star) and the start (black dot) on a matplotlib axis."""
        from matplotlib.patches import Rectangle

        for i, (cx, cy, hx, hy) in enumerate(WALLS):  # labelled once, for the legend
            ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, color="0.4", label=None if i else "wall"))
        ax.plot(*GOAL, marker="*", color="gold", markersize=16, markeredgecolor="k", linestyle="", label="goal")
        ax.plot(0.0, 0.0, marker="o", color="k", linestyle="", label="start")
        (x0, y0), (x1, y1) = self.descriptor_bounds
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
