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
# at once). Shown: the mean over successful cases per configuration (n in the legend), error bars
# one standard deviation over those cases; one panel per execution scheme. Each quantile targets
# 1 − α per τ (solid grey line); the joint CR's union-bound floor is 1 − 5α (dashed).
#
# **Radii over time.** The conformal radii r^1..r^5 the method planned with, against the frame
# index: at each frame, the median over the cases that planned at that frame, and the band between
# their first and third quartiles (IQR). Frames where fewer than half of the cases are still
# running are left out (episodes end at different frames). One panel per configuration of the
# chosen methods — by default ICP's reference NI = 3, CS = 8 — ordered by execution scheme, then
# number of humans (5, 10, 15, 20), then NI and CS as numbers. An infinite radius (ACP before it
# has scores) is not drawn.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from icp_pipeline.analysis import CONFIG_COLUMNS, config_labels, load_runs, paper_order
from icp_pipeline.analysis.figures import add_caption

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
METHODS = ["icp"]  # methods whose radii are drawn
REFERENCE = {"ni": 3, "cs": 8}  # only these settings (None: every configuration of METHODS)
MAX_PANELS = 16  # at most this many radius panels
MIN_SHARE = 0.5  # a frame is drawn while at least this share of the cases plans at it

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases
TAUS = sorted(int(c.removeprefix("cr_tau")) for c in cases.columns if c.startswith("cr_tau"))
tau_cols = [f"cr_tau{k}" for k in TAUS]
covered = cases[cases["success"]].dropna(subset=["cr"])  # the cases CR is averaged over
by_config = covered.groupby(list(CONFIG_COLUMNS), dropna=False)[tau_cols]
per_tau = by_config.mean().join(by_config.std(ddof=0), rsuffix="_std")
per_tau["n"] = by_config.size()
per_tau = paper_order(per_tau.reset_index())
per_tau.insert(0, "label", config_labels(per_tau, exclude=("es",)))
per_tau[["label", "es", "n", *tau_cols]].round(3)


# %%


schemes = [es for es in ("pse", "sse") if (per_tau["es"] == es).any()]
alphas = sorted(cases["alpha"].dropna().unique())
if schemes:
    fig, axes = plt.subplots(
        1,
        len(schemes),
        figsize=(6.2 * len(schemes) + 3.4, 4.8),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for ax, es in zip(axes[0], schemes, strict=True):
        shown = per_tau[per_tau["es"] == es]
        width = 0.35 / max(len(shown) - 1, 1)
        for k, (_, row) in enumerate(shown.iterrows()):
            mean = row[tau_cols].astype(float).to_numpy()
            std = row[[f"{c}_std" for c in tau_cols]].astype(float).to_numpy()
            dodge = (k - (len(shown) - 1) / 2) * width
            ax.errorbar(
                np.array(TAUS) + dodge,
                mean,
                yerr=std,
                marker="o",
                ms=4,
                capsize=2,
                lw=1.2,
                color=f"C{k % 10}",
                ls="-" if k < 10 else "--",
                label=f"{row['label']} (n={int(row['n'])})",
            )
        for alpha in alphas:
            ax.axhline(1 - alpha, c="grey", lw=1, label=f"1 − α = {1 - alpha:.2f}")
            floor = 1 - 5 * alpha
            ax.axhline(floor, c="grey", lw=1, ls="--", label=f"1 − 5α = {floor:.2f}")
        ax.set_xticks(TAUS)
        ax.set_xlabel("prediction step τ")
        ax.set_title(f"{es.upper()}", fontsize=11)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    axes[0, 0].set_ylabel("coverage at τ (mean over successful cases)")
    caption = (
        "Coverage per prediction step τ: mean over the successful cases of each configuration "
        "(n in the legend); error bars ± 1 standard deviation over those cases; points of one "
        "τ are spread sideways to stay apart. Solid grey: 1 − α per τ; dashed: 1 − 5α."
    )
else:
    fig, ax = plt.subplots(figsize=(8, 2.5), layout="constrained")
    ax.set_axis_off()
    ax.text(0.5, 0.5, "no successful case with a coverage rate", ha="center", va="center")
    caption = "Coverage per prediction step: nothing to show."
add_caption(fig, caption)
out = Path(OUT) / "coverage_tau.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)

# %%
steps = runs.steps()
chosen = steps[steps["method"].isin(METHODS)]
notes = []
if REFERENCE:
    wanted = chosen
    for key, value in REFERENCE.items():
        wanted = wanted[wanted[key] == value]
    if wanted.empty and not chosen.empty:  # not run: every configuration instead
        setting = ", ".join(f"{k.upper()}={v}" for k, v in REFERENCE.items())
        notes.append(f"No {setting} run: every configuration of {', '.join(METHODS)} drawn.")
    else:
        chosen = wanted
radius_cols = [f"radius_tau{k}" for k in TAUS]


def numeric(value):
    return -1.0 if value is None or value is pd.NA or value != value else float(value)


groups = [g for _, g in chosen.groupby(list(CONFIG_COLUMNS), dropna=False, sort=False)]


def panel_order(group):
    """Execution scheme, then humans, NI, CS as numbers (h5, h10, h15, h20; not text order)."""
    first = group.iloc[0]
    scheme = {"pse": 0, "sse": 1}.get(first["es"], 2)
    return scheme, numeric(first["humans"]), numeric(first["ni"]), numeric(first["cs"])


groups.sort(key=panel_order)
if len(groups) > MAX_PANELS:
    notes.append(f"{len(groups)} configurations: the first {MAX_PANELS} drawn.")
    groups = groups[:MAX_PANELS]
firsts = pd.DataFrame([g.iloc[0] for g in groups]) if groups else chosen.head(0)
labels = config_labels(firsts, exclude=("es", "humans")) if groups else []
panels = []
for group, label in zip(groups, labels, strict=True):
    config = group.iloc[0]
    n_cases = len(group[["job", "case"]].drop_duplicates())
    radii = group[["t", *radius_cols]].replace([np.inf, -np.inf], np.nan)
    per_frame = radii.groupby("t")
    counts = per_frame.size()
    kept = counts.index[counts >= max(1, MIN_SHARE * n_cases)]
    q = per_frame[radius_cols].quantile([0.25, 0.5, 0.75]).unstack()
    q = q.loc[q.index.isin(kept)]
    es = str(config["es"]).upper() if pd.notna(config["es"]) else "no scheme"
    title = f"{label}, {es}, {config['humans']} humans (n = {n_cases} cases)"
    panels.append((title, q))
print(f"{len(panels)} radius panel(s)")
for note in notes:
    print(note)

# %%
colors = {k: f"C{i}" for i, k in enumerate(TAUS)}
if panels:
    ncols = min(4, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(4.3 * ncols + 1.2, 3.3 * nrows + 1.0),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for ax in axes.flat[len(panels) :]:
        ax.remove()  # no empty frames
    for ax, (title, q) in zip(axes.flat, panels, strict=False):
        frames = q.index.to_numpy()
        for k in TAUS:
            col = f"radius_tau{k}"
            ax.fill_between(
                frames, q[(col, 0.25)], q[(col, 0.75)], color=colors[k], alpha=0.2, lw=0, step=None
            )
            ax.plot(frames, q[(col, 0.5)], color=colors[k], lw=1.4, marker=".", ms=3)
        ax.set_title(title, fontsize=8.5)
        ax.set_xlabel("frame t")
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("conformal radius (m)")
    handles = [plt.Line2D([], [], color=colors[k], lw=1.6, label=f"τ = {k}") for k in TAUS]
    handles.append(plt.Rectangle((0, 0), 1, 1, color="grey", alpha=0.25, label="IQR over cases"))
    fig.legend(handles=handles, loc="outside right upper", fontsize=8.5, title="radius")
    caption = (
        "Conformal radii over time: line = median over the cases planning at that frame, band = "
        "their interquartile range; n = cases per configuration; frames with fewer than "
        f"{MIN_SHARE:.0%} of the cases left out."
    )
else:
    fig, ax = plt.subplots(figsize=(8, 2.5), layout="constrained")
    ax.set_axis_off()
    ax.text(
        0.5,
        0.5,
        f"no planning step of methods {METHODS} with {REFERENCE or 'any setting'}",
        ha="center",
        va="center",
    )
    caption = "Conformal radii over time: nothing to show."
caption += "".join(f" {note}" for note in notes)
add_caption(fig, caption)
out = Path(OUT) / "coverage_radii.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
