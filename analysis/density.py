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
# # Figure 3: coverage and navigation time against crowd density (PSE)
#
# For every method configuration run with the PSE execution scheme (and the ORCA robot, which has
# none): the coverage rate CR and the navigation time NT against the number of humans. Points are
# means over successful cases, error bars one standard deviation (ddof 0), as in Table 1. The
# dashed line is the union-bound floor 1 − 5α of CR. ORCA has no CR.
#
# The paper's claims to check: OffCP has the lowest CR; ACP-W falls below 0.75 in several
# 5-human cases; ICP's CR is high and stable for every crowd size.

# %%
from pathlib import Path

import matplotlib.pyplot as plt

from icp_pipeline.analysis import config_labels, load_runs, summarise

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
ES = "pse"  # execution scheme shown (the paper's Figure 3 is PSE)

# %%
runs = load_runs(RUNS)
Path(OUT).mkdir(parents=True, exist_ok=True)
stats = summarise(runs.cases)
stats = stats[stats["es"].isin([ES, "-"])].copy()
stats["line"] = config_labels(stats, exclude=("humans",))
stats[["line", "humans", "n_cases", "sr", "cr_mean", "cr_std", "nt_mean", "nt_std"]].round(3)

# %%
colors = {line: f"C{k}" for k, line in enumerate(stats["line"].unique())}  # same in both panels
fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
for ax, metric, name in zip(axes, ("cr", "nt"), ("CR", "NT (s)"), strict=True):
    for line, group in stats.groupby("line", sort=False):
        group = group.sort_values("humans").dropna(subset=[f"{metric}_mean"])
        if group.empty:
            continue
        ax.errorbar(
            group["humans"],
            group[f"{metric}_mean"],
            yerr=group[f"{metric}_std"],
            marker="o",
            capsize=3,
            color=colors[line],
            label=line,
        )
    ax.set_xlabel("number of humans")
    ax.set_ylabel(name)
    ax.set_xticks(sorted(stats["humans"].unique()))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
for alpha in sorted(stats["alpha"].unique()):
    axes[0].axhline(1 - 5 * alpha, ls="--", c="grey", lw=1, label=f"1 − 5α = {1 - 5 * alpha:.2f}")
    axes[0].legend(fontsize=8)
fig.suptitle(f"CR and NT against the number of humans ({ES.upper()})")
out = Path(OUT) / "density.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
