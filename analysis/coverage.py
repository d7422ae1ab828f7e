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
# # Coverage per prediction step and radii over time
#
# **Coverage per τ.** `cr_tau<k>` is the fraction of counted (instant, human) pairs whose
# τ-step-ahead prediction error is below the radius r^τ (SPEC §8; the joint CR requires all five
# at once). Shown: one panel per method, the mean over successful cases per configuration with
# its percentile bootstrap 95 % interval (cases resampled, `N_BOOT` resamples seeded with
# `BOOT_SEED`) as a band; configurations with another NI or CS than the reference are thin lines
# without a band; PSE solid, SSE dashed; several crowd sizes from light (fewest humans) to dark.
# Each quantile targets 1 − α per τ (dotted line in every panel).
#
# **Radii over time.** The conformal radii r^τ the methods planned with (τ in `TAUS`, one row
# each), against the time in the episode (s): at each planning instant, the median over the
# cases that planned then, and the band between their first and third quartiles (a spread over
# cases, not an interval of the median). One line per method in its reference configuration
# (ICP NI = `ICP_NI`, CS = `ICP_CS`), one column per execution scheme or crowd size. Instants
# where fewer than `MIN_SHARE` of the cases still plan are left out (episodes end at different
# times); an infinite radius is not drawn. ICP plans without radii in its last second or so: the
# calibration copies reach the goal before a calibration window fills, so no window exists.

# %%
from pathlib import Path

import numpy as np

from icp_pipeline.analysis import config_labels, load_runs
from icp_pipeline.analysis import figures as F

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ICP_NI, ICP_CS = 3, 8  # reference configuration (bands; radii)
TAUS = [1, 5]  # prediction steps whose radii are drawn
MIN_SHARE = 0.5  # an instant is drawn while at least this share of the cases plans at it
N_BOOT, BOOT_SEED = 10_000, 0  # bootstrap of the mean coverage

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases
dt = F.time_step(runs.jobs, cases)
per_tau = F.coverage_tau_intervals(cases, np.random.default_rng(BOOT_SEED), N_BOOT)
if len(per_tau):
    per_tau.insert(0, "label", config_labels(per_tau, exclude=("es",)))
    shown = ["label", "es", "n", *(c for c in per_tau.columns if c.startswith("cr_tau"))]
    display(per_tau[shown].round(3))  # noqa: F821 (IPython)

# %%
fig, notes = F.coverage_tau_figure(per_tau, cases, dt=dt, ni=ICP_NI, cs=ICP_CS)
for note in notes:
    print(note)
print("wrote", F.save(fig, Path(OUT) / "coverage_tau.png"))

# %%
steps = runs.steps()
fig, notes = F.coverage_radii_figure(
    steps, dt=dt, taus=TAUS, ni=ICP_NI, cs=ICP_CS, min_share=MIN_SHARE
)
for note in notes:
    print(note)
print("wrote", F.save(fig, Path(OUT) / "coverage_radii.png"))
