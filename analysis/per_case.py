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
# # ICP against the baselines, case by case (the paper's Figure 4, paired)
#
# Each dot is one test case (same crowd: same case index, number of humans, base seed and
# execution scheme) run by one ICP configuration and by a baseline (OffCP, ACP-A, ACP-W, ...):
# the difference ICP − baseline of CR, NT and ITR, over the pairs where both runs reached the
# goal (CR, NT and ITR are means over successful cases, SPEC §8). One row per execution scheme
# that has ICP and a baseline (the figure says which rows are missing), one column per metric,
# the same x axis for both schemes. The black diamond is the mean difference with its
# percentile bootstrap 95 % interval (cases resampled, `N_BOOT` resamples seeded with
# `BOOT_SEED`); the shaded side of zero is where ICP is better (higher CR, lower NT and ITR). The
# x axis spans the central 96 % of the differences: the few outside sit on its edge as
# triangles with their count. The ORCA robot (no predictor, another planner) is not paired.

# %%
from pathlib import Path

import numpy as np

from icp_pipeline.analysis import figures as F
from icp_pipeline.analysis import load_runs

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ICP_NI, ICP_CS = 3, 8  # ICP configuration shown (the first in paper order if absent)
N_BOOT, BOOT_SEED = 10_000, 0  # bootstrap of the mean differences
SHARE = 0.02  # share of the differences beyond each end of the x axis (drawn on the edge)

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
fig, notes = F.per_case_figure(
    runs.cases,
    ni=ICP_NI,
    cs=ICP_CS,
    rng=np.random.default_rng(BOOT_SEED),
    n_boot=N_BOOT,
    share=SHARE,
)
for note in notes:
    print(note)
print("wrote", F.save(fig, Path(OUT) / "per_case.png"))
