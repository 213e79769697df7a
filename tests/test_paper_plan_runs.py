"""Every entry of the paper's plan runs on the CPU, through the runner's own code path
(``paper.run``: config, groups, checkpoints, records), at a tiny budget, and its record holds
what its row of the report reads.

The physics is what is left out: each task's env is a point mass (``envs/point.py``'s) carrying
the task's facts (behaviour characterization, insertion threshold, descriptor bounds and its
per-episode scores, ``edocs_jax.envs.task_spec``), so that the record holds the task's own
metric names. MJX's physics is covered by ``tests/test_envs.py``. Sizes are tiny and σ, η are
the same on every task, so that tasks of the same settings share compiled programs.

One test per program of the plan (98 for its 108 entries), nearly all of it compiling: 27 min
50 s one after the other on a 2-core CPU shared with other work (jax 0.10.2, the longest test
35 s). CI's slow step runs the first program of each code path (:func:`shape`: about a quarter
of them); ``pytest -m plan tests/test_paper_plan_runs.py`` runs the rest, before a GPU call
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments import paper, paper_report  # noqa: E402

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

    def reward(self, position, previous):
        return position[0] - previous[0]

    def task_metrics(self, position):
        # A score of the task's name: yes/no scores 0 or 1, the others the x coordinate.
        return {m.key: (position[0] > 0).astype(jnp.float32) if m.archive == "any" else position[0]
                for m in self.eval_metrics}


PROGRAMS = paper.programs()


def shape(group: list[paper.Entry]) -> tuple:
    """What makes a program a code path of its own: its algorithms, the settings its variant
    changes (K's value too: K = 7 and 9 do not divide the budget), and the task's behaviour
    characterization (final state or actions)."""
    first = group[0]
    behavior = Config.paper(first.env).behavior if first.env in paper.tasks() else first.env
    return (tuple(e.algo for e in group), tuple(sorted(k for k, _ in first.variant)),
            dict(first.variant).get("num_selected"), behavior)


def marked(programs: list[list[paper.Entry]]) -> list:
    """Each program as a test: the first of each :func:`shape` in CI's slow step (``slow``), the
    others under ``plan`` (``pytest -m plan tests/test_paper_plan_runs.py``, before a GPU call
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
