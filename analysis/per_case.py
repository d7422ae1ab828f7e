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
# # Figure 4: ICP against ACP-W, case by case
#
# Each point is one test case (same crowd: same case index, number of humans, base seed and
# execution scheme) run by ACP-W (x) and by one ICP configuration (y), for CR, NT and ITR; one row
# per execution scheme that has both methods (a scheme without one of them is left out and the
# caption says so). Points above the diagonal have a higher value with ICP (better for CR, worse
# for NT and ITR). NT and ITR exist only for cases where the robot reached its goal in both runs;
# CR only for cases with counted (instant, human) pairs. Each panel title gives its number of
# pairs n. A point far outside the others (e.g. one case at CR 0) would squash the panel: the axes
# span the bulk of the points and such a point is drawn as a triangle on the edge, labelled with
# its value.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from icp_pipeline.analysis import load_runs, pair_cases, summarise
from icp_pipeline.analysis.figures import add_caption

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)
ICP_NI, ICP_CS = 3, 8  # ICP configuration shown (the first in paper order if absent)
GAP = 1.0  # a value this many spans of the others away from them is clipped (drawn on the edge)

# %%
runs = load_runs(RUNS, verify=VERIFY)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases
METRICS = {"cr": "CR", "nt": "NT (s)", "itr": "ITR"}


def icp_selection(es):
    """Mask of the ICP cases shown for this execution scheme, and their label."""
    icp = cases[(cases["method"] == "icp") & (cases["es"] == es)]
    if icp.empty:
        return None, None
    configs = summarise(icp)  # one row per configuration, in paper order
    wanted = configs[(configs["ni"] == ICP_NI) & (configs["cs"] == ICP_CS)]
    ni, cs = (wanted if not wanted.empty else configs).iloc[0][["ni", "cs"]]
    mask = (cases["method"] == "icp") & (cases["es"] == es)
    return mask & (cases["ni"] == ni) & (cases["cs"] == cs), f"ICP (NI={ni}, CS={cs})"


def bulk_range(values):
    """(lo, hi) spanning the bulk of ``values``: an extreme value is left out while its gap to
    the next one exceeds GAP times the span of the values kept (a lone case at CR 0 among values
    around 0.85 is left out, a slightly low one is not)."""
    v = np.sort(values)
    lo, hi = 0, len(v) - 1
    while hi - lo >= 7:  # with fewer values no value is called an outlier
        if v[lo + 1] - v[lo] > GAP * (v[hi] - v[lo + 1]):
            lo += 1
        elif v[hi] - v[hi - 1] > GAP * (v[hi - 1] - v[lo]):
            hi -= 1
        else:
            break
    low, high = v[lo], v[hi]
    pad = 0.06 * (high - low) if high > low else 0.05 * max(abs(high), 1.0)
    return low - pad, high + pad


def scatter_clipped(ax, x, y, color, label):
    """Scatter (x, y); points outside the axes limits sit on the edge as triangles with their
    value. Returns the number clipped."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    cx, cy = np.clip(x, x0, x1), np.clip(y, y0, y1)
    clipped = (cx != x) | (cy != y)
    ax.scatter(cx[~clipped], cy[~clipped], s=22, color=color, label=label, zorder=3)
    for xi, yi, px, py in zip(x[clipped], y[clipped], cx[clipped], cy[clipped], strict=True):
        marker = "<" if xi < x0 else ">" if xi > x1 else "v" if yi < y0 else "^"
        ax.scatter(
            [px], [py], s=60, marker=marker, color=color, edgecolor="black", zorder=4, clip_on=False
        )
        ax.annotate(
            f"({xi:.2g}, {yi:.2g})",
            (px, py),
            xytext=(6, 6),
            textcoords="offset points",
            fontsize=7,
            zorder=5,
        )
    return int(clipped.sum())


# %%
rows, notes = [], []
for es in ("pse", "sse"):
    icp, icp_label = icp_selection(es)
    acp = (cases["method"] == "acp_w") & (cases["es"] == es)
    if icp is None or not acp.any():
        if icp is not None or acp.any():  # one of them ran: say which is missing
            notes.append(f"{es.upper()}: no {'ICP' if icp is None else 'ACP-W'} job, row left out.")
        continue
    pairs = pair_cases(cases, icp, acp)
    unpaired = int(icp.sum()) + int(acp.sum()) - 2 * len(pairs)
    if pairs.empty:
        notes.append(f"{es.upper()}: no case ran with both methods (same crowd), row left out.")
        continue
    if unpaired:
        notes.append(f"{es.upper()}: {unpaired} case(s) ran with one method only (not drawn).")
    rows.append((es, icp_label, pairs))
for note in notes:
    print(note)

# %%
humans_values = sorted({h for _, _, p in rows for h in p["humans"].unique()})
colors = {h: f"C{k}" for k, h in enumerate(humans_values)}
if rows:
    fig, axes = plt.subplots(
        len(rows), 3, figsize=(13, 4.1 * len(rows) + 1.0), squeeze=False, layout="constrained"
    )
else:
    fig, ax = plt.subplots(figsize=(8, 2.5), layout="constrained")
    ax.set_axis_off()
    ax.text(
        0.5,
        0.6,
        "Nothing to compare: no execution scheme has both an ICP and an ACP-W job.",
        ha="center",
        va="center",
        fontsize=11,
    )
clipped_total = 0
for row, (es, icp_label, pairs) in zip(axes if rows else [], rows, strict=True):
    for ax, (metric, name) in zip(row, METRICS.items(), strict=True):
        x, y = pairs[f"{metric}_right"], pairs[f"{metric}_left"]
        ok = (x.notna() & y.notna()).to_numpy()
        if not ok.any():  # nothing defined: say so instead of an empty frame
            ax.set_axis_off()
            ax.text(
                0.5,
                0.5,
                f"{es.upper()} {name}: no pair where both are defined",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
            continue
        values = np.concatenate([x[ok].to_numpy(float), y[ok].to_numpy(float)])
        lo, hi = bulk_range(values)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.plot([lo, hi], [lo, hi], c="grey", lw=1, ls="--", zorder=1)
        for humans, group in pairs[ok].groupby("humans"):
            clipped_total += scatter_clipped(
                ax,
                group[f"{metric}_right"].to_numpy(float),
                group[f"{metric}_left"].to_numpy(float),
                colors[humans],
                f"{humans} humans",
            )
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
        ax.set_xlabel(f"ACP-W {name}")
        ax.set_ylabel(f"{icp_label} {name}")
        ax.set_title(f"{es.upper()}: {name}, n = {int(ok.sum())} pairs", fontsize=10)
if rows:
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=colors[h], label=f"{h} humans")
        for h in humans_values
    ]
    fig.legend(handles=handles, loc="outside right upper", title="crowd", fontsize=9)
caption = (
    "Each point: one test case run by ACP-W (x) and ICP (y) on the same crowd; dashed: equal "
    "values. NT and ITR only where both runs reached the goal; n per panel title."
)
if clipped_total:
    caption += (
        f" {clipped_total} point(s) far outside the others are drawn as triangles on the"
        " axis edge, labelled (x, y)."
    )
caption += "".join(f" {note}" for note in notes)
fig.suptitle("Per-case comparison: ICP against ACP-W", fontsize=13)
add_caption(fig, caption)
out = Path(OUT) / "per_case.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
