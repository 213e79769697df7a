"""experiments/paper/ on tiny runs: a run stopped at a chunk end resumes to the result of
an uninterrupted one; status reports done, partial and missing; records hold what the
reproduction needs."""

from __future__ import annotations

import base64
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edocs_jax import envs

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from experiments import paper  # noqa: E402
from experiments.paper import report as paper_report  # noqa: E402

TINY = dict(num_generations=24, generations_per_iteration=2, num_selected=2, archive_size=6, novelty_k=2,
            num_pairs=3, episode_length=10, hidden_sizes=(4,), kmeans_steps=3, kmeans_restarts=1)
PLAN = (paper.Entry("point_maze", "edocs", figure="test"), paper.Entry("point_maze", "vanilla_es", figure="test"))
SEEDS = (3, 4)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_stopped_run_resumes_to_the_uninterrupted_result(tmp_path):
    whole, pieces = tmp_path / "whole", tmp_path / "pieces"
    entry = PLAN[0]
    assert paper.run_entry(entry, time.monotonic() + 3600, SEEDS, whole, TINY)
    # A deadline already passed stops the run after its first chunk, checkpoint kept.
    assert not paper.run_entry(entry, time.monotonic(), SEEDS, pieces, TINY)
    state, known = paper.state_of(entry, pieces)
    assert state == "partial" and 0 < known["iterations_done"] < known["iterations"] == 6
    assert (paper.checkpoint_dir(entry, pieces)).exists()
    table = paper.status(pieces, plan=PLAN, overrides=TINY)
    assert f"| point_maze/edocs | test | partial | {known['iterations_done']} / 6 |" in table
    assert "| point_maze/vanilla_es | test | missing | 0 / 12 |" in table
    # The partial row says where the run stands: the uninterrupted run's best reward at that iteration.
    uninterrupted = json.loads(paper.result_path(entry, whole).read_text())["metrics"]
    best = [seed[known["iterations_done"] - 1] for seed in uninterrupted["best_reward"]]
    row = table.splitlines()[2]
    assert f"best reward {np.mean(best):.4g} ± {np.std(best):.2g}" in row
    for score in ("past_wall", "reached_goal"):  # the best policy's and any archived policy's
        for name, whose in ((f"best_policy_{score}", "best policy"), (f"archive_any_{score}", "any policy")):
            passed = sum(seed[known["iterations_done"] - 1] > 0 for seed in uninterrupted[name])
            assert f"{whose} {score.replace('_', ' ')} {passed}/{len(SEEDS)}" in row, name
    assert paper.run_entry(entry, time.monotonic() + 3600, SEEDS, pieces, TINY)
    a, b = (json.loads(paper.result_path(entry, root).read_text()) for root in (whole, pieces))
    assert a["metrics"] == b["metrics"] and a["archive"] == b["archive"]
    assert [s["iteration"] for s in b["snapshots"]] == [s["iteration"] for s in a["snapshots"]]
    assert b["calls"] == 2 and a["calls"] == 1 and not paper.checkpoint_dir(entry, pieces).exists()
    # Each call's wall time, its share in the compiled chunks and the iterations it ran.
    done = known["iterations_done"]
    assert [call["iterations"] for call in b["call_log"]] == [[0, done], [done, 6]]
    assert all(0 < call["chunk_share"] < 1 and call["wall_s"] > 0 for call in b["call_log"])
    assert sum(call["wall_s"] for call in b["call_log"]) == pytest.approx(b["gpu_s"], abs=0.05)
    assert paper.state_of(entry, pieces)[0] == "done"


@pytest.mark.slow  # CI runs it (.ci/run)
def test_partial_runs_travel_packed_to_a_fresh_checkout(tmp_path):
    here, fresh = tmp_path / "here", tmp_path / "fresh"
    entry = PLAN[1]
    assert not paper.run_entry(entry, time.monotonic(), SEEDS, here, TINY)
    assert paper.pack(here) == here / paper.PARTIAL
    fresh.mkdir()
    (fresh / paper.PARTIAL).write_bytes((here / paper.PARTIAL).read_bytes())
    paper.unpack(fresh)
    assert paper.state_of(entry, fresh) == paper.state_of(entry, here)
    assert paper.run_entry(entry, time.monotonic() + 3600, SEEDS, fresh, TINY)
    assert paper.pack(fresh) is None and not (fresh / paper.PARTIAL).exists()


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_record_holds_the_budget_archive_and_best_policies(tmp_path):
    paper.run(3600, seeds=SEEDS, root=tmp_path, plan=PLAN, overrides=TINY, start_margin_s=0)
    records = paper_report.finished(tmp_path, PLAN)
    assert set(records) == {"point_maze/edocs", "point_maze/vanilla_es"}
    edocs, vanilla = records["point_maze/edocs"], records["point_maze/vanilla_es"]
    # Sample-fair (§4): the same generations in all, K = 2 parents for EDO-CS, one for Vanilla ES.
    assert edocs["budget"]["total_generations"] == vanilla["budget"]["total_generations"] == 24
    assert (edocs["budget"]["iterations"], vanilla["budget"]["iterations"]) == (6, 12)
    assert len(edocs["metrics"]["best_reward"]) == 2 and len(edocs["metrics"]["best_reward"][0]) == 6
    rewards = np.asarray(edocs["archive"]["rewards"], float)
    valid = np.asarray(edocs["archive"]["valid"], bool)
    for seed_index, best in enumerate(edocs["best_policies"]):
        assert best["reward"] == pytest.approx(rewards[seed_index][valid[seed_index]].max(), rel=1e-5)
        params = np.frombuffer(base64.b64decode(best["params"]), np.float32)
        assert params.size > 0 and np.all(np.isfinite(params))
    assert np.asarray(edocs["archive"]["descriptors"]).shape == (2, 6, 2)
    names = [m.name for m in envs.task_spec(envs.make("point_maze")).eval_metrics]
    assert edocs["archive"]["extra_names"] == names
    assert np.asarray(edocs["archive"]["extras"]).shape == (2, 6, len(names))
    assert vanilla["snapshots"] is None and len(edocs["snapshots"]) == 6  # one a chunk of one iteration
    # Vanilla ES's own one policy, beside its archive; EDO-CS has no population.
    assert edocs["population"] is None
    assert np.asarray(vanilla["population"]["descriptors"]).shape == (2, 1, 2)
    assert np.asarray(vanilla["population"]["rewards"]).shape == (2, 1)
    vanilla_valid = np.asarray(vanilla["archive"]["valid"], bool)
    for seed_index, reward in enumerate(np.asarray(vanilla["population"]["rewards"], float)[:, 0]):
        # its policy was evaluated and offered to the archive; the archive's best is at least as good
        assert reward <= np.asarray(vanilla["archive"]["rewards"], float)[seed_index][vanilla_valid[seed_index]].max() \
            + 1e-6


def test_the_antwall_table_counts_seeds_past_the_wall_and_names_what_is_owed():
    def run(best, best_past, any_past, distance, reached=None):
        metrics = {"best_reward": [[0.0, b] for b in best],
                   "best_policy_past_wall": [[0.0, p] for p in best_past],
                   "archive_any_past_wall": [[0.0, p] for p in any_past],
                   "best_policy_goal_distance": [[20.0, d] for d in distance],
                   "archive_min_goal_distance": [[20.0, 1.0] for _ in distance]}
        if reached is not None:  # a newer run's goal test and diversity
            metrics |= {"reached_goal": reached, "coverage": [[0.1, 0.2], [0.1, 0.4]],
                        "qd_score": [[5.0, 10.0], [5.0, 30.0]]}
        return {
            "metrics": metrics,
            "budget": {"total_generations": 3000, "fraction": 1.0, "env_steps_per_seed": [2.4e8, 2.4e8],
                       "iterations": 2},
            "gpu_s": 600.0,
        }

    # Seed 2's archive holds a policy past the wall, but not its best one; the distance is
    # the best policy's (the archive's closest, 1.0, is another column's business).
    records = {"antwall/edocs": run([-1000.0, -3000.0], [1.0, 0.0], [1.0, 1.0], [2.0, 10.0]),
               "antwall/qd_rl": run([-1000.0, -3000.0], [1.0, 0.0], [1.0, 1.0], [2.0, 10.0],
                                    reached=[[0.0, 1.0], [0.0, 0.0]])}
    table = paper_report.antwall_table(records)
    assert "| best policy past the wall | any policy past the wall | best policy's distance to goal |" in table
    row = next(line for line in table.splitlines() if line.startswith("| edocs |"))
    assert row == ("| edocs | -2000 ± 1e+03 | 1 / 2 | 2 / 2 | 6 ± 4 | not recorded | not recorded | not recorded | "
                   "not recorded | 3000 gen. (100%), 240M steps/seed | 10.0 |")
    # The goal reached by seed 1's best policy at iteration 2 of 1500 generations; never by seed 2's.
    row = next(line for line in table.splitlines() if line.startswith("| qd_rl |"))
    assert "| 6 ± 4 | 1 / 2 | 3000, never | 0.3 ± 0.1 | 20 ± 10 |" in row
    assert "| vanilla_es | owed |" in table and all(line.count("|") == 12 for line in table.splitlines())


@pytest.mark.slow  # not in CI: the plan runs one program at a time (the H100 probe of 2026-12-22)
def test_runs_made_at_once_equal_runs_made_one_after_the_other(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    paper.run(3600, seeds=SEEDS, root=one, plan=PLAN, overrides=TINY)
    paper.run(3600, seeds=SEEDS, root=two, plan=PLAN, overrides=TINY, concurrent=2)
    for entry in PLAN:
        a, b = (json.loads(paper.result_path(entry, root).read_text()) for root in (one, two))
        assert a["metrics"] == b["metrics"] and a["archive"] == b["archive"], entry.key
    with pytest.raises(ValueError, match="concurrent = 0 is invalid"):
        paper.run(3600, seeds=SEEDS, root=tmp_path / "none", plan=PLAN, overrides=TINY, concurrent=0)


def test_help_is_plain_words(capsys):
    with pytest.raises(SystemExit):
        paper.main(["--help"])
    text = capsys.readouterr().out
    assert "usage: python -m experiments.paper" in text and "`" not in text and ":func:" not in text


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_group_runs_as_one_program_and_equals_its_runs_alone(tmp_path):
    """Table 5's two fixed-λ runs are one program (Entry.together); stopped after a chunk and
    resumed, each run's record equals its run made alone."""
    alone = (paper.Entry("point_maze", "edocs", (("fixed_lambda", 0.0),)),
             paper.Entry("point_maze", "edocs", (("fixed_lambda", 0.5),)))
    grouped = tuple(dataclasses.replace(e, together="t5") for e in alone)
    paper.run(3600, seeds=SEEDS, root=tmp_path / "alone", plan=alone, overrides=TINY)
    root = tmp_path / "together"
    assert paper.group_of(grouped[1], grouped) == list(grouped)
    assert paper.checkpoint_dir(grouped[0], root) == paper.checkpoint_dir(grouped[1], root) == (
        root / "checkpoints" / "point_maze" / "t5")
    assert not paper.run_entries(list(grouped), time.monotonic(), SEEDS, root, TINY)  # stops after a chunk
    assert [paper.state_of(e, root)[0] for e in grouped] == ["partial", "partial"]
    table = paper.status(root, plan=grouped, overrides=TINY)
    for entry in grouped:  # each member's own seeds in its status line
        assert f"| {entry.key} |  | partial |" in table
    paper.run(3600, seeds=SEEDS, root=root, plan=grouped, overrides=TINY)
    for a, b in zip(alone, grouped, strict=True):
        one, two = (json.loads(paper.result_path(e, r).read_text()) for e, r in ((a, tmp_path / "alone"), (b, root)))
        assert one["metrics"] == two["metrics"] and one["archive"] == two["archive"], a.key
        assert two["config"]["fixed_lambda"] == dict(a.variant)["fixed_lambda"]
    assert not (root / "checkpoints" / "point_maze" / "t5").exists()


def test_the_plan_runs_each_tasks_one_parent_pair_as_one_program(tmp_path):
    from edocs_jax.api import check_variants, program_algorithm

    envs_with_pair = {e.env for e in paper.PLAN if e.algo in paper.ONE_PARENT}
    assert {"antwall", "halfcheetah_fwdbwd", "hopper"} <= envs_with_pair
    for env in envs_with_pair:
        vanilla = next(e for e in paper.PLAN if e.env == env and e.algo == "vanilla_es")
        group = paper.group_of(vanilla)
        assert sorted(e.algo for e in group) == ["nsr_es", "vanilla_es"], env
        configs = [paper.config_of(e, tmp_path) for e in group]
        check_variants(configs)  # they differ in nothing but the hosted algorithm
        assert program_algorithm(configs) == "nsr_es"
    # The other runs of Figure 2 run alone.
    assert [len(paper.group_of(e)) for e in paper.PLAN
            if e.env == "antwall" and e.algo in ("edocs", "qd_rl") and not e.variant] == [1, 1]


@pytest.mark.slow  # CI runs it (.ci/run)
def test_ctrl_c_twice_while_the_runner_compiles_ends_it_at_once_in_one_line(tmp_path):
    """The paper runner with a real Ctrl-C, twice, while its AntWall program builds and compiles
    (tens of seconds on a CPU): one line, exit 130, within seconds, nothing saved."""
    import os

    from tests.interrupt import assert_one_clean_stop, ctrl_c_twice

    root = Path(__file__).resolve().parents[2]
    argv = [sys.executable, "-m", "experiments.paper", "run", "--root", str(tmp_path / "paper"),
            "--only", "antwall/edocs", "--seeds", "2016", "--budget-s", "600"]
    environment = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(root)}
    line = assert_one_clean_stop(*ctrl_c_twice(argv, environment, tmp_path, after_s=15))
    assert "the run in progress was not saved" in line
    assert f"Continue with: {sys.executable} -m experiments.paper run " in line
