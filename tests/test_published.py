"""Published numbers against the committed files they come from: BENCHMARKS.md's point-maze
quality table is ``results/sweep_maze8/table.md``, which ``experiments/sweep.py`` renders from
the committed per-run JSON of that sweep."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments import sweep  # noqa: E402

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
