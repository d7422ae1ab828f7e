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
# # The fallback study (issue 26): the paper's cache against the evasion
#
# Input: the job folders of `python -m icp_pipeline -m experiment=fallback` (ICP, AICP, ACP-W,
# ACP-W with a floor under δ, ACP-A and OffCP; `fallback=cache,evade`; 10, 15 and 20 humans; ORCA
# and social-force test crowds; 100 cases per cell, seed 31, PSE, transformer).
#
# **Statistics.** Case k has the same scenario in every cell of one crowd and crowd size, so each
# comparison is the mean of per-case differences with a percentile bootstrap 95 % interval
# (`N_BOOT` resamples of the cases, each comparison's generator seeded with `BOOT_SEED`): SR over
# all cases (success 0/1), NT and CR* over the cases where both succeeded. A *fallback* is a
# planning step without a feasible plan at which the cache or the evasion moved the robot; a
# *fallback collision* a collision at most 5 frames (T_pred, 1.25 s) after one.
#
# **Goals of the default (fixed before the study was run):** in every cell, no fallback collision;
# the 95 % interval of SR(AICP) − SR(ICP) with a lower bound ≥ −0.03; ACP-W's SR at 20 humans
# ≥ 0.97 (point estimate).

# %%
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from icp_pipeline.analysis import load_runs
from icp_pipeline.analysis.stats import bootstrap_mean

# %% tags=["parameters"]
RUNS = ["runs/fallback"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)

# %%
N_BOOT, BOOT_SEED = 10_000, 0
DEFAULT = "evade"  # the fallback whose goals are checked
METHODS = {
    "icp": "ICP",
    "aicp": "AICP",
    "acp_w": "ACP-W",
    "acp_w_floor": "ACP-W floor",
    "acp_a": "ACP-A",
    "offcp": "OffCP",
}
FALLBACKS = ("cache", "evade")
AICP_MARGIN = -0.03  # lower bound goal of SR(AICP) - SR(ICP)
ACP_W_SR = 0.97  # ACP-W's SR goal at 20 humans

runs = load_runs(RUNS, verify=VERIFY)
cases = runs.cases
steps = runs.steps()
print(runs.summary())
CELLS = sorted(
    {(s, int(h)) for s, h in zip(cases["simulator"], cases["humans"], strict=True)},
    key=lambda cell: (cell[0] != "orca", cell[1]),
)


def select(method: str, fallback: str, simulator: str, humans: int) -> pd.DataFrame:
    """The cases (indexed by case) of one cell; empty when the study did not run it."""
    mask = (
        (cases["method"] == method)
        & (cases["fallback"] == fallback)
        & (cases["simulator"] == simulator)
        & (cases["humans"] == humans)
    ).fillna(False)
    picked = cases[mask.astype(bool)]
    if picked["job_hash"].nunique() > 1:
        raise ValueError(f"{method} {fallback} {simulator} {humans}: several configurations")
    return picked.set_index("case")


def paired(a: pd.DataFrame, b: pd.DataFrame, column: str, both_succeeded: bool):
    """Mean [lo, hi] of the per-case differences a − b and the number of pairs."""
    both = a.join(b, how="inner", lsuffix="_a", rsuffix="_b")
    if both_succeeded:
        both = both[both["success_a"] & both["success_b"]]
    d = (both[f"{column}_a"].astype(float) - both[f"{column}_b"].astype(float)).dropna()
    # a generator per comparison: the same comparison has the same interval in every table
    rng = np.random.default_rng(BOOT_SEED)
    return (*bootstrap_mean(d.to_numpy(), rng, N_BOOT), len(d))


def deltas(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """a − b per case as ``d_<m>``, ``d_<m>_lo``, ``d_<m>_hi``: SR (``sr``) over all cases, CR*
    (``cr``) and NT (``nt``) over the cases both reached (``pairs`` of them)."""
    out = {}
    for name, column, both in (("sr", "success", False), ("cr", "cr_after_start", True),
                               ("nt", "nt", True)):  # fmt: skip
        mean, lo, hi, n = paired(a, b, column, both_succeeded=both)
        out |= {f"d_{name}": mean, f"d_{name}_lo": lo, f"d_{name}_hi": hi}
    return out | {"pairs": n}


def cell(mean: float, lo: float, hi: float, digits: int = 3) -> str:
    if np.isnan(mean):
        return "—"
    return f"{mean:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


# %% [markdown]
# ## Every cell: cache against evasion

# %%
rows = []
for simulator, humans in CELLS:
    for method, label in METHODS.items():
        c, e = (select(method, f, simulator, humans) for f in FALLBACKS)
        if c.empty or e.empty:
            continue
        counts = {
            f"{name}_{fallback}": int(frame[column].sum())
            for fallback, frame in (("cache", c), ("evade", e))
            for name, column in (
                ("collisions", "collision"),
                ("timeouts", "timeout"),
                ("fallbacks", "fallback_uses"),
                ("fallback_collisions", "fallback_collision"),
            )
        }
        rows.append(
            dict(
                simulator=simulator,
                humans=humans,
                method=label,
                cases=len(c),
                sr_cache=c["success"].mean(),
                sr_evade=e["success"].mean(),
                **counts,
                **deltas(e, c),
            )
        )
table = pd.DataFrame(rows)
table.round(3)

# %% [markdown]
# ## The goals, for the default

# %%
goals = []
for simulator, humans in CELLS:
    icp, aicp = (select(m, DEFAULT, simulator, humans) for m in ("icp", "aicp"))
    d = paired(aicp, icp, "success", both_succeeded=False)
    here = table[(table["simulator"] == simulator) & (table["humans"] == humans)]
    if here.empty:
        continue
    worst = here.loc[here[f"fallback_collisions_{DEFAULT}"].idxmax()]
    acp_w = here[here["method"] == "ACP-W"][f"sr_{DEFAULT}"]
    goals.append(
        dict(
            simulator=simulator,
            humans=humans,
            fallback_collisions=int(here[f"fallback_collisions_{DEFAULT}"].sum()),
            worst_method=worst["method"] if worst[f"fallback_collisions_{DEFAULT}"] else "—",
            d_sr_aicp_icp=d[0],
            lo=d[1],
            hi=d[2],
            aicp_goal=bool(d[1] >= AICP_MARGIN),
            acp_w_sr=float(acp_w.iloc[0]) if len(acp_w) else np.nan,
        )
    )
goals = pd.DataFrame(goals)
goals["acp_w_goal"] = np.where(goals["humans"] == 20, goals["acp_w_sr"] >= ACP_W_SR, pd.NA)
goals.round(3)

# %% [markdown]
# ## AICP against ICP at every crowd size, under each fallback
# (beyond.md measured AICP at 10 humans only.)

# %%
aicp_rows = []
for simulator, humans in CELLS:
    for fallback in FALLBACKS:
        icp, aicp = (select(m, fallback, simulator, humans) for m in ("icp", "aicp"))
        if icp.empty or aicp.empty:
            continue
        aicp_rows.append(
            dict(
                simulator=simulator,
                humans=humans,
                fallback=fallback,
                sr_icp=icp["success"].mean(),
                sr_aicp=aicp["success"].mean(),
                **deltas(aicp, icp),
            )
        )
aicp_table = pd.DataFrame(aicp_rows)
aicp_table.round(3)

# %% [markdown]
# ## Saturation of the radii (ACP-W, and ACP-W with a floor under δ)
# Per planning step: the τ whose radius saturated (the largest score of the window, δ ≤ 0 or the
# rank above n; ``undersized`` of steps.parquet), and the share of planning steps with at least
# one; the share of infeasible solves; timeouts (a robot frozen by its radii).

# %%
saturation = []
for simulator, humans in CELLS:
    for method in ("acp_w", "acp_w_floor"):
        for fallback in FALLBACKS:
            c = select(method, fallback, simulator, humans)
            if c.empty:
                continue
            s = steps[steps["job_hash"] == c["job_hash"].iloc[0]]
            ok = c[c["success"]]
            saturation.append(
                dict(
                    simulator=simulator,
                    humans=humans,
                    method=METHODS[method],
                    fallback=fallback,
                    saturated_per_step=s["undersized"].mean(),
                    steps_saturated=(s["undersized"] > 0).mean(),
                    infeasible=c["infeasible_solves"].sum() / c["mpc_solves"].sum(),
                    sr=c["success"].mean(),
                    timeouts=int(c["timeout"].sum()),
                    cr_star=ok["cr_after_start"].mean(),
                    nt=ok["nt"].mean(),
                )
            )
saturation = pd.DataFrame(saturation)
saturation.round(3)

# %%
lines = [
    "# The fallback study: the paper's cache against the evasion (issue 26)",
    "",
    "Generated by `analysis/fallback.py` from `python -m icp_pipeline -m experiment=fallback` "
    "(transformer, PSE, seed 31, 100 paired cases per cell; see the notebook's header for the "
    "statistics). Δ = evade − cache, mean of per-case differences [95 % bootstrap interval]; "
    "SR over all cases, NT and CR* over the cases where both succeeded. *fb*: fallbacks (planning "
    "steps without a feasible plan); *fb coll.*: collisions at most 5 frames after a fallback.",
    "",
    "## Every cell",
    "",
    "| crowd | humans | method | SR cache | SR evade | Δ SR | collisions c / e | timeouts c / e "
    "| fb c / e | fb coll. c / e | Δ NT (s) | Δ CR* |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]
for _, r in table.iterrows():
    lines.append(
        f"| {r['simulator']} | {r['humans']} | {r['method']} | {r['sr_cache']:.2f} | "
        f"{r['sr_evade']:.2f} | {cell(r['d_sr'], r['d_sr_lo'], r['d_sr_hi'], 2)} | "
        f"{r['collisions_cache']} / {r['collisions_evade']} | "
        f"{r['timeouts_cache']} / {r['timeouts_evade']} | "
        f"{r['fallbacks_cache']} / {r['fallbacks_evade']} | "
        f"{r['fallback_collisions_cache']} / {r['fallback_collisions_evade']} | "
        f"{cell(r['d_nt'], r['d_nt_lo'], r['d_nt_hi'], 2)} | "
        f"{cell(r['d_cr'], r['d_cr_lo'], r['d_cr_hi'])} |"
    )
lines += [
    "",
    f"## The goals with `fallback={DEFAULT}`",
    "",
    f"Goals: no fallback collision; lower bound of SR(AICP) − SR(ICP) ≥ {AICP_MARGIN}; ACP-W's "
    f"SR at 20 humans ≥ {ACP_W_SR}.",
    "",
    "| crowd | humans | fallback collisions (worst method) | SR(AICP) − SR(ICP) | AICP goal "
    "| ACP-W SR | ACP-W goal |",
    "|---|---|---|---|---|---|---|",
]
for _, g in goals.iterrows():
    acp_goal = "—" if pd.isna(g["acp_w_goal"]) else ("met" if g["acp_w_goal"] else "**not met**")
    lines.append(
        f"| {g['simulator']} | {g['humans']} | {g['fallback_collisions']} ({g['worst_method']}) "
        f"| {cell(g['d_sr_aicp_icp'], g['lo'], g['hi'], 2)} | "
        f"{'met' if g['aicp_goal'] else '**not met**'} | {g['acp_w_sr']:.2f} | {acp_goal} |"
    )
lines += [
    "",
    "## AICP − ICP at every crowd size, under each fallback",
    "",
    "Paired over the same cases: SR over all cases, CR* and NT over the cases both reached.",
    "",
    "| crowd | humans | fallback | SR ICP | SR AICP | Δ SR | Δ CR* | Δ NT (s) |",
    "|---|---|---|---|---|---|---|---|",
]
for _, r in aicp_table.iterrows():
    lines.append(
        f"| {r['simulator']} | {r['humans']} | {r['fallback']} | {r['sr_icp']:.2f} | "
        f"{r['sr_aicp']:.2f} | {cell(r['d_sr'], r['d_sr_lo'], r['d_sr_hi'], 2)} | "
        f"{cell(r['d_cr'], r['d_cr_lo'], r['d_cr_hi'])} | "
        f"{cell(r['d_nt'], r['d_nt_lo'], r['d_nt_hi'], 2)} |"
    )
lines += [
    "",
    "## Saturation of ACP-W's radii, and ACP-W with a floor under δ",
    "",
    "| crowd | humans | method | fallback | saturated τ per step | steps with one | infeasible "
    "| SR | timeouts | CR* | NT (s) |",
    "|---|---|---|---|---|---|---|---|---|---|---|",
]
for _, s in saturation.iterrows():
    lines.append(
        f"| {s['simulator']} | {s['humans']} | {s['method']} | {s['fallback']} | "
        f"{s['saturated_per_step']:.2f} | {100 * s['steps_saturated']:.0f} % | "
        f"{100 * s['infeasible']:.1f} % | {s['sr']:.2f} | {s['timeouts']} | "
        f"{s['cr_star']:.3f} | {s['nt']:.2f} |"
    )
text = "\n".join(lines) + "\n"
out = Path(OUT)
out.mkdir(parents=True, exist_ok=True)
(out / "fallback.md").write_text(text, encoding="utf-8")
table.to_csv(out / "fallback.csv", index=False)
goals.to_csv(out / "fallback_goals.csv", index=False)
saturation.to_csv(out / "fallback_saturation.csv", index=False)
aicp_table.to_csv(out / "fallback_aicp.csv", index=False)
print("wrote", out / "fallback.md")
display(Markdown(text))
