"""The default optimiser (OpenAI-ES with Adam, ``Config.optimizer = "openai_es"``) computes what
it computed before the optimiser became a choice, and runs recorded before then still match.

The recorded values are those of ``tests/tiny.py``'s tiny point-maze runs (the same
configs, so the compiled programs and results are shared), taken on the code before
``edocs_jax.strategies`` existed. On that machine the runs after the change were identical bit
for bit, the archive's parameters included; the tolerance below only allows for another CPU's
last float bits, while another computation (a key split, a sign, a step) moves these numbers in
their first digits.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import edocs_jax as e
from edocs_jax import checkpoint, program
from tests.tiny import TINY, run

RECORDED = {
    "edocs": {
        "best_reward": [0.241457998752594, 0.31983858346939087],
        "mean_reward": [0.07846497744321823, 0.12339600175619125],
        "offspring_rewards": [0.04672873020172119, 0.31983858346939087, 0.10480272769927979],
        "params_sum": -8.593664223328233,
    },
    "nsr_es": {
        "best_reward": [0.241457998752594] * 6,
        "mean_reward": [0.08289892226457596] * 4 + [0.08346603065729141] * 2,
        "offspring_rewards": [0.12724393606185913],
        "params_sum": -5.808766700793058,
    },
    "dvd_es": {  # its gradient normalisation (Algorithm.scale_gradients) is on the default path only
        "best_reward": [0.34602755308151245, 0.37780892848968506],
        "mean_reward": [0.12646518647670746, 0.1384904980659485],
        "offspring_rewards": [0.37780892848968506, 0.1130024790763855, 0.14051330089569092],
        "params_sum": -5.629704280290753,
    },
}
TOLERANCE = dict(rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("algo", sorted(RECORDED))
def test_the_default_optimiser_reproduces_the_recorded_runs(algo):
    config = e.Config(algo=algo, **TINY)
    assert config.optimizer == "openai_es"
    result = run(config)
    recorded = RECORDED[algo]
    for name in ("best_reward", "mean_reward"):
        np.testing.assert_allclose(result.metrics[name], recorded[name], err_msg=name, **TOLERANCE)
    np.testing.assert_allclose(result.metrics["offspring_rewards"][-1], recorded["offspring_rewards"], **TOLERANCE)
    params_sum = float(np.asarray(result.archive.params, np.float64).sum())
    np.testing.assert_allclose(params_sum, recorded["params_sum"], **TOLERANCE)


def test_runs_saved_before_the_optimiser_field_still_identify_as_theirs():
    # The results-folder hashes of the default and the AntWall preset, as they were before the
    # field existed: an earlier run's folder and checkpoints still belong to the same config.
    from edocs_jax.cli.folders import config_hash

    assert config_hash(e.Config()) == "3bd78a"
    assert config_hash(e.Config.paper("antwall")) == "e73aaa"
    assert config_hash(e.Config(optimizer="SNES")) != "3bd78a"
    ctx, _ = program.build(e.Config(**TINY))
    assert "optimizer" not in checkpoint.run_signature(ctx)["config"]
    other = dataclasses.replace(ctx, config=ctx.config.replace(optimizer="SNES"))
    assert checkpoint.run_signature(other)["config"]["optimizer"] == "SNES"


def test_an_unknown_optimiser_is_one_line_naming_the_valid_ones():
    with pytest.raises(ValueError, match=r"^Config\.optimizer = 'adam' is invalid: must be one of openai_es, Open-ES, "
                                         r"SNES, .*CMA-ES$"):
        e.Config(optimizer="adam")
