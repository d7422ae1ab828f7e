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
# # Planning time by stage
#
# Each planning step records the seconds spent per stage (`steps.parquet`, `time_<stage>`):
# prediction on the real history, calibration rollouts, prediction on the calibration windows,
# conformal quantiles, MPC solves, and the ORCA robot's own step. The first planning step of every
# job folder is left out: it pays one-off start-up costs (numba kernels loaded or compiled, the
# predictor's first call) of up to a second.
#
# The figure has one panel per method and one stacked horizontal bar per configuration: the
# **mean ms per planning step** of every stage over every step (so the stages add up to the mean
# total), on a linear scale shared by the panels; the whisker is the percentile bootstrap 95 %
# interval of the mean total with whole cases resampled (the steps of one case are not
# independent; `N_BOOT` resamples seeded with `BOOT_SEED`), and the mean total is written at the
# bar's end. The real-time budget (the replanning period: 1250 ms in PSE, 250 ms in SSE) lies far
# beyond the scale and is named in the legend.
#
# `runtime.csv` holds mean, standard deviation and median per stage and configuration, the
# normal-approximation half-width `time_total_ci95` (± 1.96 standard errors over steps) and the
# case-resampled interval of the figure (`time_total_lo`, `time_total_hi`).

# %%
from pathlib import Path

import numpy as np

from icp_pipeline.analysis import CONFIG_COLUMNS, STAGES, config_labels, load_runs, paper_order
from icp_pipeline.analysis import figures as F

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
N_BOOT, BOOT_SEED = 10_000, 0  # bootstrap of the mean total per planning step

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
steps = runs.steps()
first = steps.sort_values(["case", "t"]).groupby("job").head(1).index  # start-up step per job
kept = steps.drop(index=first)
stage_cols = [f"time_{s}" for s in STAGES]
columns = [*stage_cols, "time_total"]
keys = list(CONFIG_COLUMNS)
grouped = kept.groupby(keys, dropna=False)
stats = grouped[columns].mean() * 1e3  # ms
stats = stats.join(grouped[columns].std(ddof=1).mul(1e3).add_suffix("_std"))
stats = stats.join(grouped[columns].median().mul(1e3).add_suffix("_median"))
stats["steps"] = grouped.size()
stats["time_total_ci95"] = 1.96 * stats["time_total_std"] / np.sqrt(stats["steps"])
intervals = F.runtime_intervals(F.runtime_by_case(steps), np.random.default_rng(BOOT_SEED), N_BOOT)
bounds = intervals[[*keys, "time_total_lo", "time_total_hi"]]
stats = paper_order(stats.reset_index().merge(bounds, on=keys, how="left"))
stats.insert(0, "label", config_labels(stats, exclude=("humans",)))
stats.to_csv(Path(OUT) / "runtime.csv", index=False)
stats[["label", "es", "humans", "steps", *columns, "time_total_lo", "time_total_hi"]].round(2)

# %%
fig, notes = F.runtime_figure(intervals)
for note in notes:
    print(note)
print("wrote", F.save(fig, Path(OUT) / "runtime.png"))
