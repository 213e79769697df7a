"""experiments/paper/'s plan, budgets and prices, and its report's tables, without
training: every table and figure of the paper has its entries, K and T' that do not divide
T run whole iterations, the price follows the measured rates, ``status`` only reads, and the
report computes the paper's ranking, rank tests and goal-reaching from a run's record."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from edocs_jax.envs import WARP_BACKEND  # noqa: E402
from edocs_jax.selection import ALGORITHMS, num_iterations  # noqa: E402
from experiments import paper  # noqa: E402
from experiments.paper import report as paper_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FIGURE_2_KEYS = ["antwall/edocs", "antwall/qd_rl", "antwall/vanilla_es", "antwall/nsr_es", "antwall/dvd_es",
                 "antwall/cvt_es", "antwall/me_es", "antwall/edocs_fixed_lambda0.0", "antwall/edocs_fixed_lambda0.5"]


def keys(figure: str) -> set[str]:
    return {e.key for e in paper.PLAN if e.figure == figure}


def test_the_plan_holds_every_table_and_figure_with_antwall_first():
    # The committed partial run resumes only if the AntWall entries keep their keys and paths.
    assert [e.key for e in paper.PLAN[:9]] == FIGURE_2_KEYS
    assert paper.checkpoint_dir(paper.PLAN[0]) == ROOT / "results" / "paper" / "checkpoints" / "antwall" / "edocs"
    assert len({e.key for e in paper.PLAN}) == len(paper.PLAN)
    fwdbwd = ("halfcheetah_fwdbwd", "ant_fwdbwd")
    assert keys("Table 5") == {f"{env}/edocs_fixed_lambda{lam}" for env in ("antwall", *fwdbwd) for lam in (0.0, 0.5)}
    assert keys("Table 6") == {f"{env}/{a}" for env in ("antwall", *fwdbwd) for a in ("edo_dos_pair", "edo_dos_det")}
    assert keys("Figure 5") == {f"{env}/edocs_clustering{c}" for env in ("antwall", *fwdbwd)
                                for c in ("ward", "birch", "spectral")}
    # T' = 5 is these tasks' own (their Table 2 / Figure 3 run); T' = 1 is the setting that "fails".
    table_8 = ("halfcheetah_fwdbwd", "walker2d", "hopper")
    assert keys("Table 8") == {f"{env}/edocs_generations_per_iteration{t}" for env in table_8 for t in (1, 10, 15, 20)}
    table_9 = ("antwall", *table_8)
    assert keys("Table 9") == {f"{env}/edocs_num_selected{k}" for env in table_9 for k in (3, 7, 9)}
    assert keys("Figure 6") == {f"{env}/edocs_num_selected{k}_budget_perslot" for env in ("antwall", *fwdbwd)
                                for k in (3, 7, 9)}
    assert keys("Figure 7") == {"antwall/edocs_archive_size50", "antwall/edocs_archive_size100",
                                "antwall/edocs_archive_size200", "halfcheetah_fwdbwd/edocs_archive_size20",
                                "halfcheetah_fwdbwd/edocs_archive_size50", "halfcheetah_fwdbwd/edocs_archive_size200",
                                "ant_fwdbwd/edocs_archive_size20", "ant_fwdbwd/edocs_archive_size50",
                                "ant_fwdbwd/edocs_archive_size200"}
    assert len(keys("Table 2")) == 14 and len(keys("Figure 3")) == 24
    # Every entry of a task runs at the task's one fraction, so each table compares at equal budget.
    assert {e.fraction for e in paper.PLAN if e.env == "antwall"} == {1.0}
    assert {e.fraction for e in paper.PLAN if e.env != "antwall"} == {paper.FRACTION_1000_STEPS}


def test_the_partial_antwall_run_keeps_its_settings():
    config = paper.config_of(paper.PLAN[0])
    assert (config.num_generations, config.num_selected, config.generations_per_iteration, config.archive_size,
            config.sigma, config.learning_rate, config.num_pairs, config.episode_length) == (
        3000, 5, 10, 20, 0.025, 0.015, 100, 400)
    assert (config.log_every, config.checkpoint_every, config.budget_per) == (2, 2, "run")


@pytest.mark.parametrize("k, generations, iterations", [(3, 3000, 100), (7, 2940, 42), (9, 2970, 33)])
def test_table_9_runs_every_k_at_whole_iterations_within_the_budget(k, generations, iterations):
    """T = 3000 at T' = 10 is 100 iterations of K = 3, 42 of K = 7 (2940 generations: 43 would
    be 3010) and 33 of K = 9 (2970)."""
    entry = next(e for e in paper.PLAN if e.key == f"antwall/edocs_num_selected{k}")
    config = paper.config_of(entry)
    assert config.total_generations == generations
    assert num_iterations(ALGORITHMS["edocs"], config) == iterations


@pytest.mark.parametrize("k", [3, 7, 9])
def test_figure_6_runs_every_k_for_the_iterations_of_k_5(k):
    entry = next(e for e in paper.PLAN if e.key == f"antwall/edocs_num_selected{k}_budget_perslot")
    config = paper.config_of(entry)
    assert num_iterations(ALGORITHMS["edocs"], config) == 60  # antwall/edocs's
    assert config.total_generations == 600 * k


def test_a_tiny_fraction_runs_one_iteration():
    for entry in (paper.PLAN[0], paper.PLAN[2]):  # EDO-CS: K·T' = 50 generations; Vanilla ES: T' = 10
        config = paper.config_of(entry, fraction=1e-9)
        assert num_iterations(ALGORITHMS[entry.algo], config) in (1, 5)
        assert config.total_generations == 50


# 0.01 s a step up to 1000 envs
RATE = paper.Rate("antwall", "jax", ((1000, 0.01),), (("card X", "2000-01-01", "f.json"),))
RATES = {("antwall", "jax"): RATE}


def test_a_rate_is_flat_below_its_batches_linear_between_and_proportional_above():
    rate = paper.Rate("t", "jax", ((10, 0.01), (30, 0.02)), (("c", "d", "f.json"),))
    assert rate.step_s(5) == pytest.approx(0.01) and rate.step_s(10) == pytest.approx(0.01)
    assert rate.step_s(20) == pytest.approx(0.015) and rate.step_s(90) == pytest.approx(0.06)


def test_a_program_is_priced_from_its_batch_iterations_and_calls():
    # antwall/edocs, six seeds: 6 × 5 × 200 = 6000 envs, 0.06 s a step; the evaluation's 30 envs
    # 0.01 s. An iteration: 400 × (10 × 0.06 + 0.01) = 244 s; 60 of them 14 640 s, in
    # ceil(14640 / 445) = 33 calls of 535 s with 90 s to their first chunk: 14 640 + 33 × 90.
    cost = paper.price([paper.PLAN[0]], rates=RATES)
    assert (cost.envs, cost.calls) == (6000, 33) and cost.gpu_s == pytest.approx(14640 + 33 * 90)
    # Table 5's pair is one program of twice the batch: 12 000 envs, 0.12 s a step, 60 envs 0.01 s.
    pair = paper.group_of(paper.PLAN[7])
    cost = paper.price(pair, rates=RATES)
    loop = 60 * 400 * (10 * 0.12 + 0.01)
    assert cost.envs == 12000 and cost.gpu_s == pytest.approx(loop + np.ceil(loop / 445) * 90)
    assert paper.price([paper.Entry("point_maze", "edocs")], rates=RATES) is None


def test_the_priced_antwall_iteration_is_the_measured_one():
    """BENCHMARKS.md: the six-seed EDO-CS AntWall iteration took 17.35 s on the H100 (the
    partial run's chunks); priced from the bare-rollout rates of the same card, within 2 %."""
    cost = paper.price([paper.PLAN[0]])
    assert cost.rate.sources == (("NVIDIA H100 80GB HBM3", "2026-12-15", "bench_warp_h100.json"),)
    iteration_s = (cost.gpu_s - cost.calls * paper.START_S) / 60
    assert iteration_s == pytest.approx(17.35, rel=0.02)


def test_the_plan_total_counts_each_program_once():
    plan = (paper.PLAN[0], paper.PLAN[7], paper.PLAN[8])  # antwall/edocs, and the fixed-λ pair as one program
    text = paper.status(ROOT / "no such folder", plan=plan, rates=RATES)
    alone = 14640 + 33 * 90
    loop = 60 * 400 * (10 * 0.12 + 0.01)
    pair = loop + np.ceil(loop / 445) * 90
    assert f"Priced: {(alone + pair) / 3600:.1f} GPU h for these 3 runs" in text
    assert ("Rates: MJX-JAX antwall episode batches at 1000 envs, one card X, 2000-01-01 "
            "(experiments/results/f.json)") in text
    assert f"| {pair / 60:.1f} (one program of 2) |" in text


def test_status_reads_the_committed_runs_and_writes_nothing(tmp_path):
    shutil.copytree(ROOT / "results" / "paper" / "antwall", tmp_path / "antwall")

    def tree() -> dict[str, tuple[int, int]]:
        return {str(p.relative_to(tmp_path)): (p.stat().st_size, p.stat().st_mtime_ns) for p in tmp_path.rglob("*")}

    before = tree()
    text = paper.status(tmp_path)
    assert tree() == before  # nothing unpacked, nothing written
    row = next(line for line in text.splitlines() if line.startswith("| antwall/qd_rl |"))
    assert "| done | 60 / 60 | 18.9 | 3000 gen. (100%) |" in row
    assert "| missing | 0 / 60 |" in next(line for line in text.splitlines() if line.startswith("| antwall/cvt_es |"))
    assert "NVIDIA H100 80GB HBM3, 2026-12-15 (experiments/results/bench_warp_h100.json)" in text
    assert f"for these {len(paper.PLAN)} runs" in text


def test_the_performance_ranking_is_the_papers_own_on_its_numbers():
    ranks = paper_report.average_ranks([np.asarray(v) for v in paper_report.PAPER_TABLE_2.values()])
    assert ranks.tolist() == [1, 3, 3.5, 3.75, 4.75, 5.25, 6.75]  # Table 2's last row
    assert paper_report.average_ranks([np.array([1.0, 1.0, 0.0])]).tolist() == [1.5, 1.5, 3]


def test_the_rank_test_is_one_sided_and_exact():
    high, low = np.arange(10.0, 16.0), np.arange(6.0)
    assert paper_report.rank_test(high, low) == pytest.approx(1 / 924)  # C(12, 6) orderings, one all above
    assert paper_report.rank_test(low, high) == pytest.approx(1.0)


def record(metrics: dict, iterations: int = 3, total: int = 150, snapshots: list | None = None) -> dict:
    return {"metrics": metrics, "budget": {"total_generations": total, "iterations": iterations, "fraction": 0.05,
                                           "env_steps_per_seed": [1e6]}, "gpu_s": 60.0, "seeds": [0, 1],
            "label": "edocs", "env": "antwall", "snapshots": snapshots}


def test_the_goal_is_first_reached_at_the_first_iteration_whose_best_policy_is_there():
    r = record({"reached_goal": [[np.nan, 1.0, 0.0], [0.0, 0.0, 0.0]]})
    assert paper_report.first_iteration(r) == [2, None]
    assert paper_report.first_cell(r) == "100, never"  # 2 iterations of 50 generations
    assert paper_report.first_cell(record({})) == paper_report.NOT_RECORDED


def test_cells_show_the_generations_spent_and_what_an_older_run_lacks():
    r = record({"best_reward": [[0.0, 1.0, 2.0], [0.0, 1.0, 4.0]]}, total=2940)
    assert paper_report.result_cell(r, "best_reward") == "3 ± 1 (2940 gen.)"
    assert paper_report.result_cell(r, "coverage") == paper_report.NOT_RECORDED
    assert paper_report.result_cell(None, "best_reward") == "owed"
    table = paper_report.grid_table({"antwall/edocs_num_selected7": r}, "num_selected", (5, 7), "K",
                                    [("antwall", "best_reward", "AntWall")])
    assert table.splitlines()[-1] == "| AntWall | owed | 3 ± 1 (2940 gen.) |"


def test_figure_4_draws_the_runs_own_clusters_or_says_they_were_not_recorded(tmp_path, monkeypatch):
    from edocs_jax import clustering

    def no_clustering(*args, **kwargs):
        raise AssertionError("the report clustered the archive again")

    monkeypatch.setattr(clustering, "kmeans", no_clustering)
    descriptors = np.zeros((2, 3, 2)).tolist()
    old = [{"iteration": i, "descriptors": descriptors, "valid": [[True] * 3] * 2} for i in (2, 4)]
    new = [{"iteration": i, "descriptors": descriptors, "valid": [[True] * 3] * 2, "labels": [[0, 1, 1]] * 2}
           for i in (6, 8, 10, 12)]
    lines = paper_report.figure4_text(record({}, snapshots=old), tmp_path)
    assert "Clusters not recorded at iterations 2-4 (2 snapshots" in lines[0]
    assert "Fewer than four snapshots hold their clusters (0)" in " ".join(lines)
    lines = paper_report.figure4_text(record({}, snapshots=old + new), tmp_path)
    assert "![Figure 4](figures/antwall_figure4.png)" in lines and (tmp_path / "antwall_figure4.png").exists()
    assert "coverage not recorded" in " ".join(lines)


def test_a_value_at_a_share_of_the_budget_is_the_first_iteration_that_spent_it():
    r = record({"best_reward": [[1.0, 2.0, 3.0, 4.0, 5.0], [1.0, 1.0, 1.0, 1.0, 9.0]]}, iterations=5, total=250)
    assert paper_report.at_fraction(r, "best_reward", 0.2).tolist() == [1.0, 1.0]  # 1 of 5 iterations
    assert paper_report.at_fraction(r, "best_reward", 0.5).tolist() == [3.0, 1.0]  # the 3rd: 2.5 rounds up
    assert paper_report.at_fraction(r, "best_reward", 1.0).tolist() == [5.0, 9.0]
    lower = record({"best_reward": [[1.0, 2.0, 3.0, 4.0, 6.0]] * 2}, iterations=5, total=250)
    # Means: r 1, 1.5, 2, 2.5, 7; lower 1, 2, 3, 4, 6: r is at or above at the 1st (tie) and 5th of 5 points.
    assert paper_report.points_at_or_above(r, lower, points=5) == 2


def test_earlier_at_the_goal_is_a_one_sided_test_on_generations_with_never_last():
    fast = record({"reached_goal": [[0, 1, 1], [1, 1, 1]], "best_reward": [[0, 1, 2]] * 2})
    slow = record({"reached_goal": [[0, 0, 1], [0, 0, 0]], "best_reward": [[0, 1, 2]] * 2})
    assert paper_report.generations_to_goal(fast).tolist() == [100.0, 50.0]
    assert paper_report.generations_to_goal(slow).tolist() == [150.0, np.inf]
    table = paper_report.antwall_claims({"antwall/edocs": fast, "antwall/qd_rl": slow})
    qd_rl = next(line for line in table.splitlines() if line.startswith("| qd_rl |"))
    # Every one of the 4 (EDO-CS, QD-RL) seed pairs is earlier: exact p = 1 / C(4, 2) = 1/6.
    # At 20 % of 3 iterations (the first) both best rewards are 0.
    assert qd_rl == f"| qd_rl | 0 ± 0 | 1 / 2 | inf | {1 / 6:.3g} |"
    assert "| vanilla_es | owed |" in table


def test_the_report_of_no_finished_run_owes_every_table(tmp_path):
    text = paper_report.report(tmp_path)
    assert not (tmp_path / "checkpoints").exists()
    for heading in ("## AntWall (Figure 2)", "## Figure 4", "## Table 2", "## Figure 3", "## Table 5", "## Table 6",
                    "## Figure 5", "## Table 8", "## Table 9", "## Figure 6", "## Figure 7"):
        assert heading in text
    assert "| Performance Ranking | owed |" in text and "owed: antwall/edocs has not finished." in text
    assert "| AntWall | owed | owed | owed | owed |" in text  # Table 9's row: K = 3, 5, 7, 9


@pytest.mark.parametrize("workers", [1, 2, 3, 7])
def test_workers_share_the_plan_whole_disjoint_and_in_its_order_with_groups_kept(workers):
    shares = [paper.share(paper.PLAN, i, workers) for i in range(workers)]
    keys = [[e.key for e in part] for part in shares]
    assert sorted(k for part in keys for k in part) == sorted(e.key for e in paper.PLAN)  # whole, disjoint
    numbered = {e.key: i for i, group in enumerate(paper.programs()) for e in group}
    for i, part in enumerate(keys):
        assert {numbered[k] % workers for k in part} <= {i}  # every workers-th program from number i
        assert [numbered[k] for k in part] == sorted(numbered[k] for k in part)  # in the plan's order
    for group in paper.programs():  # a group runs as one program: one worker has it whole
        assert sum(all(e in part for e in group) for part in shares) == 1
    with pytest.raises(ValueError, match=r"worker = 2 is invalid: this worker's number, 0 to 1"):
        paper.share(paper.PLAN, 2, 2)
    with pytest.raises(ValueError, match="workers = 0 is invalid"):
        paper.share(paper.PLAN, 0, 0)


def test_a_task_on_warp_is_priced_from_its_warp_rate_and_the_rest_from_mjx_jax():
    hopper = next(e for e in paper.PLAN if e.key == "hopper/edocs")
    assert paper.config_of(hopper).backend == WARP_BACKEND and paper.config_of(paper.PLAN[0]).backend is None
    warp = paper.Rate("hopper", "warp", ((1000, 0.001),), (("c", "d", "f.json"),))
    jax_rate = paper.Rate("hopper", "jax", ((1000, 0.01),), (("c", "d", "f.json"),))
    cost = paper.price([hopper], rates={("hopper", "warp"): warp, ("hopper", "jax"): jax_rate})
    assert cost.rate is warp
    assert paper.price([hopper], rates={("hopper", "jax"): jax_rate}) is None  # no Warp rate: not priced


def test_rates_are_read_per_step_from_speed_and_curve_rows_the_later_file_winning(tmp_path):
    def write(name: str, date: str, rows: dict) -> Path:
        path = tmp_path / name
        path.write_text(json.dumps({"device": "gpu: card X", "date": date, **rows}))
        return path

    first = write("a.json", "d1", {"speed": [{"task": "t", "batch": 10, "episode_length": 100,
                                              "jax": {"seconds": 1.0}, "warp": {"seconds": 0.5}}]})
    second = write("b.json", "d2", {"curve": [{"task": "t", "batch": 10, "episode_length": 50, "jax": {"seconds": 1.0}},
                                              {"task": "t", "batch": 20, "episode_length": 50, "jax": {"seconds": 2.0}},
                                              {"error": "Warp error: unknown stream"}]})
    rates = paper.read_rates((first, second))
    assert rates[("t", "jax")].step_seconds == ((10, 0.02), (20, 0.04))  # b.json's 1 s / 50 steps at 10 envs
    assert rates[("t", "warp")].step_seconds == ((10, 0.005),)
    assert rates[("t", "jax")].sources == (("card X", "d1", "a.json"), ("card X", "d2", "b.json"))


def test_the_plans_physics_is_what_the_committed_agreement_and_speed_measurements_choose():
    assert paper.measured_physics() == paper.PHYSICS
    assert set(paper.PHYSICS) <= {"halfcheetah_fwdbwd", "hopper", "walker2d"}  # Warp is slower on the Ant tasks


def test_warp_agrees_within_twice_the_tasks_own_floor_and_two_standard_errors():
    floor = {"floor_return_rel_diff_mean": 0.1}
    row = {"policies": 64, "return_rel_diff_mean": 0.2, "mean_return_gap_se": -1.9}
    assert paper.warp_agrees(row, floor)[0]
    assert not paper.warp_agrees({**row, "return_rel_diff_mean": 0.21}, floor)[0]  # past twice the floor
    assert not paper.warp_agrees({**row, "mean_return_gap_se": 2.1}, floor)[0]  # the means told apart
    tiny = {"floor_return_rel_diff_mean": 1e-7}  # a task that is not chaotic: float32 rounding's 1e-3 is the limit
    assert paper.warp_agrees({**row, "return_rel_diff_mean": 9e-4}, tiny)[0]
    assert not paper.warp_agrees({**row, "return_rel_diff_mean": 2e-3}, tiny)[0]
