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
# # Figure 3: navigation and coverage against crowd density (PSE)
#
# For every method configuration run with the PSE execution scheme at more than one crowd size
# (and the ORCA robot, which has no execution scheme): SR, CR, NT and ITR against the number of
# humans, one panel per metric, one line per configuration with its 95 % interval as a band: the
# Wilson score interval for SR (over all cases), the percentile bootstrap interval of the mean
# for CR, NT and ITR (over successful cases, as Table 1; cases resampled, `N_BOOT` resamples
# seeded with `BOOT_SEED`). n per point is in `density.csv`. The dotted line is CR's target
# 1 − α. Configurations run at a single crowd size (Table 1's NI/CS variants) are left out:
# they have no trend to show. ORCA has no CR (it predicts nothing); the legend says so.
#
# The paper's claims to check: OffCP has the lowest CR; ACP-W falls below 0.75 in several
# 5-human cases; ICP's CR is high and stable for every crowd size. `density.csv` also gives per
# configuration the fallback uses per case, the collisions within 5 frames after a fallback and
# the saturated radii per planning step (issue 26: the study runs both fallbacks).

# %%
from pathlib import Path

import numpy as np

from icp_pipeline.analysis import config_labels, load_runs, summarise
from icp_pipeline.analysis import figures as F

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ES = "pse"  # execution scheme shown (the paper's Figure 3 is PSE)
N_BOOT, BOOT_SEED = 10_000, 0  # bootstrap of the means

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases[(runs.cases["es"] == ES) | runs.cases["es"].isna()]  # ORCA has no scheme
stats = summarise(cases)
intervals = F.density_intervals(cases, np.random.default_rng(BOOT_SEED), N_BOOT)
stats["line"] = config_labels(stats, exclude=("humans",))
sizes = stats.groupby("line")["humans"].nunique()
trend = sizes.index[sizes > 1]
left_out = [line for line in dict.fromkeys(stats["line"]) if line not in set(trend)]
if len(trend):
    stats = stats[stats["line"].isin(trend)]
if left_out and len(trend):
    print("left out (one crowd size only):", ", ".join(left_out))
keys = ["method", "es", "ni", "cs", "humans", "job_hash"]
bounds = [f"{m}_{s}" for m in F.DENSITY_METRICS for s in ("lo", "hi")]
stats = stats.merge(intervals[[*keys, *bounds]], on=keys, how="left")
# Saturated radii per planning step (issue 26; ``undersized`` of steps.parquet: the τ whose
# radius was the largest score or the bound) and the share of steps with at least one.
steps = runs.steps()
steps = steps[steps["job_hash"].isin(stats["job_hash"])]
saturation = steps.groupby("job_hash")["undersized"].agg(
    saturated_per_step="mean", steps_saturated=lambda u: float((u > 0).mean())
)
stats = stats.merge(saturation, left_on="job_hash", right_index=True, how="left")
columns = ["line", "humans", "n_cases", "sr", "sr_lo", "sr_hi"]
for metric in ("cr", "nt", "itr"):
    columns += [
        f"{metric}_mean",
        f"{metric}_lo",
        f"{metric}_hi",
        f"{metric}_std",
        f"{metric}_count",
    ]
columns += ["fallback_uses", "fallback_collisions", "saturated_per_step", "steps_saturated"]
stats[columns].to_csv(Path(OUT) / "density.csv", index=False)
stats[columns].round(3)

# %%
fig, notes = F.density_figure(intervals, cases, es=ES)
for note in notes:
    print(note)
print("wrote", F.save(fig, Path(OUT) / "density.png"))
