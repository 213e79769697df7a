"""MuJoCo Playground's environments as tasks (``edocs_jax.envs.playground``).

- names: ``playground/<Name>`` for every name of Playground's registry (our list equals it), an
  unknown name refused in one line with the closest names, a missing Playground with how to
  install it;
- every registry name loads through the adapter or is refused in one line that says why, on a
  machine without the MuJoCo Menagerie's assets (pointed at an empty folder, so the test means
  the same where the assets are present): the 23 DeepMind Control envs that Playground builds on
  mujoco 3.17 load, ReacherEasy and ReacherHard are refused (``MjSpec.find_body``), the 29
  Menagerie robots are refused with where Playground looks for their assets, and Playground's own
  download is never started;
- the adapter: episode length and control step from the env's config, ``impl`` from the backend,
  the contract's shapes, a dict observation read at ``"state"``;
- descriptors against the physics itself: after every step of a rollout, MuJoCo's own forward
  kinematics (``mujoco.mj_kinematics``, on a ``MjData`` of the env's ``MjModel``, no MJX) puts the
  descriptor's body where the descriptor says;
- the foot-contact descriptor (``behavior="feet_contact"``): the contact test on constructed
  contacts, the running share against NumPy's cumulative mean, each foot's geoms by name, the
  shares of CheetahRun and WalkerWalk rollouts against MuJoCo's own collision detection (slow),
  the refusals,
  and a tiny EDO-CS run on WalkerWalk (slow, CI) whose archive lies in [0, 1]^2;
- the archive plot of 1-D descriptors (final x, a hopper's contact share) against the reward;
- training (slow: an MJX program compiles for a minute or more on a 2-core CPU): EDO-CS and
  Vanilla ES on CheetahRun, every algorithm for one iteration on PointMass (final (x, y)) and
  CartpoleBalance (the action characterization), a run stopped and resumed equal to the run
  through, and the command line's results folder.

Playground is an optional extra (``pip install -e ".[playground]"``); without it this module skips
(checked without importing Playground, whose imports take about 10 s).
"""

from __future__ import annotations

import functools
import importlib.util
import json

import pytest

if importlib.util.find_spec("mujoco_playground") is None:
    pytest.skip('MuJoCo Playground is not installed (pip install -e ".[playground]")', allow_module_level=True)

pytestmark = pytest.mark.extras

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import edocs_jax as e  # noqa: E402
from edocs_jax import envs  # noqa: E402
from edocs_jax.envs import playground, playground_tasks  # noqa: E402
from edocs_jax.selection import ALGORITHMS  # noqa: E402
from tests.helpers import assert_stopped_and_resumed_is_the_run_through  # noqa: E402

UNBUILDABLE = {"ReacherEasy", "ReacherHard"}  # MjSpec.find_body, which mujoco 3.17 lacks
TINY = dict(
    num_generations=4,  # two iterations of K = 2 parents
    generations_per_iteration=1,
    num_selected=2,
    archive_size=4,
    novelty_k=2,
    num_pairs=2,
    episode_length=6,
    hidden_sizes=(4,),
    kmeans_steps=3,
    kmeans_restarts=1,
    log_every=2,
    quiet=True,
)


@pytest.fixture(scope="module")
def registry():
    from mujoco_playground._src import registry

    return registry


@pytest.fixture
def no_menagerie(monkeypatch, tmp_path):
    """Playground's Menagerie folder is an absent one, and its download would fail the test."""
    from etils import epath
    from mujoco_playground._src import mjx_env

    def download() -> None:
        raise AssertionError("Playground's Menagerie download was started")

    monkeypatch.setattr(mjx_env, "MENAGERIE_PATH", epath.Path(tmp_path / "mujoco_menagerie"))
    monkeypatch.setattr(mjx_env, "ensure_menagerie_exists", download)
    return tmp_path / "mujoco_menagerie"


@functools.cache
def task(name: str, **options) -> playground.PlaygroundTask:
    """One adapter per name and options for the whole module: building one loads its MjModel."""
    return envs.make(f"playground/{name}", verbose=False, **options)


# -- names --------------------------------------------------------------------------------------


def test_the_names_are_playgrounds_registry_in_one_form(registry):
    assert playground_tasks.ALL_ENVS == tuple(registry.ALL_ENVS)
    assert len(playground_tasks.ALL_ENVS) == 54
    listed = envs.names()
    assert {f"playground/{n}" for n in registry.ALL_ENVS} <= set(listed)
    assert "point_maze" in listed and "antwall" in listed  # ours stay listed first
    assert {f"playground/{n}" for n in registry.ALL_ENVS} <= envs.PHYSICS_TASKS
    assert playground_tasks.MENAGERIE == set(registry.locomotion.ALL_ENVS) | set(registry.manipulation.ALL_ENVS)


@pytest.mark.parametrize(("name", "suggested"), [
    ("playground/CheetaRun", "'playground/CheetahRun'"),
    ("playground/cheetahrun", "'playground/CheetahRun'"),  # case aside
    ("playground/WalkerWlak", "'playground/WalkerWalk'"),
    ("CheetahRun", "'playground/CheetahRun'"),  # Playground's name without the prefix
])
def test_an_unknown_name_is_refused_in_one_line_with_the_closest_names(name, suggested):
    with pytest.raises(ValueError) as refused:
        envs.check_name(name)
    message = str(refused.value)
    assert "\n" not in message and f"did you mean {suggested}" in message, message
    with pytest.raises(ValueError, match="did you mean"):
        e.train(e.Config(env=name, **TINY))


def test_a_name_of_nothing_near_says_where_the_names_are():
    with pytest.raises(ValueError, match=r"^unknown Playground env 'playground/Zzz'; Playground's 54 envs are listed"):
        envs.check_name("playground/Zzz")
    with pytest.raises(ValueError, match=r"known envs: .*point_maze.*; Playground's envs are named playground/<Name>"):
        envs.check_name("hoper")  # a near miss of ours, not sent to Playground's HopperHop


def test_without_playground_a_playground_name_says_how_to_install_it(monkeypatch):
    monkeypatch.setattr(playground_tasks, "installed", lambda: False)
    assert playground_tasks.names() == ()
    installing = r'needs MuJoCo Playground, which is not installed: pip install -e "\.\[playground\]"'
    with pytest.raises(ValueError, match=installing):
        envs.make("playground/CheetahRun")


# -- loading ------------------------------------------------------------------------------------


def test_every_name_loads_or_is_refused_in_one_line_without_the_menagerie(registry, no_menagerie, capsys):
    loaded, refused = [], {}
    for name in registry.ALL_ENVS:
        try:
            loaded.append(playground.make(f"playground/{name}", verbose=False))
        except (RuntimeError, ValueError) as error:
            refused[name] = str(error)
    for name, message in refused.items():
        assert "\n" not in message, (name, message)
    assert set(refused) == set(playground_tasks.MENAGERIE) | UNBUILDABLE, sorted(refused)
    for name in playground_tasks.MENAGERIE:
        message = refused[name]
        assert message.startswith(f"playground/{name} needs the MuJoCo Menagerie's robot assets"), message
        assert str(no_menagerie) in message, message
        assert "git clone https://github.com/google-deepmind/mujoco_menagerie" in message, message
    for name in UNBUILDABLE:
        assert refused[name].startswith(f"playground/{name} cannot be built by Playground 0.2.0 on mujoco 3.17")
        assert "find_body" in refused[name]
    assert len(loaded) == 23 and all(t.name.removeprefix("playground/") in registry.dm_control_suite.ALL_ENVS
                                     for t in loaded)
    assert "Downloading" not in capsys.readouterr().out
    for t in loaded:  # every stated descriptor names a body of its model (the others: the action characterization)
        bare = t.name.removeprefix("playground/")
        assert t.behavior == ("final_state" if bare in playground_tasks.DESCRIPTORS else "action"), bare


def test_a_menagerie_robot_through_train_is_refused_in_one_line(no_menagerie):
    with pytest.raises(RuntimeError, match=r"^playground/Go1JoystickFlatTerrain needs the MuJoCo Menagerie's"):
        e.train(e.Config(env="playground/Go1JoystickFlatTerrain", **TINY))


def test_episode_length_and_control_step_come_from_the_env_config(registry):
    cheetah = task("CheetahRun")
    config = registry.get_default_config("CheetahRun")
    assert (cheetah.episode_length, cheetah.dt) == (config.episode_length, config.ctrl_dt) == (1000, 0.01)
    assert cheetah.unwrapped._config.impl == "jax"  # backend "mjx"
    assert envs.task_spec(cheetah).episode_length == 1000
    # The bounds are what the task's target speed (10 m/s) covers in one episode (10 s).
    assert cheetah.descriptor_bounds == ((-100.0,), (100.0,)) and cheetah.qd_grid == (50,)
    assert cheetah.reward_floor == 0.0 and cheetah.insert_threshold == 0.5
    short = task("CheetahRun", config_overrides=(("episode_length", 50),))
    assert short.episode_length == 50 and short.descriptor_bounds == ((-5.0,), (5.0,))
    swimmer = task("SwimmerSwimmer6")
    assert swimmer.dt == registry.get_default_config("SwimmerSwimmer6").ctrl_dt == 0.03
    assert swimmer.descriptor_bounds == ((-2.0, -2.0), (2.0, 2.0)) and swimmer.insert_threshold == pytest.approx(0.2)


def test_the_backend_sets_playgrounds_impl_and_others_are_refused():
    with pytest.raises(ValueError, match=r"^backend 'generalized' is invalid for .*mjx or mjx_warp"):
        envs.make("playground/PointMass", backend="generalized")
    with pytest.raises(ValueError, match="must not set 'impl'"):
        envs.make("playground/PointMass", config_overrides={"impl": "jax"})
    warp = envs.make("playground/CheetahRun", backend="mjx_warp", allow_cpu=True, max_worlds=64, verbose=False)
    config = warp.unwrapped._config
    assert config.impl == "warp" and warp.backend == "mjx_warp"
    assert config.naconmax >= 100_000 and config.njmax >= 100  # Playground's own pool, or larger for the batch


def test_an_env_without_a_descriptor_says_so_in_one_line_and_uses_the_action_characterization(capsys):
    cartpole = envs.make("playground/CartpoleBalance")
    line = capsys.readouterr().err.strip()
    assert line.startswith("note: playground/CartpoleBalance has no final-state descriptor") and "\n" not in line
    spec = envs.task_spec(cartpole)
    assert spec.behavior == "action" and spec.descriptor_bounds is None and spec.qd_grid is None
    assert spec.insert_threshold == pytest.approx(0.05 * np.sqrt(20 * cartpole.action_size))


@pytest.mark.parametrize("name", ["PointMass", "CheetahRun", "CartpoleBalance"])
def test_the_contract_holds(name):
    sizes = envs.check_contract(task(name))
    assert sizes == {"PointMass": (4, 2, 2), "CheetahRun": (17, 6, 1), "CartpoleBalance": (5, 1, 1)}[name]


def test_a_dict_observation_is_read_at_its_state_entry():
    """The Menagerie robots' observations are dicts; PointMass with such an observation stands in."""
    inner = task("PointMass").unwrapped

    class DictObs:
        def __init__(self, env):
            self._env = env

        def __getattr__(self, name):
            return getattr(self._env, name)

        def reset(self, rng):
            s = self._env.reset(rng)
            return s.replace(obs={"state": s.obs, "privileged_state": jnp.concatenate([s.obs, s.obs])})

        def step(self, state, action):
            assert set(state.obs) == {"state", "privileged_state"}  # the adapter hands the dict back
            s = self._env.step(state.replace(obs=state.obs["state"]), action)
            return s.replace(obs={"state": s.obs, "privileged_state": jnp.concatenate([s.obs, s.obs])})

    adapted = playground.PlaygroundTask(DictObs(inner), "PointMass", "mjx")
    assert envs.check_contract(adapted) == (4, 2, 2)
    state = jax.eval_shape(adapted.reset, jax.random.key(0))
    assert state.obs.shape == (4,) and state.info["playground_obs"]["privileged_state"].shape == (8,)

    class NoState(DictObs):
        def reset(self, rng):
            s = self._env.reset(rng)
            return s.replace(obs={"privileged_state": s.obs})

    with pytest.raises(ValueError, match=r"a dict without a 'state' entry \(it has \['privileged_state'\]\)"):
        envs.check_contract(playground.PlaygroundTask(NoState(inner), "PointMass", "mjx"))


# -- descriptors against the physics --------------------------------------------------------------


def rollout(env: playground.PlaygroundTask, steps: int, seed: int = 0):
    """``steps`` steps of random actions in [-1, 1]; the states of every step (jitted, once per env)."""

    @jax.jit
    def run(key):
        reset_key, action_key = jax.random.split(key)
        actions = jax.random.uniform(action_key, (steps, env.action_size), minval=-1.0, maxval=1.0)

        def body(state, action):
            nxt = env.step(state, action)
            return nxt, nxt

        first = env.reset(reset_key)
        return first, jax.lax.scan(body, first, actions)[1]

    return run(jax.random.key(seed))


def mujoco_position(env: playground.PlaygroundTask, qpos: np.ndarray, body: str) -> np.ndarray:
    """MuJoCo's own world position of ``body`` at ``qpos``: its C forward kinematics, no MJX."""
    model = env.unwrapped.mj_model
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(qpos, np.float64)
    mujoco.mj_kinematics(model, data)
    return data.body(body).xpos.copy()


def check_descriptor_against_mujoco(name: str, body: str, axes: list[int]) -> None:
    """The descriptor after each step is the body's world position as MuJoCo's kinematics computes
    it (``data.xpos``, what Brax's ``pipeline_state.x`` of the paper's tasks holds too): at the
    ``qpos`` the step's last physics substep started from, which for these one-substep envs
    (``sim_dt == ctrl_dt``) is the previous step's ``qpos``."""
    env = task(name)
    config = env.unwrapped._config
    assert config.sim_dt == config.ctrl_dt, "one physics substep per control step"
    steps = 10
    first, states = rollout(env, steps)
    descriptors = np.asarray(states.info["descriptor"])
    qpos = np.concatenate([np.asarray(first.pipeline_state.qpos)[None], np.asarray(states.pipeline_state.qpos)])
    assert descriptors.shape == (steps, len(axes)) and np.all(np.isfinite(descriptors))
    assert np.all(np.isfinite(np.asarray(states.obs))) and np.all(np.isfinite(np.asarray(states.reward)))
    reference = np.stack([mujoco_position(env, qpos[t], body)[axes] for t in range(steps)])
    np.testing.assert_allclose(descriptors, reference, atol=1e-5)
    # A reset may step the physics too (CheetahRun settles its start): its descriptor is the same
    # xpos, within a centimetre of the kinematics of the start's own qpos.
    start = mujoco_position(env, qpos[0], body)[axes]
    reset_xpos = np.asarray(first.pipeline_state.xpos)[env.unwrapped.mj_model.body(body).id, axes]
    np.testing.assert_array_equal(np.asarray(first.info["descriptor"]), reset_xpos)
    np.testing.assert_allclose(np.asarray(first.info["descriptor"]), start, atol=0.01)
    assert np.linalg.norm(descriptors[-1] - start) > 1e-4  # the body moved: the comparison is not of two constants
    low, high = env.descriptor_bounds
    assert np.all(descriptors >= np.asarray(low)) and np.all(descriptors <= np.asarray(high))


def test_the_final_x_y_of_the_point_mass_is_where_mujoco_puts_it():
    check_descriptor_against_mujoco("PointMass", "pointmass", [0, 1])


@pytest.mark.slow
def test_the_final_x_of_the_cheetah_is_where_mujoco_puts_its_torso():
    check_descriptor_against_mujoco("CheetahRun", "torso", [0])


# -- the foot-contact descriptor ------------------------------------------------------------------


def contacts(pairs: list[tuple[int, int, float]]):
    """MJX's contact fields as ``feet_in_contact`` reads them: geom ids (n, 2) and ``dist`` (n,)."""
    import types

    return types.SimpleNamespace(geom=jnp.asarray([(a, b) for a, b, _ in pairs], jnp.int32).reshape(-1, 2),
                                 dist=jnp.asarray([d for _, _, d in pairs], jnp.float32))


def test_a_foot_touches_the_floor_when_a_contact_of_its_geoms_with_the_floor_has_no_gap():
    floor = 0
    geoms = np.array([[3, -1], [5, 6]], np.int32)  # foot 0: geom 3; foot 1: geoms 5 and 6 (padded with -1)
    cases = [
        ([(0, 3, -0.01)], [1, 0]),  # floor first, penetrating
        ([(3, 0, 0.0)], [1, 0]),  # floor second; touching at exactly 0 counts (QDax's dist <= 0)
        ([(0, 3, 0.002)], [0, 0]),  # a gap: no contact
        ([(6, 0, -0.1), (0, 3, 0.5)], [0, 1]),  # the second foot's second geom
        ([(3, 5, -0.2)], [0, 0]),  # foot on foot, not on the floor
        ([(0, 4, -0.2), (0, -1, -0.3)], [0, 0]),  # another geom; the padding's -1 never matches
        ([(0, 5, -0.01), (0, 3, -0.02), (2, 6, -0.3)], [1, 1]),
        ([], [0, 0]),  # a model without contacts
    ]
    for pairs, expected in cases:
        found = playground_tasks.feet_in_contact(contacts(pairs), geoms, floor)
        assert found.dtype == jnp.float32 and found.tolist() == expected, (pairs, found)


@pytest.mark.parametrize(("name", "feet", "floor"), [
    ("WalkerWalk", [["left_foot"], ["right_foot"]], "floor"),
    ("CheetahRun", [["bfoot"], ["ffoot"]], "ground"),
    ("HopperHop", [["foot"]], "floor"),
    ("HumanoidRun", [["left_left_foot", "right_left_foot"], ["left_right_foot", "right_right_foot"]], "floor"),
])
def test_each_foot_is_the_geoms_of_its_body_and_the_descriptor_is_a_share_in_0_1(name, feet, floor):
    env = task(name, behavior="feet_contact")
    model = env.unwrapped.mj_model
    table, floor_id = env._feet
    assert [sorted(model.geom(int(g)).name for g in row if g >= 0) for row in table] == [sorted(f) for f in feet]
    assert model.geom(floor_id).name == floor and model.geom_type[floor_id] == mujoco.mjtGeom.mjGEOM_PLANE
    spec = envs.task_spec(env)
    count = len(feet)
    assert spec.behavior == "feet_contact" and spec.insert_threshold == 0.05 and spec.reward_floor == 0.0
    assert spec.descriptor_bounds == ((0.0,) * count, (1.0,) * count)
    assert spec.qd_grid == ((20, 20) if count == 2 else (50,))


def test_the_share_is_the_running_mean_of_the_steps_contacts_and_starts_at_zero(monkeypatch):
    """``feet_step`` against NumPy's cumulative mean, on a 0/1 contact sequence standing in for MJX's."""
    env = task("WalkerWalk", behavior="feet_contact")
    monkeypatch.setattr(env, "feet_contacts", lambda data: jnp.asarray(data, jnp.float32))
    sequence = np.array([[1, 0], [1, 1], [0, 0], [0, 1], [1, 1], [0, 0], [1, 0]], np.float32)
    info = {"feet_contact_steps": jnp.zeros(2), "feet_control_steps": jnp.zeros(())}
    shares = []
    for contact in sequence:
        info = env.feet_step(info, contact)
        shares.append(np.asarray(info["descriptor"]))
    reference = np.cumsum(sequence, 0) / np.arange(1, len(sequence) + 1)[:, None]
    np.testing.assert_allclose(np.stack(shares), reference, rtol=1e-6)
    np.testing.assert_allclose(shares[-1], [4 / 7, 3 / 7], rtol=1e-6)  # by hand: left 4 of 7 steps, right 3


def test_feet_contact_is_refused_in_one_line_where_the_env_has_no_feet():
    cases = [
        (dict(env="playground/PointMass"), r"invalid for playground/PointMass .*; its behaviours: 'final_state', "
                                           r"'action'$"),
        (dict(env="playground/CartpoleBalance"), r"invalid for playground/CartpoleBalance .*; its behaviours: "
                                                 r"'action'$"),
        (dict(env="antwall"), r"^Config.behavior = 'feet_contact' is invalid for 'antwall': it is for the Playground "
                              r"envs whose robot has feet \(playground/CheetahRun, .*playground/WalkerWalk\); "
                              r"antwall's behaviours: 'final_state', 'action'$"),
    ]
    for fields, pattern in cases:
        with pytest.raises(ValueError, match=pattern) as refused:
            e.Config(behavior="feet_contact", **fields, **TINY)
        assert "\n" not in str(refused.value)
    message = r"^behavior = 'feet_contact' is invalid for playground/PointMass \(feet_contact: the envs whose robot"
    with pytest.raises(ValueError, match=message):
        envs.make("playground/PointMass", behavior="feet_contact")
    with pytest.raises(ValueError, match=r"^behavior = 'final_state' is invalid for playground/CartpoleBalance; its"):
        envs.make("playground/CartpoleBalance", behavior="final_state")
    with pytest.raises(ValueError, match=r"invalid on backend 'mjx_warp' for playground/WalkerWalk: .*use backend"):
        envs.make("playground/WalkerWalk", behavior="feet_contact", backend="mjx_warp", allow_cpu=True)
    # An unknown name keeps its "did you mean" (train's), and an env object must compute the shares itself.
    assert e.Config(env="playground/WalkerWlak", behavior="feet_contact", **TINY).behavior == "feet_contact"
    with pytest.raises(ValueError, match=r"^Config.behavior = 'feet_contact' is invalid for this env: .*"
                                         r"\(env.behavior is 'final_state'\)"):
        e.train(e.Config(env="my_cheetah", behavior="feet_contact", **TINY), env=task("CheetahRun"))


def last_substep_starts(env: playground.PlaygroundTask, steps: int, seed: int = 0):
    """A rollout of random actions, as :func:`rollout`, and for each step the ``qpos`` its last
    physics substep started from: the previous step's data stepped ``n_substeps - 1`` substeps
    by Playground's own ``mjx_env.step`` (the previous step's ``qpos`` itself for one substep)."""
    from mujoco_playground._src import mjx_env

    inner = env.unwrapped
    substeps = int(inner.n_substeps)

    @jax.jit
    def run(key):
        reset_key, action_key = jax.random.split(key)
        actions = jax.random.uniform(action_key, (steps, env.action_size), minval=-1.0, maxval=1.0)

        def body(state, action):
            start = mjx_env.step(inner.mjx_model, state.pipeline_state, action, substeps - 1).qpos
            nxt = env.step(state, action)
            return nxt, (nxt, start)

        first = env.reset(reset_key)
        return first, *jax.lax.scan(body, first, actions)[1]

    return run(jax.random.key(seed))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["CheetahRun", "WalkerWalk"])
def test_the_contact_shares_are_mujocos_own_contacts_averaged(name):
    """After each step of a rollout, the shares are the running mean of MuJoCo's own collision
    detection (``mujoco.mj_forward`` on a ``MjData`` of the env's ``MjModel``, no MJX): a foot
    touches when MuJoCo reports a contact of one of its geoms with the floor at ``dist <= 0``. As
    the descriptor's position (:func:`check_descriptor_against_mujoco`), MJX's contacts after a
    step are those of the ``qpos`` its last physics substep started from (CheetahRun: one
    substep a step; WalkerWalk: ten)."""
    env = task(name, behavior="feet_contact")
    steps = 40
    first, states, starts = last_substep_starts(env, steps)
    assert np.asarray(first.info["descriptor"]).tolist() == [0.0, 0.0]  # a reset starts the shares afresh
    assert np.asarray(first.info["feet_control_steps"]) == 0.0
    shares = np.asarray(states.info["descriptor"])
    model = env.unwrapped.mj_model
    table, floor = env._feet
    data = mujoco.MjData(model)
    reference = np.zeros((steps, len(table)))
    for t in range(steps):
        data.qpos[:] = np.asarray(starts[t], np.float64)
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            for foot, geoms in enumerate(table):
                if floor in pair and pair & {int(g) for g in geoms if g >= 0} and c.dist <= 0:
                    reference[t, foot] = 1.0
    assert 0 < reference.sum() < reference.size, "some steps on the floor and some off: not two constants"
    np.testing.assert_allclose(shares, np.cumsum(reference, 0) / np.arange(1, steps + 1)[:, None], atol=1e-6)
    assert np.asarray(states.info["feet_control_steps"])[-1] == steps


@pytest.mark.slow  # CI trains WalkerWalk by its feet through the command line instead (below)
def test_edocs_trains_walker_walk_by_its_feet_contacts():
    result = trained("WalkerWalk", "edocs", behavior="feet_contact")
    assert result.config.behavior == "feet_contact" and result.config.insert_threshold == 0.05
    valid = np.asarray(result.archive.valid)
    descriptors = np.asarray(result.archive.descriptors)[valid]
    assert descriptors.shape[1] == 2 and np.all((descriptors >= 0) & (descriptors <= 1))
    # Shares of a 6-step episode: whole sixths.
    np.testing.assert_allclose(descriptors * 6, np.round(descriptors * 6), atol=1e-5)
    m = result.metrics
    assert np.all(np.isfinite(m["coverage"])) and np.all(np.isfinite(m["qd_score"]))
    assert np.all(m["coverage"] > 0)


# -- the archive plot of 1-D descriptors -----------------------------------------------------------


@pytest.mark.parametrize(("name", "behavior", "label"), [
    ("CheetahRun", None, "behaviour (final x)"),
    ("HopperHop", "feet_contact", "behaviour (contact share of foot)"),
])
def test_a_1d_archive_is_drawn_as_its_descriptor_against_the_reward(name, behavior, label):
    import types

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import report

    env = task(name, **({"behavior": behavior} if behavior else {}))
    (low,), (high,) = env.descriptor_bounds
    descriptors = np.array([[low], [0.25 * high], [high], [0.5 * high], [0.1 * high]], np.float32)
    rewards = np.array([3.0, 1.0, 2.0, 9.0, 5.0])
    valid = np.array([True, True, True, True, False])  # the last slot is empty: not drawn
    archive = types.SimpleNamespace(valid=valid, descriptors=descriptors, rewards=rewards)
    fig = report.archive_figure(archive, env)
    ax = fig.axes[0]
    points, ring = ax.collections[-2], ax.collections[-1]
    np.testing.assert_allclose(points.get_offsets(), np.stack([descriptors[valid, 0], rewards[valid]], 1))
    np.testing.assert_allclose(ring.get_offsets(), [[0.5 * high, 9.0]])  # the best policy
    pad = 0.05 * (high - low)
    np.testing.assert_allclose(ax.get_xlim(), (low - pad, high + pad))  # the bounds, with room for their markers
    y0, y1 = ax.get_ylim()
    assert y0 < 1.0 and y1 > 9.0  # every reward inside
    assert ax.get_xlabel() == label and ax.get_ylabel() == "episode reward"
    assert ax.get_title() == "archive: 4 policies in the archive"
    assert (any(line.get_label() == "origin" for line in ax.get_lines())) == (behavior is None)
    assert report.plot_archive(archive, env).startswith(b"\x89PNG")
    plt.close("all")


def test_a_2d_feet_contact_archive_is_framed_by_the_unit_square():
    import types

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edocs_jax import report

    env = task("WalkerWalk", behavior="feet_contact")
    descriptors = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]], np.float32)
    archive = types.SimpleNamespace(valid=np.ones(3, bool), descriptors=descriptors, rewards=np.array([1.0, 2.0, 0.5]))
    fig = report.archive_figure(archive, env)
    ax = fig.axes[0]
    np.testing.assert_allclose(ax.collections[-2].get_offsets(), descriptors)
    (frame,) = ax.patches
    assert frame.get_label() == "descriptor bounds" and (frame.get_x(), frame.get_y()) == (0.0, 0.0)
    assert (frame.get_width(), frame.get_height()) == (1.0, 1.0)
    np.testing.assert_allclose([*ax.get_xlim(), *ax.get_ylim()], [-0.05, 1.05, -0.05, 1.05])
    assert ax.get_xlabel() == "behaviour 1 (contact share of left_foot)"
    assert ax.get_ylabel() == "behaviour 2 (contact share of right_foot)"
    assert not any(line.get_label() == "origin" for line in ax.get_lines())  # shares have no start point
    plt.close("all")


# -- training -----------------------------------------------------------------------------------


@functools.cache
def trained(env: str, algo: str, **options) -> e.TrainResult:
    return e.train(e.Config(env=f"playground/{env}", algo=algo, **{**TINY, **dict(options)}))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["edocs", "vanilla_es"])
def test_edocs_and_vanilla_es_train_on_cheetah_run(algo):
    result = trained("CheetahRun", algo)
    assert result.config.env == "playground/CheetahRun" and result.config.behavior == "final_state"
    m = result.metrics
    for key in ("best_reward", "mean_reward", "archive_size", "coverage", "qd_score"):
        assert np.all(np.isfinite(m[key])), key
    valid = np.asarray(result.archive.valid)
    descriptors = np.asarray(result.archive.descriptors)[valid]
    # Six steps of 0.01 s: the torso ends within centimetres of its start, and the rewards are DM Control's.
    assert descriptors.shape[1] == 1 and np.all(np.abs(descriptors) < 0.5)
    assert np.all((np.asarray(result.archive.rewards)[valid] >= 0) & (np.asarray(result.archive.rewards)[valid] <= 6))


# Under ``-m slow`` (about 50 s each on 2 cores, nearly all of it compiling); CI trains a
# Playground env through the command line's test below.
@pytest.mark.slow
@pytest.mark.parametrize(("env", "algo"), [(env, algo) for env in ("PointMass", "CartpoleBalance")
                                           for algo in sorted(ALGORITHMS)])
def test_every_algorithm_runs_an_iteration(env, algo):
    """One iteration of K = 2 parents (T'·K = 2 generations); a one-parent algorithm runs them as two."""
    parents = ALGORITHMS[algo].num_parents(e.Config(algo=algo, **TINY))
    if env == "CartpoleBalance" and algo == "me_es":  # as the paper, ME-ES is left out of the action tasks
        with pytest.raises(ValueError, match=r"^me_es needs a grid of at least 2 cells per behaviour dimension"):
            trained(env, algo, num_generations=2)
        return
    result = trained(env, algo, num_generations=2)
    m = result.metrics
    assert m["iteration"].tolist() == list(range(1, 2 // parents + 1))
    for key in ("best_reward", "mean_reward", "archive_size", "env_steps"):
        assert np.all(np.isfinite(m[key])), key
    if env == "PointMass":
        assert "coverage" in m and np.all(np.isfinite(m["qd_score"]))
        descriptors = np.asarray(result.archive.descriptors)[np.asarray(result.archive.valid)]
        assert np.all(np.abs(descriptors) <= 0.3 + 0.02)  # inside the arena's walls
    else:
        assert result.config.behavior == "action" and "coverage" not in m


@pytest.mark.slow
def test_a_run_stopped_and_resumed_equals_the_run_through(tmp_path):
    config = e.Config(env="playground/PointMass", algo="edocs", **{**TINY, "num_generations": 8}, checkpoint_every=2)
    assert_stopped_and_resumed_is_the_run_through(config, tmp_path, stop_at=2)


@pytest.mark.slow
@pytest.mark.ci
def test_the_command_line_trains_a_playground_env_and_writes_its_results_folder(tmp_path, capsys):
    from edocs_jax import cli

    argv = ["--env", "playground/WalkerWalk", "--behavior", "feet_contact", "--results-dir", str(tmp_path),
            "--compare", "none", "--num-generations", "4", "--generations-per-iteration", "1", "--num-selected", "2",
            "--archive-size", "4", "--novelty-k", "2", "--num-pairs", "2", "--episode-length", "6",
            "--hidden-sizes", "4", "--log-every", "2"]
    out = cli.run(argv)
    assert out.is_relative_to(tmp_path)
    for name in ("archive.json", "metrics.json", "archive.png", "curve.png"):
        assert (out / name).is_file(), name
    archive = json.loads((out / "archive.json").read_text())
    assert archive["config"]["behavior"] == "feet_contact" and archive["config"]["insert_threshold"] == 0.05
    descriptors = np.asarray(archive["descriptors"])
    assert descriptors.shape[1] == 2 and np.all((descriptors >= 0) & (descriptors <= 1))
    np.testing.assert_allclose(descriptors * 6, np.round(descriptors * 6), atol=1e-5)  # shares of 6 steps
    metrics = json.loads((out / "metrics.json").read_text())
    assert np.all(np.asarray(metrics["coverage"], float) > 0) and np.all(np.isfinite(metrics["qd_score"]))
