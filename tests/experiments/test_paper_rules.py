"""Every claim's rule on synthetic records: a set that passes it, one that fails it, one below
its least budget ("not judged at this budget"), one without a metric it reads ("not
recorded") and one without a run ("owed"); and the definitions the rules share."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from experiments.paper import claims as paper_claims
from experiments.paper import rules as paper_rules
from experiments.paper.rules import FAILS, HOLDS, NOT_JUDGED, NOT_RECORDED, OWED

SEEDS, ITERATIONS = 6, 20


def record(key: str, fraction: float = 1.0, **metrics: np.ndarray) -> dict:
    """A finished run's record: each metric (seeds, iterations), broadcast from what is given."""
    env, label = key.split("/")
    return {
        "env": env, "label": label, "algo": label,
        "budget": {"fraction": fraction, "iterations": ITERATIONS, "total_generations": 3000 * fraction},
        "metrics": {name: np.broadcast_to(np.asarray(v, np.float64), (SEEDS, ITERATIONS)).tolist()
                    for name, v in metrics.items()},
        "archive": {"descriptors": np.zeros((SEEDS, 4, 2)).tolist(), "valid": np.ones((SEEDS, 4), bool).tolist()},
        "snapshots": None,
    }


def curve(start: float, end: float) -> np.ndarray:
    return np.linspace(start, end, ITERATIONS)


def steps(first_hit: int | None) -> np.ndarray:
    """A goal distance that falls below the 1 m radius from iteration ``first_hit`` (1-based) on."""
    distance = np.full(ITERATIONS, 10.0)
    if first_hit is not None:
        distance[first_hit - 1:] = 0.5
    return distance


def antwall(algo: str, past: int = 0, goal_from: int | None = None, goal_seeds: int = 0,
            early: float = -5000.0) -> dict:
    """An AntWall record: ``past`` seeds end past the wall; ``goal_seeds`` reach the goal from
    iteration ``goal_from``; the best reward is ``early`` at 20 % of the run."""
    past_wall = np.zeros((SEEDS, ITERATIONS))
    past_wall[:past, -1] = 1.0
    distance = np.tile(steps(None), (SEEDS, 1))
    distance[:goal_seeds] = steps(goal_from)
    best = np.tile(curve(early - 100, early + 1000), (SEEDS, 1))
    best[:, ITERATIONS // 5 - 1] = early
    return record(f"antwall/{algo}", best_reward=best, best_policy_past_wall=past_wall,
                  best_policy_goal_distance=distance)


def with_modes(r: dict, fwd: int, bwd: int, distance: float = 30.0) -> dict:
    """``fwd`` seeds' archives hold a policy ending ``distance`` forward, ``bwd`` seeds' one backward."""
    d = np.zeros((SEEDS, 4, 2))
    d[:fwd, 0, 0], d[:bwd, 1, 0] = distance, -distance
    r["archive"]["descriptors"] = d.tolist()
    return r


def fwdbwd(env: str, algo: str, fwd: int, bwd: int, value: float = 1000.0, fraction: float = 0.5) -> dict:
    r = record(f"{env}/{algo}", fraction, archive_max_fwd=value, archive_max_bwd=value)
    return with_modes(r, fwd, bwd)


def figure2_records(**changes) -> dict:
    """Records on which all four of Figure 2's rules hold; ``changes`` replace runs."""
    runs = {"vanilla_es": antwall("vanilla_es", past=1), "dvd_es": antwall("dvd_es"),
            "nsr_es": antwall("nsr_es", early=-1000.0), "qd_rl": antwall("qd_rl", past=6, goal_from=16, goal_seeds=5),
            "edocs": antwall("edocs", past=6, goal_from=4, goal_seeds=6), "cvt_es": antwall("cvt_es", goal_from=20,
                                                                                             goal_seeds=1),
            "me_es": antwall("me_es")}
    runs.update(changes)
    return {f"antwall/{a}": r for a, r in runs.items()}


def table2_records(**changes) -> dict:
    """Records on which all five of Table 2's rules hold."""
    modes = {"vanilla_es": {"halfcheetah_fwdbwd": (0, 6), "ant_fwdbwd": (6, 0)},
             "dvd_es": {"halfcheetah_fwdbwd": (0, 6), "ant_fwdbwd": (6, 6)}}
    values = {"edocs": 5000.0, "qd_rl": 4000.0, "me_es": 3900.0, "dvd_es": 3000.0, "cvt_es": 3500.0, "nsr_es": 2000.0,
              "vanilla_es": 100.0}
    out = {}
    for env in paper_claims.FWDBWD:
        for algo, value in values.items():
            fwd, bwd = modes.get(algo, {}).get(env, (6, 6))
            out[f"{env}/{algo}"] = fwdbwd(env, algo, fwd, bwd, value)
    out.update(changes)
    return out


def figure3_records(**changes) -> dict:
    """Records on which Figure 3's three rules hold: EDO-CS above all from the start, except that
    on Humanoid NSR-ES is above it early and below it at the end."""
    out = {}
    for env in paper_claims.STANDARD:
        for algo in paper_claims.FIGURE_3_ALGOS:
            best = curve(0, 3000) if algo == "edocs" else curve(0, 1000) - 1
            if env == "humanoid" and algo == "nsr_es":
                best = np.where(np.arange(ITERATIONS) < 10, 5000.0, 500.0)
            out[f"{env}/{algo}"] = record(f"{env}/{algo}", 0.5, best_reward=best)
    out.update(changes)
    return out


def figure4_record(first_spread: float, last_spread: float, iterations=(5, 10, 20), labels=True) -> dict:
    """antwall/edocs with snapshots of two clusters per seed at ±spread/2 on x."""
    r = antwall("edocs", past=6, goal_from=4, goal_seeds=6)
    snapshots = []
    for i, spread in zip(iterations, np.linspace(first_spread, last_spread, len(iterations)), strict=True):
        d = np.zeros((SEEDS, 4, 2))
        d[:, :2, 0], d[:, 2:, 0] = -spread / 2, spread / 2
        snapshots.append({"iteration": i, "descriptors": d.tolist(), "valid": np.ones((SEEDS, 4), bool).tolist(),
                          "labels": [[0, 0, 1, 1]] * SEEDS if labels else None})
    r["snapshots"] = snapshots
    return {"antwall/edocs": r}


def rule(figure: str, starts: str) -> paper_rules.Rule:
    (found,) = [r for r in paper_claims.RULES if r.figure == figure and r.claim.startswith(starts)]
    return found


def judged(figure: str, starts: str, records: dict) -> str:
    return paper_rules.verdict(rule(figure, starts), records)[0]


# -- each rule: holds, fails, not judged, not recorded, owed --------------------------------

CASES = [
    # (figure, claim start, records where it holds, records where it fails)
    ("Figure 2", "both Vanilla ES", figure2_records(), figure2_records(dvd_es=antwall("dvd_es", past=2))),
    ("Figure 2", "NSR-ES can converge", figure2_records(), figure2_records(nsr_es=antwall("nsr_es", early=-6000.0))),
    ("Figure 2", "NSR-ES can converge", figure2_records(), figure2_records(nsr_es=antwall("nsr_es", past=3,
                                                                                          early=-1000.0))),
    ("Figure 2", "only QD-RL", figure2_records(), figure2_records(me_es=antwall("me_es", goal_from=18, goal_seeds=2))),
    ("Figure 2", "only QD-RL", figure2_records(), figure2_records(qd_rl=antwall("qd_rl", goal_from=16, goal_seeds=3))),
    ("Figure 2", "EDO-CS can converge", figure2_records(),
     figure2_records(edocs=antwall("edocs", goal_from=10, goal_seeds=6))),  # 10 > half of QD-RL's 16
    ("Figure 4", "the solutions", figure4_record(4.0, 8.0), figure4_record(0.3, 8.0)),
    ("Figure 4", "as the optimization", figure4_record(4.0, 8.0), figure4_record(8.0, 4.0)),
    ("Table 2", "EDO-CS can learn", table2_records(),
     table2_records(**{"ant_fwdbwd/qd_rl": fwdbwd("ant_fwdbwd", "qd_rl", 6, 6, 6000.0)})),
    ("Table 2", "Vanilla ES which", table2_records(),
     table2_records(**{"ant_fwdbwd/vanilla_es": fwdbwd("ant_fwdbwd", "vanilla_es", 6, 6, 100.0)})),
    ("Table 2", "DvD-ES can learn", table2_records(),
     table2_records(**{"ant_fwdbwd/dvd_es": fwdbwd("ant_fwdbwd", "dvd_es", 6, 3, 3000.0)})),
    ("Table 2", "NSR-ES, ME-ES", table2_records(),
     table2_records(**{"halfcheetah_fwdbwd/cvt_es": fwdbwd("halfcheetah_fwdbwd", "cvt_es", 6, 0, 3500.0)})),
    ("Table 2", "all the other", table2_records(),
     table2_records(**{f"{env}/nsr_es": fwdbwd(env, "nsr_es", 6, 6, 50.0) for env in paper_claims.FWDBWD})),
    ("Figure 3", "EDO-CS can always", figure3_records(),
     figure3_records(**{"ant/cvt_es": record("ant/cvt_es", 0.5, best_reward=curve(0, 4000))})),
    ("Figure 3", "Vanilla ES and NSR-ES", figure3_records(),
     figure3_records(**{"humanoid/nsr_es": record("humanoid/nsr_es", 0.5, best_reward=curve(0, 1000) - 1)})),
    ("Figure 3", "the performance of DvD-ES", figure3_records(),
     figure3_records(**{"walker2d/qd_rl": record("walker2d/qd_rl", 0.5, best_reward=np.full(ITERATIONS, 100.0))})),
]


# -- Appendix A.2 ---------------------------------------------------------------------------


def grid_records(rows, field: str, values: tuple, value, extra: str = "") -> dict:
    """A record per row task and value of ``field``, every metric ``value(v)`` at the end."""
    out = {}
    for env, _ in rows:
        for v in values:
            key = f"{env}/{paper_claims.label(env, field, v, extra)}"
            fraction = paper_rules.Rule.least(key)
            x = value(v)
            out[key] = record(key, fraction, best_reward=x, archive_max_fwd=x, archive_max_bwd=x)
    return out


def algo_records(algos: tuple[str, ...], value) -> dict:
    out = {}
    for env, _ in paper_claims.APPENDIX_ROWS:
        for algo in algos:
            key = f"{env}/{algo}"
            x = value(algo)
            out[key] = record(key, paper_rules.Rule.least(key), best_reward=x, archive_max_fwd=x, archive_max_bwd=x)
    return out


ROWS, T8, T9 = paper_claims.APPENDIX_ROWS, paper_claims.TABLE_8_ROWS, paper_claims.TABLE_9_ROWS
APPENDIX_CASES = [
    ("Table 5", "the adaptive",
     grid_records(ROWS, "fixed_lambda", (None, 0.0, 0.5), lambda v: 100 if v is None else 50),
     grid_records(ROWS, "fixed_lambda", (None, 0.0, 0.5), lambda v: 150 if v == 0.5 else 100)),
    ("Table 6", "the EDO-CS",
     algo_records(("edocs", "edo_dos_pair", "edo_dos_det"), lambda a: 100 if a == "edocs" else 50),
     algo_records(("edocs", "edo_dos_pair", "edo_dos_det"), lambda a: 150 if a == "edo_dos_det" else 100)),
    ("Figure 5", "these clustering", grid_records(ROWS, "clustering", ("kmeans", "ward", "spectral", "birch"),
                                                  lambda c: 50 if c == "birch" else 100),
     grid_records(ROWS, "clustering", ("kmeans", "ward", "spectral", "birch"), lambda c: 100)),  # BIRCH not below
    ("Table 8", "the performance of EDO-CS", grid_records(T8, "generations_per_iteration", (1, 5, 10, 15, 20),
                                                          lambda t: 10 if t == 1 else 100),
     grid_records(T8, "generations_per_iteration", (1, 5, 10, 15, 20), lambda t: {1: 10, 20: 300}.get(t, 100))),
    ("Table 9", "the default population",
     grid_records(T9, "num_selected", (3, 5, 7, 9), lambda k: 100 if k == 5 else 50),
     grid_records(T9, "num_selected", (3, 5, 7, 9), lambda k: 200 if k == 3 else 100)),
    ("Figure 6", "a larger population", grid_records(ROWS, "num_selected", (3, 5, 7, 9), lambda k: 50 * k,
                                                     "_budget_perslot"),
     grid_records(ROWS, "num_selected", (3, 5, 7, 9), lambda k: 50 * min(k, 7), "_budget_perslot")),
    ("Figure 7", "if the archive size", grid_records(ROWS, "archive_size", (20, 50, 100, 200),
                                                    lambda n: {20: 50, 50: 100, 100: 120, 200: 60}[n]),
     grid_records(ROWS, "archive_size", (20, 50, 100, 200), lambda n: n)),  # the largest archive the best
]


CASES += APPENDIX_CASES

MODE_RULES = ("Vanilla ES which", "DvD-ES can learn", "NSR-ES, ME-ES")  # read the archive's behaviours


@pytest.mark.parametrize("figure,starts,holding,failing", CASES, ids=[f"{c[0]}: {c[1]}" for c in CASES])
def test_each_rule_holds_fails_and_says_why_it_cannot_judge(figure, starts, holding, failing):
    the_rule = rule(figure, starts)
    assert paper_rules.verdict(the_rule, holding)[0] == HOLDS, paper_rules.verdict(the_rule, holding)
    assert paper_rules.verdict(the_rule, failing)[0] == FAILS, paper_rules.verdict(the_rule, failing)
    # Below the least budget: neither.
    short = copy.deepcopy(holding)
    key = the_rule.runs[0]
    short[key]["budget"]["fraction"] = the_rule.least(key) / 2
    said, why = paper_rules.verdict(the_rule, short)
    assert said == NOT_JUDGED
    assert why == f"{key} ran {the_rule.least(key) / 2:.0%} of the paper's budget, needs {the_rule.least(key):.0%}"
    # A run not finished: owed.
    assert paper_rules.verdict(the_rule, {k: v for k, v in holding.items() if k != key})[0] == OWED
    # A record without a metric the rule reads: not recorded.
    bare = copy.deepcopy(holding)
    for r in bare.values():
        r["metrics"], r["snapshots"] = {}, None
        r["archive"]["descriptors"] = np.zeros((SEEDS, 4, 2)).tolist()
    said, _ = paper_rules.verdict(the_rule, bare)
    if starts in MODE_RULES:
        assert said == FAILS  # the modes read the archive, which every record holds: none is learned
    else:
        assert said == NOT_RECORDED


def test_every_rule_has_a_case():
    covered = {(figure, starts) for figure, starts, *_ in CASES}
    for r in paper_claims.RULES:
        assert any(r.figure == f and r.claim.startswith(s) for f, s in covered), r.claim


def test_the_least_budgets_follow_the_task():
    assert rule("Figure 2", "both Vanilla ES").least_fraction == 1.0
    assert rule("Table 2", "Vanilla ES which").least_fraction == 0.5
    # At the plan's 20 % a FwdBwd claim is not judged, however its runs came out.
    records = table2_records()
    for r in records.values():
        r["budget"]["fraction"] = 0.2
    assert judged("Table 2", "Vanilla ES which", records) == NOT_JUDGED


# -- the shared definitions -----------------------------------------------------------------


def test_a_standing_ant_learns_no_mode_and_a_walking_one_learns_its_direction():
    # Brax's healthy reward: a standing ant scores about +1 000 in both test tasks, yet moves nowhere.
    standing = with_modes(record("ant_fwdbwd/x", archive_max_fwd=1000.0, archive_max_bwd=1000.0), 0, 0)
    assert paper_rules.modes_learned(standing) == set()
    assert paper_rules.modes_learned(with_modes(record("ant_fwdbwd/x"), 6, 0)) == {"fwd"}
    assert paper_rules.modes_learned(with_modes(record("ant_fwdbwd/x"), 4, 4)) == {"fwd", "bwd"}
    assert paper_rules.modes_learned(with_modes(record("ant_fwdbwd/x"), 3, 6)) == {"bwd"}  # three seeds are not four
    assert paper_rules.modes_learned(with_modes(record("ant_fwdbwd/x"), 6, 6, distance=19.9)) == set()  # under 20 m
    # An invalid slot's behaviour does not count.
    r = with_modes(record("ant_fwdbwd/x"), 6, 0)
    r["archive"]["valid"] = np.zeros((SEEDS, 4), bool).tolist()
    r["archive"]["valid"][0][1] = True
    assert paper_rules.modes_learned(r) == set()


def test_centre_spread_is_the_mean_distance_between_cluster_means():
    d = np.array([[0.0, 0.0], [2.0, 0.0], [10.0, 0.0], [0.0, 6.0], [99.0, 99.0]])
    valid = np.array([True, True, True, True, False])
    labels = np.array([0, 0, 1, 2, 1])
    # centres (1, 0), (10, 0), (0, 6): distances 9, sqrt(37), sqrt(136)
    expected = (9 + np.sqrt(37) + np.sqrt(136)) / 3
    assert paper_rules.centre_spread(d, valid, labels) == pytest.approx(expected)
    assert paper_rules.centre_spread(d, valid, np.zeros(5, int)) == 0.0


def test_time_to_the_goal_reads_the_goal_distance_recorded_throughout():
    r = record("antwall/edocs", best_policy_goal_distance=np.tile(steps(5), (SEEDS, 1)))
    r["metrics"]["best_policy_goal_distance"][1] = steps(None).tolist()
    gens = paper_rules.generations_to_goal(r, radius=1.0)
    per_iteration = 3000 / ITERATIONS
    assert gens[0] == 5 * per_iteration and np.isinf(gens[1])
    # reached_goal may be missing (the partial run's first 38 iterations): it is not read.
    assert "reached_goal" not in r["metrics"]


def test_at_share_is_the_first_iteration_that_spent_the_share():
    r = record("hopper/edocs", best_reward=np.arange(ITERATIONS))
    assert paper_rules.at_share(r, "best_reward", 0.2).tolist() == [3.0] * SEEDS  # iteration 4 of 20
    assert paper_rules.at_share(r, "best_reward", 1.0).tolist() == [19.0] * SEEDS


def test_the_verdict_table_names_every_rule():
    table = paper_claims.verdict_table({})
    assert table.count("\n| ") == len(paper_claims.RULES) and table.count("| owed |") == len(paper_claims.RULES)


def test_the_plan_says_which_claims_its_budgets_can_judge():
    from experiments.paper import PLAN

    judgeable = paper_claims.judgeable_at_plan({entry.key: entry.fraction for entry in PLAN})
    # AntWall runs the paper's whole budget, the 1000-step tasks their least budget, 50 % of it:
    # every claim is judged.
    assert judgeable == {"Figure 2": (4, 4), "Figure 4": (2, 2), "Table 2": (5, 5), "Figure 3": (3, 3),
                         **{f: (1, 1) for f in ("Table 5", "Table 6", "Figure 5", "Table 8", "Table 9", "Figure 6",
                                                "Figure 7")}}
    # At 20 % of the budget for the 1000-step tasks none of theirs is, nor Appendix A.2's, which read them too.
    at_fifth = {entry.key: min(entry.fraction, 0.2) if entry.env != "antwall" else 1.0 for entry in PLAN}
    assert paper_claims.judgeable_at_plan(at_fifth)["Table 2"] == (0, 5)
    assert paper_claims.judgeable_at_plan(at_fifth)["Table 5"] == (0, 1)
    assert paper_claims.judgeable_at_plan(at_fifth)["Figure 2"] == (4, 4)
    assert paper_claims.judgeable_at_plan({})["Figure 2"] == (0, 4)


@pytest.mark.parametrize("figure,starts,holding,failing", APPENDIX_CASES, ids=[c[0] for c in APPENDIX_CASES])
def test_each_appendix_rule_reads_its_own_runs(figure, starts, holding, failing):
    the_rule = rule(figure, starts)
    assert set(the_rule.runs) == set(holding)  # every run it reads, and only those
    assert judged(figure, starts, holding) == HOLDS and judged(figure, starts, failing) == FAILS


def test_within_spread_and_table_9s_sum():
    from experiments.paper.claims import _within_spread, final_values

    assert _within_spread(np.array([1.0, 3.0]), np.array([2.5, 2.5]))  # |2 - 2.5| <= std 1
    assert not _within_spread(np.array([1.0, 1.0]), np.array([2.5, 2.5]))
    r = record("halfcheetah_fwdbwd/edocs", archive_max_fwd=4284.0, archive_max_bwd=6548.0)
    assert final_values(r, "fwd+bwd").tolist() == [10832.0] * SEEDS  # the paper's Fwd + Bwd


def test_vanilla_es_and_dvd_es_report_their_own_population_beside_the_archive():
    records = table2_records()
    for env in paper_claims.FWDBWD:
        d = np.zeros((SEEDS, 1, 2))
        d[:, 0, 0] = 30.0 if env == "ant_fwdbwd" else -30.0
        records[f"{env}/vanilla_es"]["population"] = {"descriptors": d.tolist(),
                                                      "rewards": np.zeros((SEEDS, 1)).tolist()}
    said, reading = judged("Table 2", "Vanilla ES which", records), rule("Table 2", "Vanilla ES which")
    _, text = paper_rules.verdict(reading, records)
    assert said == HOLDS
    assert text == ("archive: halfcheetah_fwdbwd: bwd; ant_fwdbwd: fwd; its population: halfcheetah_fwdbwd: bwd; "
                    "ant_fwdbwd: fwd")
    _, dvd = paper_rules.verdict(rule("Table 2", "DvD-ES can learn"), records)
    assert dvd.endswith("; its population: not recorded")
    assert paper_rules.population_modes({"population": None}) is None


def test_a_rule_fails_before_its_last_run_when_a_necessary_part_already_fails():
    only_qd_rl = rule("Figure 2", "only QD-RL")
    trapped_qd_rl = {"antwall/qd_rl": antwall("qd_rl", past=1)}  # at the goal in no seed; the others owed
    said, why = paper_rules.verdict(only_qd_rl, trapped_qd_rl)
    assert said == FAILS and why.startswith("qd_rl at the goal at the end in 0 seeds: fails whatever")
    assert "antwall/vanilla_es" in why
    # QD-RL at the goal in five seeds: the rule still waits for the other baselines.
    assert paper_rules.verdict(only_qd_rl, {"antwall/qd_rl": antwall("qd_rl", goal_from=16, goal_seeds=5)})[0] == OWED
    # One other baseline at the goal in two seeds settles it too, with QD-RL still owed.
    said, why = paper_rules.verdict(only_qd_rl, {"antwall/cvt_es": antwall("cvt_es", goal_from=10, goal_seeds=2)})
    assert said == FAILS and why.startswith("cvt_es at the goal at the end in 2 seeds")
    # A part read below its least budget settles nothing.
    short = antwall("qd_rl", past=1)
    short["budget"]["fraction"] = 0.5
    assert paper_rules.verdict(only_qd_rl, {"antwall/qd_rl": short})[0] == OWED
