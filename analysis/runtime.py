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
# conformal quantiles, MPC solves, and the ORCA robot's own step. Shown are **medians over planning
# steps** (robust to the first step of a process, which includes numba's compilation), in ms:
#
# - left: ICP's stages against the number of humans (reference NI/CS configuration);
# - middle: ICP's stages against the calibration size CS (at the most common crowd size);
# - right: the median total per method against the number of humans, with the paper's real-time
#   budget (replanning period: 1.25 s in PSE, 0.25 s in SSE).
#
# Stacked medians do not add up to the median total exactly. `runtime.csv` holds the numbers.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from icp_pipeline.analysis import CONFIG_COLUMNS, STAGES, config_labels, load_runs, paper_order

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
ICP_NI, ICP_CS = 3, 8  # reference ICP configuration (the first in paper order if absent)

# %%
runs = load_runs(RUNS)
Path(OUT).mkdir(parents=True, exist_ok=True)
steps = runs.steps()
columns = [f"time_{s}" for s in STAGES] + ["time_total"]
medians = steps.groupby(list(CONFIG_COLUMNS), dropna=False)[columns].median() * 1e3  # ms
medians["steps"] = steps.groupby(list(CONFIG_COLUMNS), dropna=False).size()
medians = paper_order(medians.reset_index())
medians.insert(0, "label", config_labels(medians, exclude=("humans",)))
medians.to_csv(Path(OUT) / "runtime.csv", index=False)
medians[["label", "es", "humans", "steps", *columns]].round(2)

# %%
BUDGET = {"pse": 1.25, "sse": 0.25}  # s, replanning period
colors = dict(zip(STAGES, plt.get_cmap("tab10").colors, strict=False))


def stacked(ax, frame, x, title):
    """Stacked bars of the stage medians of ``frame`` (one row per x value)."""
    if frame.empty:
        ax.set_title(f"{title}: no data", fontsize=9)
        return
    frame = frame.sort_values(x)
    pos = np.arange(len(frame))
    bottom = np.zeros(len(frame))
    for stage in STAGES:
        values = frame[f"time_{stage}"].to_numpy()
        ax.bar(pos, values, bottom=bottom, color=colors[stage], label=stage)
        bottom += values
    ax.set_xticks(pos, frame[x].astype(str))
    ax.set_xlabel(x)
    ax.set_ylabel("median time per step (ms)")
    ax.set_title(title, fontsize=9)


schemes = [es for es in ("pse", "sse") if (medians["es"] == es).any()] or ["pse"]
fig, axes = plt.subplots(
    len(schemes), 3, figsize=(15, 4 * len(schemes)), squeeze=False, constrained_layout=True
)
for row, es in zip(axes, schemes, strict=True):
    icp = medians[(medians["method"] == "icp") & (medians["es"] == es)]
    ref = icp[(icp["ni"] == ICP_NI) & (icp["cs"] == ICP_CS)]
    ref = ref if not ref.empty else icp.head(1)
    if not ref.empty:
        ni, cs = ref.iloc[0][["ni", "cs"]]
        by_humans = icp[(icp["ni"] == ni) & (icp["cs"] == cs)]
        crowd = int(icp["humans"].mode().iloc[0])
        by_cs = icp[(icp["ni"] == ni) & (icp["humans"] == crowd)]
        stacked(row[0], by_humans, "humans", f"ICP (NI={ni}, CS={cs}) {es.upper()}")
        stacked(row[1], by_cs, "cs", f"ICP (NI={ni}) {es.upper()}, {crowd} humans")
        row[0].legend(fontsize=7)
    else:
        stacked(row[0], icp, "humans", f"ICP {es.upper()}")
        stacked(row[1], icp, "cs", f"ICP {es.upper()}")
    shown = medians[medians["es"].isin([es, "-"])]
    for label, group in shown.groupby("label", sort=False):
        group = group.sort_values("humans")
        row[2].plot(group["humans"], group["time_total"], marker="o", label=label)
    row[2].axhline(BUDGET[es] * 1e3, c="red", ls="--", lw=1, label=f"budget {BUDGET[es]} s")
    row[2].set_yscale("log")
    row[2].set_xticks(sorted(shown["humans"].unique()))
    row[2].set_xlabel("humans")
    row[2].set_ylabel("median total per step (ms)")
    row[2].set_title(f"total planning time, {es.upper()}", fontsize=9)
    row[2].legend(fontsize=7)
out = Path(OUT) / "runtime.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
