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
# at once). Shown: the mean over successful cases per configuration, error bars one standard
# deviation. Each quantile targets 1 − α per τ (solid line); the joint CR's union-bound floor is
# 1 − 5α (dashed).
#
# **Radii over time.** The conformal radii r^1..r^5 used at each planning step of chosen cases
# (default: case 0 of every ICP configuration), against the frame index. An infinite radius
# (ACP) is not drawn.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from icp_pipeline.analysis import CONFIG_COLUMNS, config_labels, load_runs, paper_order

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
METHODS = ["icp"]  # methods whose radii are drawn
CASES = [0]  # case indices whose radii are drawn
MAX_PANELS = 16  # at most this many radius panels

# %%
runs = load_runs(RUNS)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases
TAUS = sorted(int(c.removeprefix("cr_tau")) for c in cases.columns if c.startswith("cr_tau"))
tau_cols = [f"cr_tau{k}" for k in TAUS]
covered = cases[cases["success"]].dropna(subset=["cr"])  # the cases CR is averaged over
by_config = covered.groupby(list(CONFIG_COLUMNS), dropna=False)[tau_cols]
per_tau = paper_order(by_config.mean().join(by_config.std(ddof=0), rsuffix="_std").reset_index())
per_tau.insert(0, "label", config_labels(per_tau) + " " + per_tau["es"].str.upper())
per_tau[["label", *tau_cols]].round(3)

# %%
fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
for _, row in per_tau.iterrows():
    mean, std = row[tau_cols].astype(float), row[[f"{c}_std" for c in tau_cols]].astype(float)
    ax.errorbar(TAUS, mean, yerr=std, marker="o", capsize=3, label=row["label"])
for alpha in sorted(cases["alpha"].unique()):
    ax.axhline(1 - alpha, c="grey", lw=1, label=f"1 − α = {1 - alpha:.2f}")
    ax.axhline(1 - 5 * alpha, c="grey", lw=1, ls="--", label=f"1 − 5α = {1 - 5 * alpha:.2f}")
ax.set_xticks(TAUS)
ax.set_xlabel("prediction step τ")
ax.set_ylabel("coverage at τ")
ax.set_title("Coverage per prediction step (successful cases)")
ax.legend(fontsize=7)
out = Path(OUT) / "coverage_tau.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)

# %%
steps = runs.steps()
chosen = steps[steps["method"].isin(METHODS) & steps["case"].isin(CASES)]
panels = list(chosen.groupby(["job", "case"], sort=True))
if len(panels) > MAX_PANELS:
    print(f"{len(panels)} (job, case) panels: drawing the first {MAX_PANELS}")
    panels = panels[:MAX_PANELS]
ncols = min(4, max(len(panels), 1))
nrows = max(1, -(-len(panels) // ncols))
fig, axes = plt.subplots(
    nrows,
    ncols,
    figsize=(4 * ncols, 3 * nrows),
    squeeze=False,
    sharey=True,
    constrained_layout=True,
)
for ax, ((_job, case), group) in zip(axes.flat, panels, strict=False):
    first = group.iloc[0]
    for k in TAUS:
        radius = group[f"radius_tau{k}"].replace([np.inf, -np.inf], np.nan)
        ax.plot(group["t"], radius, marker=".", label=f"τ={k}")
    name = f"{first['method']} {first['es']} NI={first['ni']} CS={first['cs']} h={first['humans']}"
    ax.set_title(f"{name}, case {case}", fontsize=8)
    ax.set_xlabel("frame t")
    ax.set_ylabel("radius (m)")
for ax in axes.flat[len(panels) :]:
    ax.set_axis_off()
if panels:
    axes[0, 0].legend(fontsize=7)
else:
    axes[0, 0].set_title(f"no planning step of methods {METHODS} in cases {CASES}")
    print(f"no planning step of methods {METHODS} in cases {CASES}")
out = Path(OUT) / "coverage_radii.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
