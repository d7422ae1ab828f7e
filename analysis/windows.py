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
# # Calibration windows anchored to the real history (issue 13)
#
# Input: the job folders of the windows study, ICP (and OffCP) at 10 humans, PSE, with
# `method.windows` ∈ {simulated (SPEC §4, the windows before issue 13), anchored, both, matched},
# predictor ∈ {cv, transformer}, test crowd ∈ {orca, social_force}, 100 cases per base seed:
#
# ```bash
# W="record=none launcher=joblib name=windows cases=100"
# W="$W predictor=transformer,cv simulator=orca,social_force"
# nice python -m icp_pipeline -m $W seed=1 method=icp method.windows=simulated,matched,anchored,both
# nice python -m icp_pipeline -m $W seed=0 method=icp method.windows=simulated,matched
# nice python -m icp_pipeline -m $W seed=1 method=offcp method.windows=simulated,matched,both
# python -m icp_pipeline.analysis runs/windows --out docs/results --only windows
# ```
#
# **Statistics.** Case k has the same scenario for every option of one (seed, predictor, crowd,
# method), so an option is compared with `simulated` by the mean over cases of the paired
# difference, with a percentile bootstrap 95 % interval (`N_BOOT` resamples of the cases,
# generator seeded with `BOOT_SEED`). SR's difference is over all cases; every other metric's
# over the cases both runs completed successfully (SPEC §8). CR is reported both ways: `cr`
# (SPEC §8, frame 0 counted) and `cr*` (`cr_after_start`, frame 0 left out); `cov τ` is the
# coverage per prediction step (`cr_tau1..5`, frame 0 counted). Radii: per case, the mean over
# its planning instants of `radius_tau*` (steps.parquet), and the radius at frame 0. Planning
# time: per case, the median over its planning instants of the total planning time.
#
# **Choice and confirmation.** The default is chosen on `CHOOSE_SEED` and the goal of issue 13
# is checked on `CONFIRM_SEED`, cases not looked at while choosing.

# %%
import json
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

import icp_pipeline
from icp_pipeline.analysis import load_runs
from icp_pipeline.analysis.stamp import commit as checkout_commit
from icp_pipeline.analysis.stats import bootstrap_mean

# %% tags=["parameters"]
RUNS = ["runs/windows"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)

# %%
N_BOOT = 10_000
BOOT_SEED = 0
CHOOSE_SEED, CONFIRM_SEED = 1, 0
DEFAULTS = {"icp": "matched", "offcp": "simulated"}  # what conf/method/{icp,offcp}.yaml ship
OPTIONS = ("simulated", "matched", "anchored", "both")
TAUS = range(1, 6)
GOAL = dict(gap=0.02, cr=0.90, sr_drop=0.02)  # issue 13's "done when", ORCA / transformer

runs = load_runs(RUNS, verify=VERIFY)
cases = runs.cases
cases = cases[cases["method"].isin(["icp", "offcp"]) & cases["windows"].notna()].copy()
print(runs.summary())

# %% [markdown]
# ## Per case: radii and planning time from the steps

# %%
steps = runs.steps()
steps = steps[steps["method"].isin(["icp", "offcp"]) & steps["windows"].notna()]
KEYS = ["seed", "predictor", "simulator", "method", "windows", "case"]
radius_cols = [f"radius_tau{k}" for k in TAUS]
per_case = steps.groupby(KEYS, dropna=False).agg(
    **{f"r{k}": (f"radius_tau{k}", "mean") for k in TAUS},
    time_ms=("time_total", lambda s: 1000 * s.median()),
)
first = steps[steps["t"] == 0].set_index(KEYS)[radius_cols]
first.columns = [f"r{k}_t0" for k in TAUS]
cases = cases.join(per_case, on=KEYS).join(first, on=KEYS)
cases["cr_gap"] = cases["cr_after_start"] - cases["cr"]
cases["infeasible"] = cases["infeasible_solves"] / cases["mpc_solves"]

# %% [markdown]
# ## Per configuration (means; SR over all cases, the rest over successful ones)

# %%
GROUP = ["seed", "predictor", "simulator", "method", "windows"]
METRICS = ["cr", "cr_after_start", "cr_gap", *[f"cr_tau{k}" for k in TAUS],
           *[f"r{k}" for k in TAUS], "r5_t0", "nt", "time_ms", "infeasible"]  # fmt: skip
ok = cases[cases["success"]]
summary = ok.groupby(GROUP)[METRICS].mean()
summary.insert(0, "sr", cases.groupby(GROUP)["success"].mean())
summary.insert(0, "cases", cases.groupby(GROUP)["case"].nunique())
order = {w: k for k, w in enumerate(OPTIONS)}
summary = summary.reset_index()
summary = summary.sort_values(
    ["seed", "method", "predictor", "simulator", "windows"],
    key=lambda s: s.map(order) if s.name == "windows" else s,
).reset_index(drop=True)
summary.round(3)

# %% [markdown]
# ## Paired differences against `simulated`

# %%
rng = np.random.default_rng(BOOT_SEED)


def boot_mean(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and percentile bootstrap 95 % interval (one stream of draws for the notebook)."""
    return bootstrap_mean(values, rng, N_BOOT)


DIFF_METRICS = ["sr", "cr", "cr_after_start", "cr_gap", *[f"cr_tau{k}" for k in TAUS],
                *[f"r{k}" for k in TAUS], "r5_t0", "nt", "time_ms"]  # fmt: skip
rows = []
for (seed, predictor, simulator, method), group in cases.groupby(GROUP[:-1]):
    base = group[group["windows"] == "simulated"].set_index("case")
    if base.empty:
        continue
    for option in OPTIONS[1:]:
        other = group[group["windows"] == option].set_index("case")
        if other.empty:
            continue
        both = other.join(base, how="inner", lsuffix="_a", rsuffix="_b")
        success = both["success_a"] & both["success_b"]
        for metric in DIFF_METRICS:
            if metric == "sr":
                d = (both["success_a"].astype(float) - both["success_b"].astype(float)).to_numpy()
            else:
                d = (both[f"{metric}_a"] - both[f"{metric}_b"])[success].astype(float)
                d = d.dropna().to_numpy()
            mean, lo, hi = boot_mean(d)
            rows.append(dict(seed=seed, predictor=predictor, simulator=simulator, method=method,
                             windows=option, metric=metric, n=len(d), mean=mean, lo=lo,
                             hi=hi))  # fmt: skip
diffs = pd.DataFrame(rows)
diffs.pivot_table(index=GROUP, columns="metric", values="mean", sort=False).round(3)

# %% [markdown]
# ## The goal of issue 13 (ICP, 10 humans, PSE, transformer, ORCA crowd)
# CR (frame 0 counted) within 0.02 of CR without frame 0, CR ≥ 0.90, SR not lower than
# `simulated`'s by more than 0.02; on the choosing seed for every option, on the confirming
# seed for the default.


# %%
def goal_rows(seed: int) -> pd.DataFrame:
    s = summary[
        (summary["seed"] == seed)
        & (summary["method"] == "icp")
        & (summary["predictor"] == "transformer")
        & (summary["simulator"] == "orca")
    ]
    s = s.set_index("windows")
    if "simulated" not in s.index:
        return pd.DataFrame()
    out = pd.DataFrame(
        dict(
            cr=s["cr"],
            cr_star=s["cr_after_start"],
            gap=s["cr_after_start"] - s["cr"],
            sr=s["sr"],
            sr_change=s["sr"] - s.loc["simulated", "sr"],
        )  # fmt: skip
    )
    out["meets"] = (
        (out["gap"].abs() <= GOAL["gap"])
        & (out["cr"] >= GOAL["cr"])
        & (out["sr_change"] >= -GOAL["sr_drop"])
    )
    return out.assign(seed=seed).reset_index()


goal = pd.concat([goal_rows(CHOOSE_SEED), goal_rows(CONFIRM_SEED)], ignore_index=True)
goal.round(3)


# %%
def commit() -> str:
    """The checkout's commit (the code the notebook and the pipeline ran), short hash."""
    return checkout_commit(Path(icp_pipeline.__file__).resolve().parent.parent)


def ci(metric_rows: pd.DataFrame, metric: str, digits: int = 3) -> str:
    r = metric_rows[metric_rows["metric"] == metric]
    if r.empty or np.isnan(r["lo"].iloc[0]):
        return "—"
    r = r.iloc[0]
    return f"{r['mean']:+.{digits}f} [{r['lo']:+.{digits}f}, {r['hi']:+.{digits}f}]"


def regime(r) -> str:
    return f"{r['predictor']} / {r['simulator']}"


def run_commits() -> str:
    """The code commits (short) the cases were computed at, from their provenance records."""
    found = set()
    for job in runs.jobs:
        for record in (Path(job) / "provenance").glob("*.json"):
            code = json.loads(record.read_text(encoding="utf-8")).get("code", {})
            found.add(code.get("commit", "unknown")[:7] + ("+dirty" if code.get("dirty") else ""))
    return ", ".join(sorted(found)) or "unknown"


seeds = sorted(int(x) for x in cases["seed"].dropna().unique())
lines = [
    "# Calibration windows anchored to the real history (issue 13)",
    "",
    f"Generated by `analysis/windows.py` from {len(runs.jobs)} job folders ({len(cases)} cases) "
    f"at commit {commit()} (cases computed at {run_commits()}); base seed(s) {seeds} (case k "
    "uses SeedSequence([seed, k])); the "
    f"default was chosen on seed {CHOOSE_SEED} and checked on seed {CONFIRM_SEED}; bootstrap "
    f"seed {BOOT_SEED}, {N_BOOT} resamples. 10 humans, PSE, NI = 3, CS = 8. Do not edit: re-run "
    "the notebook.",
    "",
    "Options (`method.windows`): **simulated** — windows of the simulated frames only (SPEC §4, "
    "the behaviour before issue 13); **anchored** — window 0 of every calibration copy, the real "
    "history t−4..t with its validity mask followed by the simulated t+1..t+5, i.e. exactly the "
    "input of the real prediction; **both** — anchored and simulated pooled; **matched** — "
    "anchored while the real history is shorter than T_obs (frames 0..3; in PSE only frame 0), "
    "simulated after. OffCP calibrates only at frame 0, where matched = anchored. Defaults: "
    + ", ".join(f"{m}: **{w}**" for m, w in DEFAULTS.items())
    + " (docs/results/README.md says why).",
    "",
    "`cr` counts frame 0 (SPEC §8), `cr*` leaves it out; `cov τ` per prediction step (frame 0 "
    "counted); `r τ` the mean radius over a case's planning instants (m), `r5 t=0` the τ = 5 "
    "radius at frame 0; time: median planning time per planning instant (ms). Differences are "
    "option − simulated, mean over paired cases with a percentile bootstrap 95 % interval; SR "
    "over all cases, the rest over cases both runs completed.",
    "",
    "## Goal of issue 13 (ICP, transformer, ORCA crowd)",
    "",
    f"CR within {GOAL['gap']} of CR*, CR ≥ {GOAL['cr']}, SR not lower than simulated's by more "
    f"than {GOAL['sr_drop']}.",
    "",
    "| seed | windows | CR | CR* | CR* − CR | SR | SR − SR(simulated) | meets the goal |",
    "|---|---|---|---|---|---|---|---|",
]
for _, r in goal.iterrows():
    role = "choose" if r["seed"] == CHOOSE_SEED else "confirm"
    lines.append(
        f"| {r['seed']} ({role}) | {r['windows']} | {r['cr']:.3f} | {r['cr_star']:.3f} | "
        f"{r['gap']:+.3f} | {r['sr']:.2f} | {r['sr_change']:+.2f} | "
        f"{'yes' if r['meets'] else 'no'} |"
    )
lines += ["", "## Per configuration (means; SR over all cases, the rest over successful ones)", ""]
lines.append("| seed | method | predictor / crowd | windows | cases | SR | CR | CR* | "
             + " | ".join(f"cov τ{k}" for k in TAUS) + " | "
             + " | ".join(f"r τ{k}" for k in TAUS)
             + " | r5 t=0 | NT | time ms | infeasible |")  # fmt: skip
lines.append("|---" * (8 + 2 * len(TAUS) + 4) + "|")
for _, r in summary.iterrows():
    covs = " | ".join(f"{r[f'cr_tau{k}']:.3f}" for k in TAUS)
    radii = " | ".join(f"{r[f'r{k}']:.3f}" for k in TAUS)
    lines.append(
        f"| {r['seed']} | {r['method']} | {regime(r)} | {r['windows']} | {r['cases']} | "
        f"{r['sr']:.2f} | {r['cr']:.3f} | {r['cr_after_start']:.3f} | {covs} | {radii} | "
        f"{r['r5_t0']:.3f} | {r['nt']:.2f} | {r['time_ms']:.1f} | {100 * r['infeasible']:.1f} % |"
    )
lines += ["", "## Paired differences against simulated: coverage", ""]
lines.append("| seed | method | predictor / crowd | windows | n | Δ CR | Δ CR* | Δ (CR* − CR) | "
             + " | ".join(f"Δ cov τ{k}" for k in TAUS) + " |")  # fmt: skip
lines.append("|---" * (8 + len(TAUS)) + "|")
for _, g in diffs.groupby(GROUP, sort=False):
    r = g.iloc[0]
    n = int(g.loc[g["metric"] == "cr", "n"].iloc[0])
    cells = " | ".join(ci(g, m) for m in ["cr", "cr_after_start", "cr_gap",
                                         *[f"cr_tau{k}" for k in TAUS]])  # fmt: skip
    lines.append(f"| {r['seed']} | {r['method']} | {regime(r)} | {r['windows']} | {n} | {cells} |")
lines += ["", "## Paired differences against simulated: radii, SR, NT, planning time", ""]
lines.append("| seed | method | predictor / crowd | windows | "
             + " | ".join(f"Δ r τ{k} (m)" for k in TAUS)
             + " | Δ r5 t=0 (m) | Δ SR | Δ NT (s) | Δ time (ms) |")  # fmt: skip
lines.append("|---" * (4 + len(TAUS) + 4) + "|")
for _, g in diffs.groupby(GROUP, sort=False):
    r = g.iloc[0]
    cells = " | ".join(ci(g, m) for m in [*[f"r{k}" for k in TAUS], "r5_t0", "sr", "nt"])
    lines.append(
        f"| {r['seed']} | {r['method']} | {regime(r)} | {r['windows']} | {cells} | "
        f"{ci(g, 'time_ms', 1)} |"
    )
text = "\n".join(lines) + "\n"
out = Path(OUT)
out.mkdir(parents=True, exist_ok=True)
(out / "windows.md").write_text(text, encoding="utf-8")
diffs.to_csv(out / "windows.csv", index=False)
print("wrote", out / "windows.md", out / "windows.csv")
display(Markdown(text))
