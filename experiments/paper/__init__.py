"""The paper's experiments at the paper's budget, run piecewise on a GPU: plan, price, status, run, report.

    python -m experiments.paper status                       # each run: done, partial or missing; its price
    python -m experiments.paper run --budget-s 540           # run the plan in order for 540 s, then stop
    python -m experiments.paper run --only antwall --budget-s 540
    python -m experiments.paper run --only antwall/qd_rl antwall/dvd_es --concurrent 2   # two programs at once
    python -m experiments.paper report                       # tables and figures from the finished runs
    python -m experiments.paper pack                         # partial runs' checkpoints -> partial.tgz (commit it)
    python -m experiments.paper run --worker 0 --workers 4   # worker 0 of 4 (one a GPU) into the same results

Run from the repository's root (``-m`` finds ``experiments`` there).

The plan (``PLAN``), in the order it runs, with the six seeds of §4 (2016-2021) vmapped
in one program per run (:func:`edocs_jax.train_seeds`):

1. AntWall (Figure 2): every algorithm of Table 1 at ``Config.paper("antwall")``; Figure 4 is
   the EDO-CS run's archive, recorded at every chunk end;
2. Table 5 on AntWall: EDO-CS with λ fixed at 0 and at 0.5 instead of the bandit, the two
   runs × six seeds in one program (``Entry.together``, :func:`edocs_jax.train_variants`);
   so, on every task, are Vanilla ES and NSR-ES (:data:`ONE_PARENT`);
3. Table 2: HalfCheetahFwdBwd and AntFwdBwd, every algorithm;
4. Figure 3: Hopper, Walker2d, Ant, Humanoid, every algorithm but ME-ES (§4.3);
5. Appendix A.2, in its order: Table 5 on the FwdBwd tasks; Table 6 (EDO-DOS pair and det);
   Figure 5 (Ward's HAC, BIRCH, spectral); Table 8 (T' = 1, 5, 10, 15, 20); Table 9 (K = 3,
   5, 7, 9 at the same interactions); Figure 6 (the same K at the same iterations); Figure 7
   (l = 20, 50, 100, 200). Each is EDO-CS with one setting changed; the task's own setting is
   its ``env/edocs`` run above, which every such table reads. Table 7 (the time of one
   selection) is a benchmark, not a run.

Each task runs its fraction of the paper's budget (T = 3000 ES generations in all,
``Config.num_generations``; :data:`FRACTIONS`), the largest whole number of iterations within
it (:func:`budget_generations`), and every table shows the generations each run spent.
``status`` prices every run from the rates measured in ``experiments/results/bench_warp_h100.json``
(:func:`price`) and adds them up; it only reads (the committed partial runs from
``partial.tgz`` itself where they are not unpacked). GPU time comes in calls of at most ten
minutes, so ``run`` works against a wall-clock budget: it checkpoints every run after every chunk of
iterations under ``results/paper/checkpoints/`` (orbax; not committed, carried from one GPU
call to the next), stops a run at the last chunk end that fits (saving a checkpoint there), and
the next ``run`` resumes it with the same result as an uninterrupted run. A finished run writes
``results/paper/<env>/<run>.json`` (committed, small): the config, the budget spent, card and
versions, GPU seconds over all its calls, per-seed per-iteration metrics, the final archives'
rewards, behaviours and task scores, the best policy of each seed (parameters and observation
statistics, float32 in base64), and for EDO-CS the archive's behaviours at every chunk end.
A partial run's ``progress.json`` (GPU seconds and calls so far) sits beside its checkpoint;
``pack`` puts the partial runs into ``results/paper/partial.tgz``, committed so that a later
run, on a fresh checkout, resumes them (``run`` and ``pack`` unpack it when no checkpoints
are present).

The modules, by job:

- :mod:`~experiments.paper.plan`: :data:`PLAN`, each task's budget fraction, a run's config,
  paths and state, the programs and a worker's share;
- :mod:`~experiments.paper.rates` and :mod:`~experiments.paper.pricing`: the measured rates
  and each program's price; :mod:`~experiments.paper.physics`: MJX-Warp or MJX-JAX per task;
- :mod:`~experiments.paper.running`, :mod:`~experiments.paper.records` and
  :mod:`~experiments.paper.packing`: ``run``, a finished run's record, ``partial.tgz``;
- :mod:`~experiments.paper.status`: ``status``;
- :mod:`~experiments.paper.rules` and :mod:`~experiments.paper.claims`: the verdict rules and
  the paper's claims as rules; :mod:`~experiments.paper.report` and
  :mod:`~experiments.paper.figures`: ``summary.md``'s tables and its figures;
- :mod:`~experiments.paper.cli`: the command (``__main__.py`` runs it).

The names below are the package's: ``from experiments import paper`` then ``paper.PLAN``,
``paper.status(...)``, ``paper.run(...)``.
"""

from experiments.paper.cli import main
from experiments.paper.packing import PARTIAL, pack, readable_checkpoints, unpack
from experiments.paper.physics import (
    AGREEMENT_FILE,
    FLOOR_FILES,
    PHYSICS,
    WARP_GAP_SE,
    WARP_REL_DIFF_FLOOR,
    measured_physics,
    physics_of,
    warp_agrees,
)
from experiments.paper.plan import (
    APPENDIX_TASKS,
    ARCHIVE_SIZES,
    CHUNKS_PER_RUN,
    CLUSTERINGS,
    FIGURE_2,
    FRACTION_1000_STEPS,
    FRACTIONS,
    FWDBWD,
    K_VALUES,
    ONE_PARENT,
    PLAN,
    ROOT,
    STANDARD,
    T_PRIMES,
    TABLE_8_TASKS,
    TABLE_9_TASKS,
    Entry,
    ablation,
    budget_generations,
    checkpoint_dir,
    config_of,
    figure_entry,
    grid,
    group_of,
    paper_generations,
    programs,
    progress_path,
    result_path,
    selected,
    settings,
    share,
    state_of,
    task_fraction,
)
from experiments.paper.pricing import CALL_S, IMPLEMENTATIONS, PRICED_FROM, START_S, Price, price
from experiments.paper.rates import RATES_FILES, Rate, read_rates
from experiments.paper.records import best_policies, population_of, record, rounded
from experiments.paper.running import (
    SAVE_MARGIN_S,
    START_MARGIN_S,
    call_summary,
    device_name,
    format_timings,
    run,
    run_entries,
    run_entry,
)
from experiments.paper.status import so_far, status

__all__ = [
    "AGREEMENT_FILE", "APPENDIX_TASKS", "ARCHIVE_SIZES", "CALL_S", "CHUNKS_PER_RUN", "CLUSTERINGS", "FIGURE_2",
    "FLOOR_FILES", "FRACTIONS", "FRACTION_1000_STEPS", "FWDBWD", "IMPLEMENTATIONS", "K_VALUES", "ONE_PARENT",
    "PARTIAL", "PHYSICS", "PLAN", "PRICED_FROM", "RATES_FILES", "ROOT", "SAVE_MARGIN_S", "STANDARD", "START_MARGIN_S",
    "START_S", "TABLE_8_TASKS", "TABLE_9_TASKS", "T_PRIMES", "WARP_GAP_SE", "WARP_REL_DIFF_FLOOR", "Entry", "Price",
    "Rate", "ablation", "best_policies", "budget_generations", "call_summary", "checkpoint_dir", "config_of",
    "device_name", "figure_entry", "format_timings", "grid", "group_of", "main", "measured_physics", "pack",
    "paper_generations", "physics_of", "population_of", "price", "programs", "progress_path", "read_rates",
    "readable_checkpoints", "record", "result_path", "rounded", "run", "run_entries", "run_entry", "selected",
    "settings", "share", "so_far", "state_of", "status", "task_fraction", "unpack", "warp_agrees",
]
