# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Table 1: navigation performance and coverage per configuration
#
# One row per configuration (method, NI, CS, execution scheme, and any other configuration
# column that varies, e.g. the number of humans), in the paper's row order: ORCA, then the PSE
# block, then the SSE block; in a block OffCP, ACP-A, ACP-W, ICP (NI = 3 with CS = 8 first).
#
# Aggregation (SPEC §8, `icp_pipeline.eval.metrics.aggregate`): mean ± std (ddof 0) over cases;
# NT, PL, ITR, CR over successful cases, SD over successful cases with at least one intrusion.
# The best value per execution scheme is in bold (highest SR, SD, CR; lowest ITR, PL, NT).
# `table1.csv` holds every number, the all-case statistics (`*_all`) and a `best` column.

# %%
from pathlib import Path

from IPython.display import Markdown, display

from icp_pipeline.analysis import load_runs, table1, table1_markdown, write_table1

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)

# %%
runs = load_runs(RUNS, verify=VERIFY)
print(runs.summary())

# %%
table = table1(runs.cases)
display(Markdown(table1_markdown(table)))

# %% [markdown]
# All-case values (failures included, where the metric is defined), beside the successful-case
# means above:

# %%
all_cases = ["label", "es", "n_cases", *(f"{m}_mean_all" for m in ("itr", "sd", "pl", "nt", "cr"))]
table[all_cases].round(3)

# %%
for path in write_table1(table, Path(OUT)):
    print("wrote", path)

# %% [markdown]
# Beside the paper's Table 1 (SPEC §9), for the configurations it has: each cell is
# "ours / paper" (means). "CR without t=0" leaves out the first frame, where the humans start
# from rest and no predictor can know their direction yet.

# %%
from icp_pipeline.analysis.paper import compare_with_paper, comparison_markdown  # noqa: E402

comparison = compare_with_paper(table, runs.cases)
if len(comparison):
    text = comparison_markdown(comparison)
    (Path(OUT) / "table1_vs_paper.md").write_text(text + "\n")
    display(Markdown(text))
