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
# prediction on the real history, calibration simulation, prediction on the calibration windows,
# conformal quantiles, MPC solves, and the ORCA robot's own step. The first planning step of every
# job folder is left out: it pays one-off start-up costs (numba kernels loaded or compiled, the
# predictor's first call) of up to a second. Shown are **means over planning steps** in ms, so
# the stage bars add up to the mean total; error bars are the 95 % confidence interval of the
# mean total (± 1.96 standard errors), n = number of planning steps:
#
# - ICP's stages against the number of humans (reference NI/CS configuration);
# - ICP's stages against the calibration size CS (at the most common crowd size) — drawn only
#   when more than one CS value ran;
# - the mean total per method (its reference configuration) against the number of humans, with
#   the paper's real-time budget (the replanning period: 1.25 s in PSE, 0.25 s in SSE).
#
# `runtime.csv` holds mean, standard deviation and median per stage and configuration.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from icp_pipeline.analysis import CONFIG_COLUMNS, STAGES, config_labels, load_runs, paper_order
from icp_pipeline.analysis.figures import add_caption

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ICP_NI, ICP_CS = 3, 8  # reference ICP configuration (the first in paper order if absent)
REFERENCE_CS = 8  # OffCP configuration shown in the totals

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
steps = runs.steps()
first = steps.sort_values(["case", "t"]).groupby("job").head(1).index  # start-up step per job
steps = steps.drop(index=first)
stage_cols = [f"time_{s}" for s in STAGES]
columns = [*stage_cols, "time_total"]
keys = list(CONFIG_COLUMNS)
grouped = steps.groupby(keys, dropna=False)
stats = grouped[columns].mean() * 1e3  # ms
stats = stats.join(grouped[columns].std(ddof=1).mul(1e3).add_suffix("_std"))
stats = stats.join(grouped[columns].median().mul(1e3).add_suffix("_median"))
stats["steps"] = grouped.size()
stats["time_total_ci95"] = 1.96 * stats["time_total_std"] / np.sqrt(stats["steps"])
stats = paper_order(stats.reset_index())
stats.insert(0, "label", config_labels(stats, exclude=("humans",)))
stats.to_csv(Path(OUT) / "runtime.csv", index=False)
stats[["label", "es", "humans", "steps", *columns]].round(2)

# %%
BUDGET = {"pse": 1.25, "sse": 0.25}  # s, replanning period
colors = dict(zip(STAGES, plt.get_cmap("tab10").colors, strict=False))
used_stages = [s for s in STAGES if stats[f"time_{s}"].fillna(0).gt(0).any()]


def stacked(ax, frame, x, title):
    """Stacked bars of the stage means of ``frame`` (one row per x value), the 95 % interval
    of the mean total as an error bar on top, n steps under each bar."""
    frame = frame.sort_values(x)
    pos = np.arange(len(frame))
    bottom = np.zeros(len(frame))
    for stage in used_stages:
        values = frame[f"time_{stage}"].fillna(0.0).to_numpy()
        ax.bar(pos, values, bottom=bottom, color=colors[stage], label=stage, width=0.7)
        bottom += values
    ci = frame["time_total_ci95"].to_numpy()
    ax.errorbar(pos, bottom, yerr=ci, fmt="none", ecolor="black", capsize=4, lw=1)
    ax.set_ylim(0, 1.12 * float(np.nanmax(bottom + np.nan_to_num(ci))))
    if len(pos) == 1:
        ax.set_xlim(-1, 1)
    ax.set_xticks(pos, [f"{v}\nn={n}" for v, n in zip(frame[x], frame["steps"], strict=True)])
    ax.set_xlabel({"humans": "number of humans", "cs": "calibration size CS"}[x])
    ax.set_ylabel("mean time per planning step (ms)")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)


def reference(frame):
    """Per method its reference configuration: ICP (ICP_NI, ICP_CS) (else its first in paper
    order), OffCP CS=REFERENCE_CS (else its first); the others have one."""
    keep = []
    for method, group in frame.groupby("method", sort=False):
        if method == "icp":
            wanted = group[(group["ni"] == ICP_NI) & (group["cs"] == ICP_CS)]
            first_cfg = group.iloc[0][["ni", "cs"]]
            wanted = (
                wanted
                if not wanted.empty
                else group[(group["ni"] == first_cfg["ni"]) & (group["cs"] == first_cfg["cs"])]
            )
        elif method == "offcp":
            wanted = group[group["cs"] == REFERENCE_CS]
            wanted = wanted if not wanted.empty else group[group["cs"] == group.iloc[0]["cs"]]
        else:
            wanted = group
        keep.append(wanted)
    return pd.concat(keep) if keep else frame.iloc[0:0]


# %%
panels, notes = [], []
schemes = [es for es in ("pse", "sse") if (stats["es"] == es).any()]
for es in schemes:
    icp = stats[(stats["method"] == "icp") & (stats["es"] == es)]
    if icp.empty:
        notes.append(f"{es.upper()}: no ICP job, no stage panels.")
    else:
        ref = icp[(icp["ni"] == ICP_NI) & (icp["cs"] == ICP_CS)]
        ref = ref if not ref.empty else icp.head(1)
        ni, cs = ref.iloc[0][["ni", "cs"]]
        by_humans = icp[(icp["ni"] == ni) & (icp["cs"] == cs)]
        panels.append(("stack", es, by_humans, "humans", f"ICP (NI={ni}, CS={cs}), {es.upper()}"))
        crowd = int(icp["humans"].mode().iloc[0])
        by_cs = icp[(icp["ni"] == ni) & (icp["humans"] == crowd)]
        if by_cs["cs"].nunique() > 1:
            panels.append(
                ("stack", es, by_cs, "cs", f"ICP (NI={ni}), {es.upper()}, {crowd} humans")
            )
        else:
            notes.append(f"{es.upper()}: one CS value ran ({cs}), no CS panel.")
    shown = stats[(stats["es"] == es) | stats["es"].isna()]  # ORCA has no scheme
    panels.append(("total", es, reference(shown), "humans", f"mean total per method, {es.upper()}"))
for note in notes:
    print(note)

# %%
# One row per execution scheme; columns: stages by humans, stages by CS, totals (a column no
# row uses is dropped). A panel that has nothing to show is removed, and the caption says why.
KINDS = [("stack", "humans"), ("stack", "cs"), ("total", "humans")]
used = [kind for kind in KINDS if any((k, x) == kind for k, _, _, x, _ in panels)]
COLUMN = {kind: c for c, kind in enumerate(used)}
rows_of = {es: k for k, es in enumerate(schemes)}
fig, axes = plt.subplots(
    max(len(schemes), 1),
    max(len(used), 1),
    figsize=(6 * max(len(used), 1), 4.4 * max(len(schemes), 1) + 1.4),
    squeeze=False,
    layout="constrained",
)
placed = {(rows_of[es], COLUMN[kind, x]) for kind, es, _, x, _ in panels}
for (r, c), ax in np.ndenumerate(axes):
    if (r, c) not in placed:
        ax.remove()  # no empty frames
for kind, es, frame, x, title in panels:
    ax = axes[rows_of[es], COLUMN[kind, x]]
    if kind == "stack":
        stacked(ax, frame, x, title)
        continue
    frame = frame.assign(line=config_labels(frame, exclude=("humans",)))
    labels = list(dict.fromkeys(frame["line"]))
    xs = sorted(frame["humans"].unique())
    width = 0.06 * (max(xs) - min(xs)) if len(xs) > 1 else 0.3
    for k, line in enumerate(labels):
        group = frame[frame["line"] == line].sort_values("humans")
        dodge = (k - (len(labels) - 1) / 2) * width / max(len(labels) - 1, 1)
        ax.errorbar(
            group["humans"] + dodge,
            group["time_total"],
            yerr=group["time_total_ci95"],
            marker="o",
            capsize=3,
            label=f"{line} (n={int(group['steps'].sum())})",
            color=f"C{k}",
        )
    ax.axhline(BUDGET[es] * 1e3, c="red", ls="--", lw=1, label=f"budget {BUDGET[es]} s")
    ax.set_yscale("log")
    ax.set_xticks(xs)
    if len(xs) == 1:
        ax.set_xlim(xs[0] - 1, xs[0] + 1)
    ax.set_xlabel("number of humans")
    ax.set_ylabel("mean total time per planning step (ms)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
if not panels:
    fig.text(0.5, 0.5, "no planning step in these runs", ha="center", va="center")
stage_handles = [plt.Rectangle((0, 0), 1, 1, color=colors[s]) for s in used_stages]
if any(kind == "stack" for kind, *_ in panels):
    fig.legend(
        stage_handles,
        used_stages,
        loc="outside upper center",
        ncols=len(used_stages),
        title="stage",
        fontsize=8.5,
    )
caption = " ".join(
    [
        "Planning time per step. Bars: mean time per planning step by stage (they add up to",
        "the mean total); error bars: 95 % confidence interval of the mean total (± 1.96",
        "standard errors); n = planning steps (the first step of each job, start-up, left out).",
        "Right: mean total per method (its reference configuration), log scale, the same error",
        "bars; dashed red: the replanning period.",
    ]
)
caption += "".join(f" {note}" for note in notes)
add_caption(fig, caption)
out = Path(OUT) / "runtime.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
