"""The verdict of every claim of REPRODUCTION.md, computed from the finished runs' records.

A :class:`Rule` is one claim of the paper, the runs it reads, the least budget at which its
mechanism can act (:attr:`Rule.least_fraction`, of the paper's ES generations for the task)
and a function that reads the records. Its verdict is one of :data:`VERDICTS`:

- ``holds`` / ``fails``: the rule read every run it needs, each at or past the least budget;
- ``not judged at this budget``: a run it reads spent less than the least budget, so neither
  a pass nor a failure would mean anything (rule 3 of the verdict issue: never passed or
  failed below it);
- ``not recorded``: a run it reads lacks a metric it needs (an older record);
- ``owed``: a run it reads is not finished.

The least budgets were written before any run they judge finished, each with its reason in
:data:`LEAST_BUDGETS`. The definitions the rules share (a learned mode, the spread of the
clusters, the goal test) are functions here, each tested on synthetic records
(``tests/experiments/test_paper_rules.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

HOLDS, FAILS, NOT_JUDGED, NOT_RECORDED, OWED = "holds", "fails", "not judged at this budget", "not recorded", "owed"
VERDICTS = (HOLDS, FAILS, NOT_JUDGED, NOT_RECORDED, OWED)

# -- the least budgets, and why -------------------------------------------------------------

LEAST_BUDGETS: dict[str, tuple[float, str]] = {
    "antwall": (1.0, "the paper's whole budget (60 EDO-CS iterations): Figure 2's claims are about where each "
                     "algorithm ends (\"finally\"), and the trap is escaped, if at all, late"),
    "locomotion": (0.5, "each of EDO-CS's K = 5 policy slots gets at least 300 ES generations on average "
                        "(0.5 × 3000 / 5): OpenAI-ES locomotion curves take some hundreds of generations to reach "
                        "a gait, so a run of fewer cannot tell a learned mode or a final ranking from the warm-up's"),
}
"""Per kind of task, the least share of the paper's ES generations at which its claims can be
judged, and the reason, written before the runs."""

KIND = {"antwall": "antwall", "halfcheetah_fwdbwd": "locomotion", "ant_fwdbwd": "locomotion", "hopper": "locomotion",
        "walker2d": "locomotion", "ant": "locomotion", "humanoid": "locomotion", "point_maze": "antwall"}

MODE_DISTANCE_M = 20.0
"""A learned mode (Table 2): the policy's final x lies at least this far from the start in that
direction (0.4 m/s over the 1 000 steps of 0.05 s). Its final (x, y) is the FwdBwd tasks'
behaviour descriptor, and the start is the origin within the reset's 0.1 of noise, so the
archived descriptor is the displacement. A standing ant (Brax's +1 healthy reward a step, so
about +1 000 in both test tasks) moves nowhere and learns no mode; nor does a random policy
of the warm-up, which drifts a few metres."""

SEED_MAJORITY = 4
"""Of the six seeds, how many must show a property for a run to have it (as Figure 2's
"obtains the optimal policy")."""


@dataclasses.dataclass(frozen=True)
class Necessary:
    """A part of a rule that it cannot hold without, read from some of its runs alone: once
    those are finished and the part fails, the rule fails, whatever the runs still owed hold."""

    runs: tuple[str, ...]
    judge: Callable[[dict[str, dict[str, Any]]], tuple[bool, str]]


@dataclasses.dataclass(frozen=True)
class Rule:
    """One claim, the runs (``env/label`` keys) its verdict reads, and how it reads them.

    ``judge(records)`` gets the records of :attr:`runs` (all present and at the least budget)
    and returns (holds, what it read); it raises :class:`NotRecorded` where a metric is missing.
    """

    figure: str
    claim: str
    rule: str
    runs: tuple[str, ...]
    judge: Callable[[dict[str, dict[str, Any]]], tuple[bool, str]]
    necessary: tuple[Necessary, ...] = ()

    @staticmethod
    def least(key: str) -> float:
        """The least share of the paper's budget at which the run ``key`` can be judged (its task's)."""
        return LEAST_BUDGETS[KIND[key.split("/")[0]]][0]

    @property
    def least_fraction(self) -> float:
        """The largest least budget of the runs the rule reads."""
        return max(self.least(key) for key in self.runs)


class NotRecorded(Exception):
    """A record lacks a metric that a rule reads."""


def verdict(rule: Rule, records: dict[str, dict[str, Any]]) -> tuple[str, str]:
    """(one of :data:`VERDICTS`, what the rule read or why it could not read it)."""
    missing = [key for key in rule.runs if key not in records]
    if missing:
        return settled_without(rule, records, missing) or (OWED, f"owed: {', '.join(missing)}")
    short = [key for key in rule.runs if records[key]["budget"]["fraction"] < rule.least(key) - 1e-9]
    if short:
        spent = ", ".join(f"{key} ran {records[key]['budget']['fraction']:.0%} of the paper's budget, needs "
                          f"{rule.least(key):.0%}" for key in short)
        return NOT_JUDGED, spent
    try:
        held, reading = rule.judge({key: records[key] for key in rule.runs})
    except NotRecorded as error:
        return NOT_RECORDED, str(error)
    return (HOLDS if held else FAILS), reading


def settled_without(rule: Rule, records: dict[str, dict[str, Any]], missing: list[str]) -> tuple[str, str] | None:
    """(fails, why) when a necessary part of ``rule`` already fails on finished runs at their
    least budget, though ``missing`` are owed; None while every part could still hold."""
    for part in rule.necessary:
        if any(key not in records or records[key]["budget"]["fraction"] < rule.least(key) - 1e-9
               for key in part.runs):
            continue
        try:
            held, reading = part.judge({key: records[key] for key in part.runs})
        except NotRecorded:
            continue
        if not held:
            return FAILS, f"{reading}: fails whatever the runs still owed hold ({', '.join(missing)})"
    return None


# -- what the rules share -------------------------------------------------------------------


def metric(record: dict[str, Any], name: str) -> np.ndarray:
    """(seeds, iterations) of a per-iteration metric; :class:`NotRecorded` when it is absent."""
    if name not in record["metrics"]:
        raise NotRecorded(f"{record['env']}/{record['label']} has no {name}")
    return np.asarray(record["metrics"][name], np.float64)


def at_share(record: dict[str, Any], name: str, share: float) -> np.ndarray:
    """Per seed, ``name`` at the end of the first iteration that spent ``share`` of the run's generations."""
    rows = metric(record, name)
    iterations = rows.shape[1]
    return rows[:, min(iterations, max(1, int(np.ceil(share * iterations - 1e-9)))) - 1]


def at_goal(record: dict[str, Any], radius: float) -> np.ndarray:
    """(seeds, iterations): the best policy ends within ``radius`` of the goal, read from its goal
    distance, which every record holds for every iteration (``reached_goal`` came later: the
    partial AntWall run lacks it for its first 38 iterations)."""
    return metric(record, "best_policy_goal_distance") <= radius


def generations_to_goal(record: dict[str, Any], radius: float) -> np.ndarray:
    """Per seed, the ES generations spent by the end of the first iteration whose best policy is
    at the goal (inf: never)."""
    hits = at_goal(record, radius)
    per_iteration = record["budget"]["total_generations"] / hits.shape[1]
    return np.asarray([(np.flatnonzero(h)[0] + 1) * per_iteration if h.any() else np.inf for h in hits])


def modes_learned(record: dict[str, Any], distance: float = MODE_DISTANCE_M) -> set[str]:
    """The directions ("fwd", "bwd") in which at least :data:`SEED_MAJORITY` seeds' final archives
    hold a policy whose final x lies ``distance`` or more that way (:data:`MODE_DISTANCE_M`)."""
    descriptors = np.asarray(record["archive"]["descriptors"], np.float64)  # (seeds, l, d)
    valid = np.asarray(record["archive"]["valid"], bool)
    x = descriptors[..., 0]
    seeds = {"fwd": (valid & (x >= distance)).any(axis=1), "bwd": (valid & (x <= -distance)).any(axis=1)}
    return {mode for mode, passed in seeds.items() if passed.sum() >= SEED_MAJORITY}


def population_modes(record: dict[str, Any], distance: float = MODE_DISTANCE_M) -> set[str] | None:
    """:func:`modes_learned` over what the algorithm itself holds at the end (its population's
    behaviours, ``record["population"]``) rather than its archive; None where the record has no
    population (an algorithm without one, or an older record)."""
    population = record.get("population")
    if not population:
        return None
    x = np.asarray(population["descriptors"], np.float64)[..., 0]  # (seeds, agents)
    seeds = {"fwd": (x >= distance).any(axis=1), "bwd": (x <= -distance).any(axis=1)}
    return {mode for mode, passed in seeds.items() if passed.sum() >= SEED_MAJORITY}


def centre_gaps(descriptors: np.ndarray, valid: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The distances between every two centres of one archive's clusters (each its valid
    policies' mean behaviour per label)."""
    valid = np.asarray(valid, bool)
    descriptors, labels = np.asarray(descriptors, np.float64)[valid], np.asarray(labels)[valid]
    centres = np.asarray([descriptors[labels == k].mean(0) for k in np.unique(labels)])
    return np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(len(centres), 1)]


def centre_spread(descriptors: np.ndarray, valid: np.ndarray, labels: np.ndarray) -> float:
    """The mean distance between the centres of one archive's clusters: how far apart the
    clusters lie. Unlike coverage on a grid, it neither counts archived policies nor saturates
    when the archive is full (0 for a single cluster)."""
    gaps = centre_gaps(descriptors, valid, labels)
    return float(gaps.mean()) if gaps.size else 0.0


def labelled_spreads(record: dict[str, Any]) -> list[tuple[int, np.ndarray]]:
    """(iteration, per-seed centre spread) of each snapshot that holds the selection's labels."""
    out = []
    for snapshot in record.get("snapshots") or []:
        if snapshot.get("labels") is None:
            continue
        per_seed = [centre_spread(d, v, lab) for d, v, lab in
                    zip(snapshot["descriptors"], snapshot["valid"], snapshot["labels"], strict=True)]
        out.append((int(snapshot["iteration"]), np.asarray(per_seed)))
    return out


def mean(values: np.ndarray) -> float:
    return float(np.mean(values))


def rank_test(a: np.ndarray, b: np.ndarray, alternative: str = "greater") -> float:
    """p of the one-sided Mann-Whitney U test that ``a``'s seeds score higher than ``b``'s
    (``alternative="less"``: lower). Exact without ties (with six seeds each the smallest p is
    1/924), by the normal approximation with them (scipy's "auto")."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(a, b, alternative=alternative, method="auto").pvalue)


def average_ranks(rows: list[np.ndarray]) -> np.ndarray:
    """The paper's Performance Ranking: each row's columns ranked by value (1 the highest, ties
    sharing their mean rank), averaged over the rows."""
    from scipy.stats import rankdata

    return np.mean([rankdata(-np.asarray(row, np.float64), method="average") for row in rows], axis=0)


__all__ = [
    "FAILS",
    "HOLDS",
    "LEAST_BUDGETS",
    "MODE_DISTANCE_M",
    "Necessary",
    "NOT_JUDGED",
    "NOT_RECORDED",
    "OWED",
    "Rule",
    "at_goal",
    "average_ranks",
    "at_share",
    "centre_gaps",
    "centre_spread",
    "generations_to_goal",
    "labelled_spreads",
    "modes_learned",
    "population_modes",
    "rank_test",
    "verdict",
]
