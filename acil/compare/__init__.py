"""The comparison grid: tasks x methods x data x seeds, resumable, with the paper's table.

Each run lives in ``<out>/runs/<task>/<method>/<data>/seed<k>/`` (``task`` with ``+`` written
``-``): the learner's ``progress.csv`` and TensorBoard events, ``evals.csv`` (the learning
curve), ``best_model.zip`` (SB3 save of the best checkpoint), and ``result.json``, written
atomically when the run has finished. A restarted grid skips every run whose ``result.json``
exists; a failed run leaves ``error.txt`` and is retried next time.

The reported numbers of a run are those of its best checkpoint (by the periodic evaluation's
score), re-evaluated on ``final_episodes`` fresh random initial states (reset seeds
``FINAL_SEED_OFFSET + 1000 * seed + k``, disjoint from the training and periodic-evaluation
seeds). ``d_dtw`` is always measured against the task's *original* expert demonstrations,
whatever the training data, so every method is scored alike.

Methods: the registered learners (:data:`baselines.registry.LEARNERS`: ``bc``, ``bco``,
``gail``, ``gaifo``, ``airl``, ``sail``, ``opolo``, ``cfil_s``, ``cfil_sa``, ``difo``) and
``dtwil``, which *is* ``bc`` trained on the DTWIL surrogate data (so ``dtwil`` always uses
``data="surrogate"`` and shares its run with ``bc``/``surrogate``; the table says so).

Modules: :mod:`~acil.compare.config` (the grid), :mod:`~acil.compare.data` (its datasets),
:mod:`~acil.compare.execute` (one run), :mod:`~acil.compare.backends` (local pool, Ray),
:mod:`~acil.compare.report` (tables, plots) and :mod:`~acil.compare.cli` (``acil compare``).

Example:
    >>> from acil.compare import CompareConfig, run_grid, write_report
    >>> cfg = CompareConfig(tasks=["M+B"], methods=["bc", "gail"], data=["original"],
    ...                     seeds=[0, 1, 2], out="runs/compare")     # doctest: +SKIP
    >>> run_grid(cfg)                                                 # doctest: +SKIP
    >>> write_report(cfg.out)                                         # doctest: +SKIP
"""


from acil.compare.backends import run_grid
from acil.compare.config import (
    DATA_KINDS,
    EXPERT_DATASETS,
    FINAL_SEED_OFFSET,
    METHOD_NAMES,
    METHODS,
    RESULT_FILE,
    CompareConfig,
    RunSpec,
    grid,
)
from acil.compare.data import check_data, expert_source, find_surrogate, load_data
from acil.compare.execute import execute_run
from acil.compare.report import (
    aggregate,
    load_results,
    plot_learning_curves,
    render_table,
    render_wall_clock,
    write_report,
)

__all__ = [
    "DATA_KINDS", "EXPERT_DATASETS", "FINAL_SEED_OFFSET", "METHOD_NAMES", "METHODS",
    "RESULT_FILE", "CompareConfig", "RunSpec", "aggregate", "check_data", "execute_run",
    "expert_source", "find_surrogate", "grid", "load_data", "load_results",
    "plot_learning_curves", "render_table", "render_wall_clock", "run_grid", "write_report",
]
