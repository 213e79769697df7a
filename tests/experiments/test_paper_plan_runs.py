"""Every entry of the paper's plan runs on the CPU, through the runner's own code path
(``paper.run``: config, groups, checkpoints, records), at a tiny budget, and its record holds
what its row of the report reads.

The physics is what is left out: each task's env is a point mass (``envs/point.py``'s) carrying
the task's facts (behaviour characterization, insertion threshold, descriptor bounds and its
per-episode scores, ``edocs_jax.envs.task_spec``), so that the record holds the task's own
metric names. MJX's physics is covered by ``tests/envs/test_envs.py``. Sizes are tiny and σ, η are
the same on every task, so that tasks of the same settings share compiled programs.

One test per program of the plan (98 for its 108 entries), nearly all of it compiling: 27 min
50 s one after the other on a 2-core CPU shared with other work (jax 0.10.2, the longest test
35 s). CI's slow step runs the first program of each code path (:func:`shape`: about a fifth
of them); ``pytest -m plan tests/experiments/test_paper_plan_runs.py`` runs the rest, before a GPU call
that would spend its time on them.
"""

from __future__ import annotations

import sys
from functools import cache
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from edocs_jax import Config, envs
from edocs_jax.envs.point import PointMass

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from edocs_jax.presets import tasks  # noqa: E402
from experiments import paper  # noqa: E402
from experiments.paper import report as paper_report  # noqa: E402

TINY = dict(num_pairs=1, episode_length=4, hidden_sizes=(2,), kmeans_steps=2, kmeans_restarts=1, sigma=0.05,
            learning_rate=0.02, novelty_k=2, behavior_states=3)
FRACTION = 1e-9  # one iteration of every entry (config_of runs at least one)
SEEDS = (0,)


@cache
def task_facts(name: str) -> envs.TaskSpec:
    return envs.task_spec(envs.make(name))


class StandIn(PointMass):
    """A point mass with the facts and score names of the paper task ``name``."""

    def __init__(self, name: str):
        super().__init__(start=(0.0, 0.0))
        spec = task_facts(name)
        self.name = name
        self.behavior = spec.behavior
        self.insert_threshold = spec.insert_threshold
        self.descriptor_bounds = spec.descriptor_bounds
        self.eval_metrics = spec.eval_metrics
        self.qd_grid, self.reward_floor, self.goal_radius = spec.qd_grid, spec.reward_floor, spec.goal_radius

    def reward(self, position, previous):
        return position[0] - previous[0]

    def task_metrics(self, position):
        # A score of the task's name: yes/no scores 0 or 1, the others the x coordinate.
        return {m.key: (position[0] > 0).astype(jnp.float32) if m.archive == "any" else position[0]
                for m in self.eval_metrics}


PROGRAMS = paper.programs()


def shape(group: list[paper.Entry]) -> tuple:
    """What makes a program a code path of its own: its algorithms, the settings its variant
    changes, whether its K divides the budget (K = 7 and 9 run the largest whole number of
    iterations within it; K = 3 and 5 divide it), and, for a plain entry, the task's behaviour
    characterization (final state or actions). A variant's setting (K, T', λ, the clustering, l)
    acts the same way under either characterization, so a variant's behaviour is not a code path
    of its own: K = 9 runs the whole-iterations path of K = 7, Walker2d's K the path of AntWall's."""
    first = group[0]
    variant = dict(first.variant)
    behavior = None
    if not variant:
        behavior = Config.paper(first.env).behavior if first.env in tasks() else first.env
    config = paper.config_of(first)
    divides = config.total_generations == round(paper.paper_generations(first.env) * first.fraction)
    return (tuple(e.algo for e in group), tuple(sorted(variant)),
            "num_selected" in variant and variant.get("budget_per") != "slot" and divides, behavior)


def marked(programs: list[list[paper.Entry]]) -> list:
    """Each program as a test: the first of each :func:`shape` in CI's slow step (``slow``), the
    others under ``plan`` (``pytest -m plan tests/experiments/test_paper_plan_runs.py``, before a GPU call
    that runs them)."""
    seen: set[tuple] = set()
    params = []
    for group in programs:
        first_of_its_shape = shape(group) not in seen
        seen.add(shape(group))
        mark = pytest.mark.slow if first_of_its_shape else pytest.mark.plan
        params.append(pytest.param(group, marks=mark, id=" + ".join(e.key for e in group)))
    return params


@pytest.mark.parametrize("group", marked(PROGRAMS))
def test_every_plan_entry_runs_and_its_record_holds_what_its_report_row_reads(group, tmp_path):
    plan = tuple(group)
    paper.run(3600, seeds=SEEDS, root=tmp_path, plan=plan, overrides=TINY, start_margin_s=0,
              fraction=FRACTION, make_env=StandIn)
    records = paper_report.finished(tmp_path, plan)
    assert set(records) == {e.key for e in plan}
    for entry in plan:
        r = records[entry.key]
        for field in paper_report.fields_read(entry):
            assert paper_report.lookup(r, field) is not None, f"{entry.key}: the record lacks {field}"
        config = paper.config_of(entry, tmp_path, TINY, FRACTION)
        assert r["budget"]["total_generations"] == config.total_generations
        assert np.asarray(r["metrics"]["best_reward"]).shape == (len(SEEDS), r["budget"]["iterations"])
        assert r["variant"] == dict(entry.variant)
        for field, value in entry.variant:
            assert r["config"][field] == value, (entry.key, field)


# Worker i of 2 runs its share of a small plan into one folder, with the stand-in tasks.
WORKER = """
import sys
sys.path[:0] = [sys.argv[3]]
from tests.experiments.test_paper_plan_runs import FRACTION, SEEDS, TINY, StandIn, SMALL_PLAN
from experiments import paper
paper.run(3600, seeds=SEEDS, root=__import__("pathlib").Path(sys.argv[1]), plan=SMALL_PLAN, overrides=TINY,
          start_margin_s=0, fraction=FRACTION, make_env=StandIn, worker=int(sys.argv[2]), workers=2)
"""
SMALL_PLAN = tuple(e for e in paper.PLAN if e.env == "antwall" and e.algo in ("edocs", "qd_rl", "vanilla_es", "nsr_es")
                   and not e.variant)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_two_workers_fill_one_results_folder_that_status_and_the_report_read(tmp_path):
    import os
    import subprocess

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(tmp_path), str(i), str(root)],
                              cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in (0, 1)]
    try:
        outputs = [p.communicate(timeout=900)[0] for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert all(p.returncode == 0 for p in procs), "\n".join(o[-3000:] for o in outputs)
    # Each worker ran its own programs: 0 and 2 (edocs, the one-parent pair), 1 (qd_rl).
    assert "antwall/edocs" in outputs[0] and "antwall/qd_rl" not in outputs[0]
    assert "antwall/qd_rl" in outputs[1] and "antwall/edocs" not in outputs[1]
    records = paper_report.finished(tmp_path, SMALL_PLAN)
    assert set(records) == {e.key for e in SMALL_PLAN}
    shown = paper.status(tmp_path, plan=SMALL_PLAN)
    assert all(f"{e.key}" in shown for e in SMALL_PLAN) and "missing" not in shown and "partial" not in shown
