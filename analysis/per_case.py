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
# per execution scheme. Points above the diagonal have a higher value with ICP (better for CR,
# worse for NT and ITR). NT and ITR exist only for cases where the robot reached its goal; CR only
# for cases with counted (instant, human) pairs. Missing pairs are reported in the panel titles.

# %%
from pathlib import Path

import matplotlib.pyplot as plt

from icp_pipeline.analysis import load_runs, pair_cases, summarise

# %% tags=["parameters"]
RUNS = ["runs"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
ICP_NI, ICP_CS = 3, 8  # ICP configuration shown (the first in paper order if absent)

# %%
runs = load_runs(RUNS)
Path(OUT).mkdir(parents=True, exist_ok=True)
cases = runs.cases
METRICS = {"cr": "CR", "nt": "NT (s)", "itr": "ITR"}


def icp_selection(es):
    """Mask of the ICP cases shown for this execution scheme, and their label."""
    icp = cases[(cases["method"] == "icp") & (cases["es"] == es)]
    if icp.empty:
        return None, "no ICP job"
    configs = summarise(icp)  # one row per configuration, in paper order
    wanted = configs[(configs["ni"] == ICP_NI) & (configs["cs"] == ICP_CS)]
    ni, cs = (wanted if not wanted.empty else configs).iloc[0][["ni", "cs"]]
    mask = (cases["method"] == "icp") & (cases["es"] == es)
    return mask & (cases["ni"] == ni) & (cases["cs"] == cs), f"ICP (NI={ni}, CS={cs})"


# %%
schemes = [es for es in ("pse", "sse") if (cases["es"] == es).any()]
fig, axes = plt.subplots(
    max(len(schemes), 1),
    3,
    figsize=(12, 4 * max(len(schemes), 1)),
    squeeze=False,
    constrained_layout=True,
)
incomplete = not schemes
for row, es in enumerate(schemes):
    icp, icp_label = icp_selection(es)
    acp = (cases["method"] == "acp_w") & (cases["es"] == es)
    pairs = pair_cases(cases, icp, acp) if icp is not None and acp.any() else None
    n_icp = 0 if icp is None else int(icp.sum())
    for ax, (metric, name) in zip(axes[row], METRICS.items(), strict=True):
        if pairs is None:
            missing = icp_label if icp is None else "no ACP-W job"
            ax.set_title(f"{es.upper()} {name}: {missing}, nothing to pair", fontsize=9)
            print(f"{es.upper()}: {missing}: nothing to pair")
            incomplete = True
            continue
        x, y = pairs[f"{metric}_right"], pairs[f"{metric}_left"]
        ok = x.notna() & y.notna()
        for k, (humans, group) in enumerate(pairs[ok].groupby("humans")):
            ax.scatter(
                group[f"{metric}_right"],
                group[f"{metric}_left"],
                s=18,
                color=f"C{k}",
                label=f"{humans} humans",
            )
        if ok.any():
            lo, hi = min(x[ok].min(), y[ok].min()), max(x[ok].max(), y[ok].max())
            ax.plot([lo, hi], [lo, hi], c="grey", lw=1, ls="--")
        ax.set_xlabel(f"ACP-W {name}")
        ax.set_ylabel(f"{icp_label} {name}")
        unpaired = n_icp + int(acp.sum()) - 2 * len(pairs)
        note = f"{int(ok.sum())} pairs"
        if unpaired or not ok.all():
            note += f"; {unpaired} case(s) unpaired, {int((~ok).sum())} pair(s) undefined"
            print(f"{es.upper()} {name}: {note}")
            incomplete = True
        ax.set_title(f"{es.upper()} {name}: {note}", fontsize=9)
        ax.legend(fontsize=7)
if not schemes:
    axes[0, 0].set_title("no PSE or SSE job")
    print("no PSE or SSE job: nothing to pair")
title = "Per-case comparison: ICP against ACP-W"
fig.suptitle(title + (" (incomplete: see the panel titles)" if incomplete else ""))
out = Path(OUT) / "per_case.png"
fig.savefig(out, dpi=120)
plt.close(fig)
print("wrote", out)
