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
# # The paper's claims under test, per regime (issues 11 and 12)
#
# Input: the job folders of `python -m icp_pipeline -m experiment=claims` (conf/claim_row:
# ICP, blind ICP with and without the robot in the predictor's input, OffCP both ways, bounded
# ACP-A / ACP-W, nominal MPC, the ORCA robot at 10 humans; ICP at 5 and 20 humans, ACP-W at 5;
# ICP with CS = 2 / 64 and NI = 1 / 10), in six regimes: predictor {cv, transformer} x test crowd
# {orca, orca_noisy (goal shifts and end-goal changes), social_force}, and a dense regime
# (issue 26): transformer / orca with the 10-human rows run at 20 humans (claims 3 and 4, which
# compare crowd sizes, only in the 10-human regimes). Every row keeps the paper's cache fallback.
#
# **Statistics.** Case k has the same scenario for every method of a regime and crowd size, so a
# comparison is the mean over cases of the paired difference, with a percentile bootstrap 95 %
# interval (`N_BOOT` resamples of the cases, generator seeded with `BOOT_SEED`). CR (and NT) are
# defined on successful cases (SPEC §8): a pair counts when both cases succeeded. Comparisons
# across crowd sizes (5 vs 20 humans) are not paired (different scenarios): the two groups are
# resampled independently. CR is reported both ways: `cr` (SPEC §8, frame 0 counted) and
# `cr*` (`cr_after_start`, frame 0 left out).
#
# **Verdict rules (fixed before the study was run).** With [lo, hi] the 95 % interval:
# - "A above B": *holds* if lo > 0, *fails* if hi ≤ 0, else *inconclusive*.
# - "as good as" / "stable" (equivalence, margin ±`MARGIN_CR` CR): *holds* if
#   −m ≤ lo and hi ≤ m, *fails* if lo > m or hi < −m, else *inconclusive*.
# - "NT not above" (non-inferiority, margin `MARGIN_NT` s): *holds* if hi < m, *fails* if
#   lo > m, else *inconclusive*.
# - "ACP-W below CR 0.75 in several 5-human cases": the share of successful 5-human ACP-W cases
#   with CR < 0.75 (bootstrap interval of the share); *holds* if lo > `SEVERAL_LO` (more than one
#   case in a hundred), *fails* if hi < `SEVERAL_HI` (fewer than three in a hundred), else
#   *inconclusive*.
# - "ICP's gain over OffCP is due to interaction awareness" (issue 12): the gain ICP − OffCP
#   splits into ICP − blind ICP (interaction awareness) and blind ICP − OffCP (online
#   recalibration); the verdict is on the paired contrast (ICP − blind) − (blind − OffCP):
#   *holds* if lo > 0 (interaction awareness is the larger part), *fails* if hi < 0, else
#   *inconclusive*. The split is shown for both choices of the robot in the predictor's input
#   (blind ICP matched with the OffCP variant of the same choice).
#
# A missing configuration gives the verdict "no data".

# %%
from pathlib import Path

import numpy as np
import pandas as pd
from IPython.display import Markdown, display

import icp_pipeline
from icp_pipeline.analysis import load_runs
from icp_pipeline.analysis.stamp import commit as checkout_commit
from icp_pipeline.analysis.stats import bootstrap_mean

# %% tags=["parameters"]
RUNS = ["runs/claims"]  # job folders, or folders searched for job folders
OUT = "runs/analysis"  # output folder
VERIFY = True  # check the job folders' merged tables (True: refuse a mismatch, "warn": say it)

# %%
N_BOOT = 10_000
BOOT_SEED = 0
MARGIN_CR = 0.02  # equivalence margin of "as good as" / "stable" (CR)
MARGIN_NT = 0.3  # s, non-inferiority margin of "NT not above"
SEVERAL_LO, SEVERAL_HI = 0.01, 0.03  # "several" cases in a hundred
CR_WAYS = {"cr": "cr", "cr*": "cr_after_start"}
# (predictor, test crowd, crowd size): the six regimes at 10 humans and a dense one (issue 26)
# with the rows of 10 humans run at 20 (the rows of their own crowd size do not apply there)
REGIMES = [
    (p, s, 10) for p in ("cv", "transformer") for s in ("orca", "orca_noisy", "social_force")
]
REGIMES.append(("transformer", "orca", 20))


def regime_label(predictor: str, simulator: str, humans: int) -> str:
    return f"{predictor} / {simulator}" + ("" if humans == 10 else f" / {humans} humans")


runs = load_runs(RUNS, verify=VERIFY)
cases = runs.cases
print(runs.summary())

# %% [markdown]
# ## Configurations
# Each row of the study is picked by its settings (columns of `cases.parquet`), not by folder.

# %%
ROWS = {
    "ICP": dict(method="icp", humans=10, ni=3, cs=8, robot_visible=True, robot_in_predictor=True),
    "blind ICP": dict(
        method="icp", humans=10, ni=3, cs=8, robot_visible=False, robot_in_predictor=True
    ),  # fmt: skip
    "blind ICP (masked)": dict(
        method="icp", humans=10, ni=3, cs=8, robot_visible=False, robot_in_predictor=False
    ),  # fmt: skip
    "OffCP": dict(method="offcp", humans=10, cs=8, robot_in_predictor=True),
    "OffCP (masked)": dict(method="offcp", humans=10, cs=8, robot_in_predictor=False),
    "ACP-A": dict(method="acp_a", humans=10, saturation="max"),
    "ACP-W": dict(method="acp_w", humans=10, saturation="max"),
    "nominal": dict(method="nominal", humans=10),
    "ORCA": dict(method="orca", humans=10),
    "ICP h5": dict(method="icp", humans=5, ni=3, cs=8, robot_visible=True, robot_in_predictor=True),
    "ICP h20": dict(
        method="icp", humans=20, ni=3, cs=8, robot_visible=True, robot_in_predictor=True
    ),  # fmt: skip
    "ACP-W h5": dict(method="acp_w", humans=5, saturation="max"),
    "ICP CS=2": dict(
        method="icp", humans=10, ni=3, cs=2, robot_visible=True, robot_in_predictor=True
    ),  # fmt: skip
    "ICP CS=64": dict(
        method="icp", humans=10, ni=3, cs=64, robot_visible=True, robot_in_predictor=True
    ),  # fmt: skip
    "ICP NI=1": dict(
        method="icp", humans=10, ni=1, cs=8, robot_visible=True, robot_in_predictor=True
    ),  # fmt: skip
    "ICP NI=10": dict(
        method="icp", humans=10, ni=10, cs=8, robot_visible=True, robot_in_predictor=True
    ),  # fmt: skip
}


def select(row: str, predictor: str, simulator: str, humans: int = 10) -> pd.DataFrame:
    """Cases (indexed by case) of one configuration in one regime (PSE; the ORCA robot ignores
    the predictor and the execution scheme); ``humans``: the regime's crowd size, which the rows
    of 10 humans take (a row of its own crowd size belongs to the 10-human regimes only). Empty
    when the study did not run it."""
    want = dict(ROWS[row])
    if humans != 10:
        if want["humans"] != 10:
            return cases.iloc[:0].set_index("case")
        want["humans"] = humans
    mask = (cases["simulator"] == simulator) & (cases["human_goals"].fillna("true") == "true")
    if want["method"] != "orca":
        mask &= (cases["predictor"] == predictor) & (cases["es"] == "pse")
    for key, value in want.items():
        mask &= cases[key] == value
    mask = mask.fillna(False).astype(bool)
    picked = cases[mask]
    if picked["job_hash"].nunique() > 1:
        raise ValueError(f"{row} {predictor}/{simulator}/{humans}: several configurations match")
    return picked.drop_duplicates("case").set_index("case")


# %% [markdown]
# ## Per regime: outcome, infeasible solves and coverage of every configuration
# Means over successful cases (SR over all); `infeasible` is the share of MPC solves that were
# infeasible (ACP's and OffCP's counts include their t = 0 nominal solve).

# %%
summary = []
for predictor, simulator, humans in REGIMES:
    for row in ROWS:
        c = select(row, predictor, simulator, humans)
        if c.empty:
            continue
        ok = c[c["success"]]
        solves = c["mpc_solves"].sum()
        summary.append(
            dict(
                regime=regime_label(predictor, simulator, humans),
                row=row,
                cases=len(c),
                sr=c["success"].mean(),
                infeasible=c["infeasible_solves"].sum() / solves if solves else np.nan,
                cache_uses=int(c["cache_uses"].sum()),
                fallback_uses=int(c["fallback_uses"].sum()),
                fallback_collisions=int(c["fallback_collision"].sum()),
                nt=ok["nt"].mean(),
                cr=ok["cr"].mean(),
                cr_star=ok["cr_after_start"].mean(),
                cr_all=c["cr"].mean(),
                cr_star_all=c["cr_after_start"].mean(),
            )
        )
summary = pd.DataFrame(summary)
summary.round(3)


# %% [markdown]
# ## Comparisons

# %%
rng = np.random.default_rng(BOOT_SEED)


def boot_mean(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and percentile bootstrap 95 % interval (one stream of draws for the notebook)."""
    return bootstrap_mean(values, rng, N_BOOT)


def paired(a: pd.DataFrame, b: pd.DataFrame, column: str) -> np.ndarray:
    """Per-case differences a − b over cases where both succeeded and both values exist."""
    both = a.join(b, how="inner", lsuffix="_a", rsuffix="_b")
    ok = both["success_a"] & both["success_b"]
    d = (both[f"{column}_a"] - both[f"{column}_b"])[ok].astype(float)
    return d.dropna().to_numpy()


def unpaired(a: pd.DataFrame, b: pd.DataFrame, column: str) -> tuple[float, float, float, int]:
    """Difference of means a − b over successful cases, groups resampled independently."""
    xa = a.loc[a["success"], column].astype(float).dropna().to_numpy()
    xb = b.loc[b["success"], column].astype(float).dropna().to_numpy()
    if len(xa) == 0 or len(xb) == 0:
        return np.nan, np.nan, np.nan, 0
    ia = rng.integers(0, len(xa), size=(N_BOOT, len(xa)))
    ib = rng.integers(0, len(xb), size=(N_BOOT, len(xb)))
    diff = xa[ia].mean(axis=1) - xb[ib].mean(axis=1)
    lo, hi = np.percentile(diff, [2.5, 97.5])
    return float(xa.mean() - xb.mean()), float(lo), float(hi), min(len(xa), len(xb))


def verdict(kind: str, lo: float, hi: float) -> str:
    if np.isnan(lo):
        return "no data"
    if kind == "above":
        return "holds" if lo > 0 else "fails" if hi <= 0 else "inconclusive"
    if kind == "equivalent":
        m = MARGIN_CR
        return "holds" if -m <= lo and hi <= m else "fails" if lo > m or hi < -m else "inconclusive"
    if kind == "not_above_nt":
        m = MARGIN_NT
        return "holds" if hi < m else "fails" if lo > m else "inconclusive"
    if kind == "several":
        return "holds" if lo > SEVERAL_LO else "fails" if hi < SEVERAL_HI else "inconclusive"
    raise ValueError(kind)


records = []


def add(claim, regime, comparison, metric, kind, stats, n):
    mean, lo, hi = stats
    records.append(
        dict(
            claim=claim,
            regime=regime_label(*regime),
            comparison=comparison,
            metric=metric,
            n=n,
            mean=mean,
            lo=lo,
            hi=hi,
            verdict=verdict(kind, lo, hi),
        )
    )


def compare(claim, regime, left, right, kind, metrics=CR_WAYS):
    a, b = select(left, *regime), select(right, *regime)
    for label, column in metrics.items():
        d = paired(a, b, column) if not (a.empty or b.empty) else np.empty(0)
        add(claim, regime, f"{left} − {right}", label, kind, boot_mean(d), len(d))


C1, C2 = "1. ICP's CR above OffCP's", "2. ICP's CR above ACP's (PSE)"
C3, C4 = "3. ICP's CR stable from 5 to 20 humans", "4. ACP-W below CR 0.75 in several 5-human cases"
C5, C6 = "5. CS = 2 as good as CS = 64", "6. NI = 1 as good as NI = 10"
C7 = "7. ICP's NT not above the CP baselines'"
C8 = "8. ICP's gain over OffCP is due to interaction awareness"

for regime in REGIMES:
    for base in ("OffCP", "OffCP (masked)"):
        compare(C1, regime, "ICP", base, "above")
    for base in ("ACP-A", "ACP-W"):
        compare(C2, regime, "ICP", base, "above")
    if regime[2] != 10:  # claims 3 and 4 compare crowd sizes: the 10-human regimes hold them
        h5 = h20 = w5 = pd.DataFrame()
    else:
        h5, h20 = select("ICP h5", *regime), select("ICP h20", *regime)
        w5 = select("ACP-W h5", *regime)
    for label, column in CR_WAYS.items():
        mean, lo, hi, n = unpaired(h20, h5, column) if not (h5.empty or h20.empty) else (
            np.nan, np.nan, np.nan, 0)  # fmt: skip
        add(C3, regime, "ICP h20 − ICP h5 (unpaired)", label, "equivalent", (mean, lo, hi), n)
    for label, column in CR_WAYS.items():
        ok = w5[w5["success"]] if not w5.empty else w5
        below = (ok[column].astype(float) < 0.75).to_numpy(dtype=float) if len(ok) else np.empty(0)
        add(C4, regime, "share of ACP-W h5 cases with CR < 0.75", label, "several",
            boot_mean(below), len(below))  # fmt: skip
    compare(C5, regime, "ICP CS=2", "ICP CS=64", "equivalent")
    compare(C6, regime, "ICP NI=1", "ICP NI=10", "equivalent")
    for base in ("OffCP", "ACP-A", "ACP-W"):
        compare(C7, regime, "ICP", base, "not_above_nt", {"nt (s)": "nt"})
    for blind, off in (("blind ICP", "OffCP"), ("blind ICP (masked)", "OffCP (masked)")):
        icp, bl, of = select("ICP", *regime), select(blind, *regime), select(off, *regime)
        for label, column in CR_WAYS.items():
            if icp.empty or bl.empty or of.empty:
                contrast = f"contrast (ICP − {blind}) − ({blind} − {off})"
                add(C8, regime, contrast, label, "above", (np.nan,) * 3, 0)
                continue
            tri = icp.join(bl, rsuffix="_b").join(of, rsuffix="_o", how="inner")
            ok = tri["success"] & tri["success_b"] & tri["success_o"]
            x = tri.loc[ok, [column, f"{column}_b", f"{column}_o"]].astype(float).dropna()
            aware, online = x[column] - x[f"{column}_b"], x[f"{column}_b"] - x[f"{column}_o"]
            n = len(x)
            for part, values in ((f"ICP − {blind}", aware), (f"{blind} − {off}", online)):
                mean, lo, hi = boot_mean(values.to_numpy())
                records.append(dict(claim=C8, regime=regime_label(*regime), comparison=part,
                                    metric=label, n=n, mean=mean, lo=lo, hi=hi,
                                    verdict="(component)"))  # fmt: skip
            add(C8, regime, f"contrast (ICP − {blind}) − ({blind} − {off})", label, "above",
                boot_mean((aware - online).to_numpy()), n)  # fmt: skip

table = pd.DataFrame(records)
n_intervals = int(table["lo"].notna().sum())
n_verdicts = int(table["verdict"].isin(["holds", "fails", "inconclusive"]).sum())
print(f"{n_intervals} intervals, {n_verdicts} verdicts")
table.round(3)

# %% [markdown]
# ## Verdicts per claim and regime

# %%
verdicts = table[~table["verdict"].isin(["(component)"])].copy()
verdicts["short"] = verdicts["metric"] + ": " + verdicts["verdict"]
matrix = (
    verdicts.groupby(["claim", "comparison", "regime"], sort=False)["short"]
    .agg(" · ".join)
    .unstack("regime")
)
display(matrix)


# %%
def commit() -> str:
    """The checkout's commit (the code the notebook and the pipeline ran), short hash."""
    return checkout_commit(Path(icp_pipeline.__file__).resolve().parent.parent)


def cell(r) -> str:
    if np.isnan(r["lo"]):
        return "—"
    unit = "" if r["metric"].startswith("cr") else " s" if r["metric"].startswith("nt") else ""
    return f"{r['mean']:+.3f}{unit} [{r['lo']:+.3f}, {r['hi']:+.3f}]"


seeds = sorted(int(x) for x in cases["seed"].dropna().unique())
lines = [
    "# The paper's claims under test",
    "",
    f"Generated by `analysis/claims.py` from {len(runs.jobs)} job folders "
    f"({len(cases)} cases) at commit {commit()}; base seed(s) {seeds} (case k uses "
    f"SeedSequence([seed, k])), bootstrap seed {BOOT_SEED}, {N_BOOT} resamples. "
    "Do not edit: re-run the notebook.",
    "",
    "Mean paired difference over cases (both successful) with a percentile bootstrap 95 % "
    "interval `[lo, hi]`; `cr` counts frame 0, `cr*` leaves it out (SPEC §8). Verdict rules "
    f"(fixed before the run): *above* holds if lo > 0, fails if hi ≤ 0; *as good as* / "
    f"*stable* holds if the interval lies inside ±{MARGIN_CR} CR, fails if it lies outside; "
    f"*NT not above* holds if hi < {MARGIN_NT} s, fails if lo > {MARGIN_NT} s; *several* holds "
    f"if the share's lo > {SEVERAL_LO}, fails if hi < {SEVERAL_HI}; claim 8 is judged on the "
    "contrast (interaction part − online-recalibration part) > 0; otherwise inconclusive.",
    "",
    f"**Multiple comparisons.** The table holds {n_intervals} intervals ({n_verdicts} with a "
    "verdict); at 95 % each, about "
    f"{round(0.05 * n_intervals)} of them would miss the true value by chance alone, so a single "
    "verdict resting on an interval that barely clears its threshold is weak evidence; a claim "
    "is only as strong as its agreement across regimes and both CR counts.",
    "",
    "## Verdicts",
    "",
]
regimes = [regime_label(*regime) for regime in REGIMES]
lines.append("| claim | comparison | " + " | ".join(regimes) + " |")
lines.append("|---|---|" + "---|" * len(regimes))
for (claim, comparison), row in matrix.iterrows():
    cells = " | ".join(str(row.get(r, "—")) for r in regimes)
    lines.append(f"| {claim} | {comparison} | {cells} |")
lines += ["", "The intervals behind every verdict are in the detailed tables below.", ""]
lines += ["## Per configuration (means; SR over all cases, the rest over successful ones)", ""]
lines.append(
    "*fallbacks*: planning steps without a feasible plan, at which the paper's cache "
    "fallback acted (the study keeps it); *fb coll.*: collisions within 5 frames after one."
)
lines.append("")
lines.append("| regime | row | cases | SR | infeasible | fallbacks | fb coll. | NT | CR | CR* |")
lines.append("|---|---|---|---|---|---|---|---|---|---|")
for _, r in summary.iterrows():
    lines.append(
        f"| {r['regime']} | {r['row']} | {r['cases']} | {r['sr']:.2f} | "
        f"{100 * r['infeasible']:.1f} % | {r['fallback_uses']} | {r['fallback_collisions']} | "
        f"{r['nt']:.2f} | {r['cr']:.3f} | {r['cr_star']:.3f} |"
    )
lines += ["", "## Every interval", ""]
for claim, group in table.groupby("claim", sort=True):
    lines += [f"### {claim}", ""]
    lines.append("| regime | comparison | metric | n | mean [lo, hi] | verdict |")
    lines.append("|---|---|---|---|---|---|")
    for _, r in group.iterrows():
        lines.append(
            f"| {r['regime']} | {r['comparison']} | {r['metric']} | "
            f"{r['n']} | {cell(r)} | {r['verdict']} |"
        )
    lines.append("")
text = "\n".join(lines)
out = Path(OUT)
out.mkdir(parents=True, exist_ok=True)
(out / "claims.md").write_text(text, encoding="utf-8")
table.to_csv(out / "claims.csv", index=False)
summary.to_csv(out / "claims_configurations.csv", index=False)
print("wrote", out / "claims.md", out / "claims.csv", out / "claims_configurations.csv")
display(Markdown(text))
