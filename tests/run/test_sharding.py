"""Several devices (``edocs_jax.sharding``): the perturbation batch split over a mesh.

The multi-device checks (marked slow; CI runs them) run in a subprocess with four forced host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=4``), since the flag must be set
before JAX starts and this process has started it already. That subprocess trains the
same tiny config on one device and on four and compares the archives, checks the
shardings the compiler chose for the rollouts, and reads the optimised program's
collectives: only returns, behaviours, the non-finite flags and a few sums may cross
devices, never a vector of P parameters.
"""

import json
import math
import os
import textwrap
from pathlib import Path

import jax
import pytest

from edocs_jax import Config, distributed, sharding
from edocs_jax.program import build
from tests.result_script import run_result_script

ROOT = Path(__file__).resolve().parents[2]

TINY = dict(
    env="point_maze",
    num_pairs=4,
    num_selected=2,
    archive_size=6,
    novelty_k=2,
    episode_length=10,
    hidden_sizes=(8,),
    num_generations=8,
    generations_per_iteration=2,
    log_every=2,
    quiet=True,
)

# -- in this process (one device) --------------------------------------------------------------


@pytest.mark.parametrize("value", [0, -1, True, 2.0, "4"])
def test_devices_must_be_none_or_a_positive_int(value):
    with pytest.raises(ValueError, match="Config.devices"):
        Config(devices=value)


def test_more_devices_than_visible_are_refused_with_the_valid_values():
    count = jax.device_count()
    with pytest.raises(ValueError, match=r"Config.devices = .* only \d+ device\(s\) are visible.*valid values"):
        build(Config(**TINY, devices=count + 1))


def test_one_device_is_the_program_without_a_mesh():
    ctx, _ = build(Config(**TINY, devices=1))
    assert ctx.mesh is None
    x = {"a": jax.numpy.ones(3)}
    assert sharding.shard_batch(None, x) is x and sharding.replicate(None, x) is x and sharding.place(None, x) is x


def test_device_counts_dividing_the_batch():
    assert sharding.valid_device_counts(16, 8) == [1, 2, 4, 8]
    assert sharding.valid_device_counts(1000, 8) == [1, 2, 4, 5, 8]


def test_the_environment_asks_for_several_hosts():
    assert not distributed.distributed_requested({})
    assert distributed.distributed_requested({"EDOCS_DISTRIBUTED": "1"})
    assert distributed.distributed_requested({"JAX_COORDINATOR_ADDRESS": "host0:1234"})
    assert not distributed.distributed_requested({"JAX_COORDINATOR_ADDRESS": "host0:1234", "EDOCS_DISTRIBUTED": "0"})
    with pytest.raises(ValueError, match="EDOCS_DISTRIBUTED"):
        distributed.distributed_requested({"EDOCS_DISTRIBUTED": "maybe"})
    assert not distributed.initialize_distributed({})  # nothing asked: nothing started


def test_devices_may_change_on_resume():
    """A checkpoint's signature agrees with the same run on four devices, and names a field
    that changes the computation (sigma)."""
    import dataclasses

    from edocs_jax import Config
    from edocs_jax.checkpoint import differences, run_signature
    from edocs_jax.program import build

    ctx, _ = build(Config(quiet=True))
    saved = run_signature(ctx)

    def now(**fields):
        return run_signature(dataclasses.replace(ctx, config=ctx.config.replace(**fields)))

    assert differences(saved, now(devices=4)) == []
    assert differences(saved, now(devices=4, sigma=0.5)) == ["Config.sigma: 0.05 in the checkpoint, 0.5 now"]


# -- in a subprocess with four host devices ---------------------------------------------------

SCRIPT = textwrap.dedent(
    """
    import glob, json, re, sys
    import jax, jax.numpy as jnp, numpy as np
    from jax.sharding import PartitionSpec
    import edocs_jax
    from edocs_jax import Config, loop, sharding
    from edocs_jax.policy import ObsStats
    from edocs_jax.rollout import run_episodes
    from edocs_jax.program import build

    tiny = json.loads(sys.argv[1])
    tiny["hidden_sizes"] = tuple(tiny["hidden_sizes"])
    dump = sys.argv[2]
    out = {"device_count": jax.device_count()}

    # The sharding the compiler chose for the perturbed parameters that the real loop rolls
    # out, reported at compile time by inspect_array_sharding.
    seen, run = [], {"devices": 1}
    def inspected(env, policy, params, *args, **kwargs):
        episodes = run_episodes(env, policy, params, *args, **kwargs)
        batch = params.shape[0]
        for name, x in (("params", params),):
            jax.debug.inspect_array_sharding(
                x, callback=lambda s, name=name, shape=x.shape, batch=batch: seen.append(
                    {"run": run["devices"], "batch": batch, "name": name, "devices": len(s.device_set),
                     "replicated": s.is_fully_replicated, "shard": list(s.shard_shape(shape))}
                )
            )
        return episodes
    loop.run_episodes = inspected

    one = edocs_jax.train(Config(**tiny, devices=1))
    run["devices"] = 4
    four = edocs_jax.train(Config(**tiny, devices=4))
    out["seen"] = seen
    out["archive_max_abs_diff"] = {
        name: float(np.max(np.abs(np.asarray(getattr(one.archive, name), float)
                                  - np.asarray(getattr(four.archive, name), float))))
        for name in ("params", "rewards", "descriptors", "extras")
    }
    out["same_valid"] = bool(np.array_equal(one.archive.valid, four.archive.valid))
    out["same_order"] = bool(np.array_equal(one.archive.order, four.archive.order))
    out["same_selected"] = bool(np.array_equal(one.metrics["selected"], four.metrics["selected"]))
    out["best_reward"] = [one.metrics["best_reward"].tolist(), four.metrics["best_reward"].tolist()]
    out["state_replicated"] = all(
        x.sharding.is_fully_replicated and len(x.sharding.device_set) == 4 for x in jax.tree.leaves(four.state)
    )

    # A jitted probe: the perturbation batch and its rollouts' returns, returned sharded.
    ctx, _ = build(Config(**tiny, devices=4))
    n, p = ctx.num_parents, ctx.policy.num_params
    out["num_params"], out["batch"] = p, n * 2 * tiny["num_pairs"]
    def probe(params, key):
        noise = sharding.replicate(ctx.mesh, jax.random.normal(key, (n, tiny["num_pairs"], p)))
        perturbed = sharding.perturbations(ctx.mesh, params, noise, 0.05)
        keys = sharding.shard_batch(ctx.mesh, jax.random.split(key, perturbed.shape[0]))
        episodes = run_episodes(ctx.env, ctx.policy, perturbed, ObsStats.create(ctx.obs_size), keys, 10)
        return perturbed, episodes.returns, noise
    params = jnp.ones((n, p))
    perturbed, returns, noise = jax.jit(probe)(params, jax.random.key(1))
    out["probe"] = {
        name: {"spec": str(x.sharding.spec), "replicated": x.sharding.is_fully_replicated,
               "devices": len({s.device for s in x.addressable_shards}),
               "shards": [list(s.data.shape) for s in x.addressable_shards]}
        for name, x in (("perturbed", perturbed), ("returns", returns), ("noise", noise))
    }
    expected = jax.vmap(edocs_jax.es.perturb, in_axes=(0, 0, None))(params, noise, 0.05).reshape(-1, p)
    out["probe_matches_es_perturb"] = bool(np.array_equal(np.asarray(perturbed), np.asarray(expected)))

    # The collectives of the optimised loop programs.
    collectives = []
    for path in glob.glob(dump + "/*jit_chunk*after_optimizations.txt"):
        for line in open(path):
            m = re.search(r"= (\\(.*?\\)|\\S+) (all-gather|all-reduce|all-to-all|collective-permute|reduce-scatter)"
                          r"(-start)?\\(", line)
            if m:
                shapes = [[int(d) for d in dims.split(",") if d] for dims in re.findall(r"\\[([0-9,]*)\\]", m.group(1))]
                collectives.append({"op": m.group(2), "shapes": shapes})
    out["collectives"] = collectives

    errors = {}
    for devices in (3, 8):
        try:
            build(Config(**tiny, devices=devices))
        except ValueError as error:
            errors[devices] = str(error)
    out["errors"] = errors
    print("RESULT " + json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
    dump = tmp_path_factory.mktemp("hlo")
    env = dict(os.environ)
    env.update(
        JAX_PLATFORMS="cpu",
        # The test session's flags (tests/conftest.py) too, for its compile times.
        XLA_FLAGS=f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4 --xla_dump_to={dump} "
        "--xla_dump_hlo_as_text --xla_dump_hlo_module_re=.*chunk.*",
        PYTHONPATH=os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]),
    )
    env.pop("EDOCS_DISTRIBUTED", None)
    env.pop("JAX_COORDINATOR_ADDRESS", None)
    return run_result_script(SCRIPT, [json.dumps(TINY), str(dump)], env, ROOT, timeout=300)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_four_devices_give_the_one_device_archive(four_devices):
    r = four_devices
    assert r["device_count"] == 4
    assert r["same_valid"] and r["same_order"] and r["same_selected"]
    for name, diff in r["archive_max_abs_diff"].items():
        assert diff <= 1e-4, (name, diff)
    one, four = r["best_reward"]
    assert one == pytest.approx(four, abs=1e-4)
    assert r["state_replicated"]  # archive, bandit, selection: a whole copy on every device


@pytest.mark.slow  # CI runs it (.ci/run)
def test_the_rollout_batch_is_split_over_the_four_devices(four_devices):
    r = four_devices
    batch, p = r["batch"], r["num_params"]
    inside = [s for s in r["seen"] if s["batch"] == batch and s["run"] == 4]  # its perturbation rollouts
    assert {s["name"] for s in inside} == {"params"}
    for s in inside:
        assert s["devices"] == 4 and not s["replicated"] and s["shard"][0] == batch // 4, s
    for s in r["seen"]:
        if s["run"] == 1:  # the one-device run: no mesh
            assert s["devices"] == 1, s
    probe = r["probe"]
    assert probe["perturbed"]["devices"] == 4 and probe["perturbed"]["shards"] == [[batch // 4, p]] * 4
    assert probe["returns"]["devices"] == 4 and probe["returns"]["shards"] == [[batch // 4]] * 4
    parents, pairs = batch // (2 * TINY["num_pairs"]), TINY["num_pairs"]
    assert probe["noise"]["shards"] == [[parents, pairs, p]] * 4  # regenerated whole on every device
    assert "batch" in probe["perturbed"]["spec"] and not probe["perturbed"]["replicated"]
    assert probe["noise"]["replicated"]
    assert r["probe_matches_es_perturb"]


@pytest.mark.slow  # CI runs it (.ci/run)
def test_only_returns_and_behaviors_cross_devices(four_devices):
    r = four_devices
    batch, p = r["batch"], r["num_params"]
    ops = r["collectives"]
    assert any(c["op"] == "all-gather" for c in ops), "the sharded loop gathers its returns"
    for c in ops:
        assert c["op"] in ("all-gather", "all-reduce"), c  # no resharding of parameters
        for shape in c["shapes"]:
            assert p not in shape, c  # no parameter vector, noise or gradient
            assert math.prod(shape) <= 2 * batch, c  # the batch's returns and behaviours, or a few sums


@pytest.mark.slow  # CI runs it (.ci/run)
def test_device_counts_that_do_not_fit_are_refused_with_the_valid_values(four_devices):
    errors = four_devices["errors"]
    assert "Config.devices = 3" in errors["3"] and "do not divide the batch of 16" in errors["3"]
    assert "[1, 2, 4]" in errors["3"]
    assert "Config.devices = 8" in errors["8"] and "only 4 device(s) are visible" in errors["8"]


def test_devices_none_on_one_device_is_the_program_without_a_mesh():
    if jax.device_count() != 1:
        pytest.skip("this process sees several devices")
    ctx, _ = build(Config(**TINY))
    assert ctx.config.devices is None and ctx.mesh is None
