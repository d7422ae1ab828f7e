"""Analysis of job folders: one table of cases, the paper's Table 1, notebook execution.

``python -m icp_pipeline.analysis RUN... --out DIR`` runs the notebooks of the repository's
``analysis/`` folder; the notebooks import the helpers below. No Hydra here.
"""

from icp_pipeline.analysis.tables import (
    BEST,
    CONFIG_COLUMNS,
    STAGES,
    AnalysisInputError,
    Runs,
    config_labels,
    find_jobs,
    load_runs,
    pair_cases,
    paper_order,
    summarise,
    table1,
    table1_latex,
    table1_markdown,
    write_table1,
)

__all__ = [
    "BEST",
    "CONFIG_COLUMNS",
    "STAGES",
    "AnalysisInputError",
    "Runs",
    "config_labels",
    "find_jobs",
    "load_runs",
    "pair_cases",
    "paper_order",
    "summarise",
    "table1",
    "table1_latex",
    "table1_markdown",
    "write_table1",
]
