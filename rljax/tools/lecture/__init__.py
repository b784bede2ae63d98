"""The lecture's experiment (ppo_notes.md, Appendix B): REINFORCE, REINFORCE with a baseline
and PPO on CartPole-v1 and Acrobot-v1 at learning rates {0.01, 0.1, 1.0} x seeds, each
algorithm's grid one vmapped program; curves, a table and the notes' claims checked on the data.

`grids` builds and runs the grids, `verdicts` turns their metrics into episodes, summaries and
the claims' verdicts, `report` runs the whole experiment and writes its report and figures.
Every name is importable from here: `from rljax.tools import lecture; lecture.run_experiment`.
"""

from __future__ import annotations

from rljax.runtime.engine import compile_grid
from rljax.tools.lecture.grids import (ALGORITHMS, ENVS, FULL_BUDGETS, LABELS, LEARNING_RATES,
                                       QUICK_BUDGETS, QUICK_SEEDS, grid_cells, make_config,
                                       run_grid, run_grids)
from rljax.tools.lecture.report import plot, report_markdown, run_experiment, table_markdown
from rljax.tools.lecture.verdicts import (WINDOW, _best, _censored_verdict, _median, claims,
                                          episode_sequences, first_crossing, running_mean,
                                          summarise, summarise_grid)

__all__ = [
    "ALGORITHMS", "ENVS", "FULL_BUDGETS", "LABELS", "LEARNING_RATES", "QUICK_BUDGETS",
    "QUICK_SEEDS", "WINDOW", "claims", "compile_grid", "episode_sequences", "first_crossing",
    "grid_cells", "make_config", "plot", "report_markdown", "run_experiment", "run_grid",
    "run_grids", "running_mean", "summarise", "summarise_grid", "table_markdown",
    # private, for the verdict rules' tests
    "_best", "_censored_verdict", "_median",
]
