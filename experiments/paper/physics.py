"""The physics each paper task steps on: MJX-Warp where its returns agree with MJX-JAX's on the
same fixed policies (within the task's own chaos floor) and it is faster at every measured batch,
else MJX-JAX (``Config.backend`` left at None)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from edocs_jax.envs import WARP_BACKEND
from experiments.common import BENCH_RESULTS, read_json
from experiments.paper.rates import Rate, read_rates

AGREEMENT_FILE = BENCH_RESULTS / "bench_curve_h100.json"
"""MJX-Warp against MJX-JAX on the card that runs the plan: ``bench_warp.py``'s agreement rows
(64 fixed random policies, 200 steps, each task's own solver settings; one H100, 2026-12-22)."""
FLOOR_FILES = (BENCH_RESULTS / "bench_agreement_cpu.json", BENCH_RESULTS / "bench_agreement_h100.json")
"""Each task's floor: MJX-JAX against itself with every policy parameter moved by one part in a
million (``bench_warp.py --agreement-tasks ...``; the same policies). A later file's row of a task
replaces an earlier one's: the H100's (2026-12-22: walker2d, hopper) over the CPU's (``--allow-cpu``),
since a floor is a property of the card's arithmetic as much as of the task."""
WARP_GAP_SE = 2.0  # mean returns this many standard errors apart are told apart by 64 policies
WARP_REL_DIFF_FLOOR = 1e-3  # a relative return difference below this is float32 rounding on any task


def warp_agrees(row: dict[str, Any], floor: dict[str, Any]) -> tuple[bool, str]:
    """Whether MJX-Warp's returns are MJX-JAX's on the same policies, and why (written before
    the floors were measured): their means within :data:`WARP_GAP_SE` standard errors, and the
    policies' mean relative return difference at most twice the task's own floor (what a change
    of one part in a million in the policies makes on MJX-JAX itself: on a chaotic task two runs
    of almost the same policy part as far as two implementations do) or :data:`WARP_REL_DIFF_FLOOR`."""
    limit = max(WARP_REL_DIFF_FLOOR, 2.0 * floor["floor_return_rel_diff_mean"])
    rel, gap = row["return_rel_diff_mean"], row["mean_return_gap_se"]
    agrees = abs(gap) <= WARP_GAP_SE and rel <= limit
    return agrees, (f"MJX-Warp's returns of the same {row['policies']} fixed policies differ from MJX-JAX's by "
                    f"{rel:.2g} (mean relative difference; the task's floor {floor['floor_return_rel_diff_mean']:.2g}, "
                    f"limit {limit:.2g}), their means {gap:+.2f} standard errors apart")


def task_floors(floor_files: tuple[Path, ...] = FLOOR_FILES) -> dict[str, dict[str, Any]]:
    """Each task's floor row, the last of ``floor_files`` that has one; rows that are errors skipped."""
    return {row["task"]: row for file in floor_files
            for row in (read_json(file) or {}).get("agreement", []) if "task" in row}


def measured_physics(agreement_file: Path = AGREEMENT_FILE, floor_files: tuple[Path, ...] = FLOOR_FILES,
                     rates: dict[tuple[str, str], Rate] | None = None) -> dict[str, tuple[str, str]]:
    """The paper tasks that the measurements move to MJX-Warp, each with its reason: Warp agrees
    (:func:`warp_agrees`) and is faster at every batch measured on both implementations."""
    rates = read_rates() if rates is None else rates
    floors = task_floors(floor_files)
    chosen = {}
    for row in (read_json(agreement_file) or {}).get("agreement", []):
        task = row.get("task")
        if task not in floors or row.get("converged") or (task, "warp") not in rates:
            continue
        agrees, why = warp_agrees(row, floors[task])
        jax_rate, warp_rate = rates[(task, "jax")], rates[(task, "warp")]
        batches = sorted({b for b, _ in warp_rate.step_seconds} & {b for b, _ in jax_rate.step_seconds})
        speedups = [jax_rate.step_s(b) / warp_rate.step_s(b) for b in batches]
        if agrees and speedups and min(speedups) > 1.0:
            chosen[task] = (WARP_BACKEND, f"{why}, at {min(speedups):.1f}-{max(speedups):.1f}x MJX-JAX's rollout "
                                          f"speed over {batches[0]}-{batches[-1]} envs")
    return chosen


PHYSICS: dict[str, tuple[str, str]] = {
    "halfcheetah_fwdbwd": (WARP_BACKEND,
        "MJX-Warp's returns of the same 64 fixed policies differ from MJX-JAX's by 0.14 (mean relative "
        "difference; the task's floor 0.15, limit 0.3), their means -0.32 standard errors apart, at "
        "8.4-9.0x MJX-JAX's rollout speed over 1000-12000 envs"),
    "hopper": (WARP_BACKEND,
        "MJX-Warp's returns of the same 64 fixed policies differ from MJX-JAX's by 4.5e-05 (mean relative"
        " difference; the task's floor 3.7e-06, limit 0.001), their means +0.00 standard errors apart, at"
        " 5.8-6.7x MJX-JAX's rollout speed over 2400-12000 envs"),
}
"""The paper tasks stepped on MJX-Warp, and why; every other task on MJX-JAX (``Config.backend``
left at None, so the committed runs' configs stay as they were run). Written out rather than
computed at import, so that a new measurement cannot change a planned run's settings unseen:
``tests/experiments/test_paper_plan.py`` checks it equals :func:`measured_physics` of the committed files.
A speed-up on physics that disagrees is not used."""


def physics_of(env: str) -> str | None:
    """``Config.backend`` of the plan's runs on ``env`` (:data:`PHYSICS`); None: MJX-JAX, the default."""
    return PHYSICS.get(env, (None, ""))[0]
