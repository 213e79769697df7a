"""Published numbers against the committed files they come from: BENCHMARKS.md's point-maze
quality table is ``results/sweep_maze8/table.md``, which ``experiments/sweep.py`` renders from
the committed per-run JSON of that sweep."""

import json

import pytest

from experiments import sweep
from tests.helpers import ROOT
from tests.published import blocks, figures, names_a_committed_file

MAZE8 = ROOT / "results" / "sweep_maze8"


def table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|")]


def test_the_point_maze_quality_table_is_rendered_from_its_committed_runs():
    table = (MAZE8 / "table.md").read_text()
    labels = [cell.strip() for cell in table_rows(table)[0].split("|")[3:-1]]
    records = []
    for label in labels:
        record = json.loads((MAZE8 / "runs" / "point_maze" / f"{label}.json").read_text())
        assert record["seeds"] == list(range(8)) and record["config"]["algo"] == label
        records.append({"run": sweep.Run("point_maze", label, ()), **record})
    assert sweep.table(records) == table


def test_benchmarks_md_quotes_that_table_row_for_row():
    quoted = set(table_rows((ROOT / "BENCHMARKS.md").read_text()))
    missing = [row for row in table_rows((MAZE8 / "table.md").read_text()) if row not in quoted]
    assert not missing, missing


# -- every published figure next to the committed file it comes from ---------------------------

# Figures a document quotes rather than measures (the paper's, or what its settings and the
# tasks' geometry give), per document, each with where it comes from.
QUOTED_FIGURES: dict[str, dict[str, str]] = {
    "README.md": {
        "0.1": "PointMaze.insert_threshold (envs/point.py)",
        "0.5": "AntWall.insert_threshold, in metres (envs/antwall.py)",
        "0.05": "the foot-contact descriptor's insertion threshold, FEET_THRESHOLD (envs/playground_tasks.py)",
    },
    "BENCHMARKS.md": {
        "240M": "the paper's AntWall budget per seed: 3 000 generations × 200 rollouts × 400 steps (§4)",
        "1.2": "the same settings when num_generations counted per policy slot: 1.2B steps, 5× the paper",
        "5×": "that count against the paper's",
        "90%": "the memory section's method: the largest batch that fits in 90% of bytes_limit",
        "0.8": "the memory section's method: its check compiles at 0.8 of that batch",
        "0.4": "the maze's geometry: the back wall is 0.4 from the goal (envs/point.py)",
        "0.6": "the return of a policy ending there, d(0) − 0.4 = 0.6 (envs/point.py)",
        "0.02": "an insertion threshold tried (a setting)",
        "0.1": "PointMaze.insert_threshold (envs/point.py)",
    },
    "REPRODUCTION.md": {
        "240M": "the paper's AntWall budget per seed: 3 000 generations × 200 rollouts × 400 steps (§4)",
        "0.5": "λ's arms {0, 0.5} (§3), AntWall's insertion threshold in metres and torque weight (envs/antwall.py)",
        "20 %": "the 1000-step tasks' budget fraction, a setting (experiments/paper/plan.py, FRACTIONS)",
        "25 %": "the point of the budget from which Figure 4's rule compares the clusters' spread (a setting)",
        "50 %": "the 1000-step tasks' least budget, a setting of the rules (experiments/paper/rules.py)",
        "0.4": "a learned mode's 20 m over the 1 000 steps of 0.05 s, in m/s (experiments/paper/rules.py)",
        "7.5": "ME-ES's cell on AntWall: its 30 m bounds over the 4 cells of the largest m with m^2 <= 20",
        "0.05": "the action characterization's threshold per action, a setting (envs/locomotion.py)",
        "0.39": "0.05·√(20·3), that threshold in Hopper's descriptor units (envs/locomotion.py)",
        "0.92": "0.05·√(20·17), that threshold in Humanoid's descriptor units (envs/locomotion.py)",
        "0.05 s": "AntWall's control step, ours and the public AntWallEnv's (envs/antwall.py)",
        "0.01 s": "the timestep of DvD-ES's antwall.xml",
        "4.5": "a wall box's x in DvD-ES's antwall.xml",
        "1.7": "the wall boxes' y in DvD-ES's antwall.xml",
        "0.25": "the point maze's goal radius (envs/point.py)",
        "0.1": "the QD grids' cells and HalfCheetahFwdBwd's control weight (envs/point.py, envs/locomotion.py)",
        "29.2": "AntWall's farthest point from the goal within its bounds, which sets the reward floor",
        **{f: "the paper's Table 2, Performance Ranking" for f in ("3.5", "3.75", "4.75", "5.25", "6.75")},
        **{f: "the paper's Table 7" for f in ("0.015", "0.021", "0.023", "9.570", "9.802", "9.807", "8.900", "9.266",
                                               "9.567")},
    },
}


def unbacked(doc: str) -> list[tuple[str, list[str]]]:
    """Blocks of ``doc`` with figures but no committed file next to them: in the block, or, for a
    table, in the paragraph that introduces it or the one right after it."""
    parts = blocks((ROOT / doc).read_text())
    found = []
    for i, block in enumerate(parts):
        shown = [f for f in figures(block) if f not in QUOTED_FIGURES[doc]]
        if not shown:
            continue
        near = [block]
        if block.lstrip().startswith("|"):
            near += parts[max(i - 1, 0):i] + parts[i + 1:i + 2]
        if not any(names_a_committed_file(b) for b in near):
            found.append((block[:120], shown))
    return found


def test_the_figure_finder_sees_figures_and_skips_references_versions_and_code():
    assert figures("EDO-CS took 41 s (0.93 of the ceiling, 8.7× faster, 6 %), `--num-pairs 100`") == [
        "41 s", "0.93", "8.7×", "6 %"]
    assert figures("Eqs. (1), (2), (5) of §3.3; Table 5 and Figure 4; Appendix A.2; jax 0.10.2") == []
    assert figures("40 iterations of K = 5 policies, λ = 0.5, ≥ 0.91, < 1 ms, 4 × 50 steps") == []
    assert names_a_committed_file("from `experiments/results/readme_timings_cpu.json`")
    assert not names_a_committed_file("from `/tmp/smoke/bench.json`")
    assert blocks("a\nb\n\n- one 1.5 s\n- two\n\n```\n9.9 s\n```\n# Head 2.0") == ["a\nb", "- one 1.5 s", "- two",
                                                                                   "# Head 2.0"]


@pytest.mark.parametrize("doc", [
    "README.md",
    "BENCHMARKS.md",
    "REPRODUCTION.md",
])
def test_every_published_figure_sits_next_to_the_committed_file_it_comes_from(doc):
    missing = unbacked(doc)
    assert not missing, "\n".join(f"{figs}: {start!r}" for start, figs in missing)


def test_readmes_main_job_summary_and_timings_are_the_committed_measurements():
    """README's figures of the main job and the tests, and the compile cache's (docs/performance.md), against
    ``experiments/results/readme_timings_cpu.json`` (``experiments/bench/readme_timings.py`` writes it)."""
    timings = json.loads((ROOT / "experiments" / "results" / "readme_timings_cpu.json").read_text())
    readme = (ROOT / "README.md").read_text()
    summary = readme.split("ends with:\n\n```\n", 1)[1].split("\n```", 1)[0].splitlines()
    assert summary == timings["main_job_summary"] and len(summary) == 2
    assert f"It takes {timings['main_job_s']:.0f} s on an idle 2-core CPU" in readme
    cache = timings["cache"]  # the compilation cache's figures, on the guide's page of them
    performance = " ".join((ROOT / "docs" / "performance.md").read_text().split())
    assert f"{cache['first_s']:.1f} s, then {cache['second_s']:.1f} s for the whole process" in performance
    minutes, seconds = divmod(round(timings["tests_s"]), 60)
    assert f"{minutes} min {seconds} s on an idle 2-core CPU from a fresh clone" in readme
