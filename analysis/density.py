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
# For every method configuration run with the PSE execution scheme at more than one crowd size
# (and the ORCA robot, which has no execution scheme): the coverage rate CR and the navigation
# time NT against the number of humans. Points are means over successful cases (n per point in
# `density.csv`; the caption gives the range), error bars one standard deviation (ddof 0), as in
# Table 1; lines of one crowd size are spread sideways so their error bars stay apart.
# Configurations run at a single crowd size (Table 1's NI/CS variants) are left out: they have no
# trend to show. The dashed line is the union-bound floor 1 − 5α of CR. ORCA has no CR.
#
# The paper's claims to check: OffCP has the lowest CR; ACP-W falls below 0.75 in several
# 5-human cases; ICP's CR is high and stable for every crowd size.

# %%
from pathlib import Path

import matplotlib.pyplot as plt

from icp_pipeline.analysis import config_labels, load_runs, summarise
from icp_pipeline.analysis.figures import add_caption

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ES = "pse"  # execution scheme shown (the paper's Figure 3 is PSE)

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
stats = summarise(runs.cases)
stats = stats[(stats["es"] == ES) | stats["es"].isna()].copy()  # ORCA has no scheme
stats["line"] = config_labels(stats, exclude=("humans",))
sizes = stats.groupby("line")["humans"].nunique()
trend = sizes.index[sizes > 1]
left_out = (
    [line for line in dict.fromkeys(stats["line"]) if line not in set(trend)] if len(trend) else []
)
if len(trend):
    stats = stats[stats["line"].isin(trend)]
columns = [
    "line",
    "humans",
    "n_cases",
    "sr",
    "cr_mean",
    "cr_std",
    "cr_count",
    "nt_mean",
    "nt_std",
    "nt_count",
]
stats[columns].to_csv(Path(OUT) / "density.csv", index=False)
stats[columns].round(3)


# %%


lines = list(dict.fromkeys(stats["line"]))
colors = {line: f"C{k % 10}" for k, line in enumerate(lines)}  # same in both panels
xs = sorted(stats["humans"].unique())
spread = 0.25 * (min(b - a for a, b in zip(xs, xs[1:], strict=False)) if len(xs) > 1 else 1.0)
fig, axes = plt.subplots(1, 2, figsize=(13, 4.6), layout="constrained")
counts = []
for ax, metric, name in zip(axes, ("cr", "nt"), ("CR", "NT (s)"), strict=True):
    drawn = 0
    for k, line in enumerate(lines):
        group = stats[stats["line"] == line].sort_values("humans")
        group = group.dropna(subset=[f"{metric}_mean"])
        if group.empty:
            continue
        dodge = (k - (len(lines) - 1) / 2) * spread / max(len(lines) - 1, 1)
        ax.errorbar(
            group["humans"] + dodge,
            group[f"{metric}_mean"],
            yerr=group[f"{metric}_std"],
            marker="o",
            capsize=3,
            color=colors[line],
            label=line,
        )
        counts += list(group[f"{metric}_count"])
        drawn += 1
    ax.set_xlabel("number of humans")
    ax.set_ylabel(f"{name}, mean over successful cases")
    ax.set_xticks(xs)
    ax.grid(alpha=0.3)
    if not drawn:
        ax.text(0.5, 0.5, f"no {name} defined", ha="center", va="center", transform=ax.transAxes)
for alpha in sorted(stats["alpha"].dropna().unique()):
    axes[0].axhline(1 - 5 * alpha, ls="--", c="grey", lw=1, label=f"1 − 5α = {1 - 5 * alpha:.2f}")
handles, labels = axes[1].get_legend_handles_labels()
extra = [
    (h, lab)
    for h, lab in zip(*axes[0].get_legend_handles_labels(), strict=True)
    if lab not in labels
]
fig.legend(
    [*handles, *(h for h, _ in extra)],
    [*labels, *(lab for _, lab in extra)],
    loc="outside right upper",
    fontsize=8.5,
)
low, high = (int(min(counts)), int(max(counts))) if counts else (0, 0)
n_text = f"n = {low}" if low == high else f"n = {low}–{high}"
caption = (
    f"CR and NT against the number of humans ({ES.upper()}). Points: mean over successful cases "
    f"({n_text} per point); error bars ± 1 standard deviation; points of one crowd size "
    "spread sideways."
)
if left_out:
    caption += f" Left out (one crowd size only): {', '.join(left_out)}."
elif len(xs) == 1:
    caption += f" Only {xs[0]} humans ran: no trend to show."
add_caption(fig, caption)
out = Path(OUT) / "density.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
