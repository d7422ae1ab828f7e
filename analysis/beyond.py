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
# # Beyond the paper: adaptive ICP (issue 16)
#
# Input: the job folders of (`record=none launcher=joblib` on every line)
# ```bash
# python -m icp_pipeline -m method=icp,aicp,offcp,acp_w simulator=orca,orca_noisy,social_force \
#     cases=100 seed=0 name=beyond
# python -m icp_pipeline -m method=aicp simulator=orca,orca_noisy,social_force \
#     ++method.gamma=0.01 cases=100 seed=0 name=beyond
# python -m icp_pipeline -m method=icp,aicp simulator=social_force ++method.human_goals=inferred \
#     cases=100 seed=0 name=beyond
# python -m icp_pipeline -m method=aicp simulator=social_force ++method.human_goals=inferred \
#     ++method.gamma=0.01 cases=100 seed=0 name=beyond
# python -m icp_pipeline -m method=aicp simulator=social_force ++method.gamma=0.01 \
#     ++method.gamma_start=0.1,null ++method.feedback_from=4,0 cases=100 seed=0 name=beyond_options
# python -m icp_pipeline -m method=icp,aicp simulator=social_force,orca cases=100 seed=2 \
#     name=beyond_seed2
# python -m icp_pipeline -m method=aicp simulator=social_force,orca ++method.gamma=0.015 \
#     cases=100 seed=2 name=beyond_seed2
# ```
# and the exploratory runs `name=aicp_diag*` (30 social-force cases, seed 1: the tuning seed).
# 10 humans, PSE, transformer. Case k has the same scenario for every method of a test crowd, so
# a comparison with ICP is the mean over cases of the paired difference, with a percentile
# bootstrap 95 % interval (`N_BOOT` resamples of the cases, seeded `BOOT_SEED`). SR and the
# infeasible share are over all cases; NT, ITR and CR over the cases where both succeeded
# (SPEC §8). `cr` counts frame 0, `cr*` (`cr_after_start`) leaves it out. "after cache": the
# collisions whose last planning instant fell back to the cached plan (an infeasible solve).
# Runs as a notebook or as a script: `python analysis/beyond.py [OUT]` (writes OUT/beyond.md).

# %%
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from icp_pipeline.analysis.stamp import commit
from icp_pipeline.analysis.stats import bootstrap_mean
from icp_pipeline.analysis.tables import AnalysisInputError, find_jobs

# %% tags=["parameters"]
RUNS = ["runs/beyond", "runs/beyond_seed2"]  # the study (seeds 0 and 2: cases not tuned on)
TUNING = ["runs/aicp_diag", "runs/aicp_diag2", "runs/aicp_diag3", "runs/aicp_diag4",
          "runs/aicp_diag5", "runs/aicp_diag6", "runs/aicp_diag7"]  # fmt: skip
# (exploratory runs: seed 1, 30 social-force cases)
OPTIONS = ["runs/beyond_options"]  # AICP options on the study's cases
OUT = "docs/results"

# %%
if __name__ == "__main__" and len(sys.argv) > 1 and not sys.argv[1].startswith("-"):
    OUT = sys.argv[1]
N_BOOT, BOOT_SEED = 10_000, 0


def load(paths: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Cases and planning steps of every job folder under ``paths``, one configuration per job
    folder (its ``job_hash``). Not ``load_runs``: its configuration columns do not hold AICP's
    settings (gamma, aggregation, correction, ...), so it would merge AICP variants."""
    jobs = []
    for p in paths:
        try:
            jobs += find_jobs([p])
        except AnalysisInputError:  # absent, or no finished job yet
            continue
    if not jobs:
        return pd.DataFrame(), pd.DataFrame()
    cases = pd.concat([pd.read_parquet(j / "cases.parquet") for j in jobs], ignore_index=True)
    steps = pd.concat([pd.read_parquet(j / "steps.parquet") for j in jobs], ignore_index=True)
    return cases, steps


cases, steps = load(RUNS + OPTIONS)
cases = cases.copy()
# a collision "after cache": the last planning instant before it fell back to the cached plan
last = steps.sort_values("t").groupby(["job_hash", "case"]).tail(1).set_index(["job_hash", "case"])
cache_last = last["cache_use"].reindex(pd.MultiIndex.from_frame(cases[["job_hash", "case"]]))
cases["after_cache"] = cases["collision"].to_numpy() & cache_last.fillna(False).to_numpy(bool)
cases["infeasible_share"] = cases["infeasible_solves"] / cases["mpc_solves"]
cases["plan_ms"] = 1000 * cases["plan_time_mean"]
cases["sr"] = cases["success"].astype(float)


# AICP's defaults, read from its config (importing the package from analysis/ would shadow the
# `coverage` module with analysis/coverage.py)
AICP_DEFAULTS = {k: v for k, v in yaml.safe_load(Path("conf/method/aicp.yaml").read_text()).items()
                 if k in ("correction", "aggregation", "gamma", "gamma_start", "feedback_from",
                          "relax", "theta_min", "bound_speed")}  # fmt: skip
AICP_DEFAULTS["fallback"] = yaml.safe_load(Path("conf/config.yaml").read_text())["fallback"]


def label(row) -> str:
    if row["method"] != "aicp":
        name = {"icp": "ICP", "offcp": "OffCP", "acp_w": "ACP-W"}[row["method"]]
    else:
        start = row.get("gamma_start")
        start = "" if pd.isna(start) else f", γ₀={start:g}"
        start += ", from frame 0" if row.get("feedback_from") == 0 else ""
        start += "" if row.get("relax") == AICP_DEFAULTS["relax"] else f", relax {row['relax']}"
        fallback = row.get("fallback")
        start += "" if fallback == AICP_DEFAULTS["fallback"] else f", fallback {fallback}"
        name = f"AICP ({row['correction']}, {row['aggregation']}, γ={row['gamma']:g}{start})"

        def same(value, wanted) -> bool:
            return pd.isna(value) if wanted is None else (not pd.isna(value) and value == wanted)

        default = all(same(row.get(k), v) for k, v in AICP_DEFAULTS.items())
        name = ("**AICP default** " + name[5:]) if default else name
    inferred = str(row.get("human_goals")) == "inferred"
    return name + (" inferred goals" if inferred else "")


cases["row"] = cases.apply(label, axis=1)
# one configuration computed twice (a study folder and an options folder): keep one copy
cases = cases.drop_duplicates(["row", "simulator", "seed", "case"])
cases["crowd"] = cases["simulator"]
ALL = ["sr", "infeasible_share", "plan_ms"]
SUCCESS = ["nt", "itr", "cr", "cr_after_start"]
NAMES = {"sr": "SR", "nt": "NT (s)", "itr": "ITR", "cr": "CR", "cr_after_start": "CR*",
         "infeasible_share": "infeasible", "plan_ms": "plan (ms)"}  # fmt: skip


def boot(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and bootstrap 95 % interval, each comparison from a fresh generator."""
    return bootstrap_mean(values, np.random.default_rng(BOOT_SEED), N_BOOT)


def reference(row: str) -> str:
    return "ICP inferred goals" if row.endswith("inferred goals") else "ICP"


# %%
lines = []
CROWDS = ["orca", "orca_noisy", "social_force"]
groups = [(c, s) for s in sorted(cases.seed.unique()) for c in CROWDS
          if ((cases.crowd == c) & (cases.seed == s)).any()]  # fmt: skip
for crowd, seed in groups:
    here = cases[(cases.crowd == crowd) & (cases.seed == seed)]
    rows = sorted(here.row.unique(), key=lambda r: (r.endswith("inferred goals"), r != "ICP", r))
    lines += [f"\n### Test crowd `{crowd}`, seed {seed}\n",
              "| method | n | " + " | ".join(NAMES[m] for m in ALL + SUCCESS)
              + " | collisions (after cache) |",
              "|---|---|" + "---|" * (len(ALL + SUCCESS) + 1)]  # fmt: skip
    for r in rows:
        c = here[here.row == r]
        s = c[c.success]
        cells = [f"{c[m].mean():.3f}" if m != "plan_ms" else f"{c[m].mean():.0f}" for m in ALL]
        cells += [f"{s[m].mean():.3f} ± {s[m].std(ddof=0):.3f}" for m in SUCCESS]
        cells.append(f"{int(c.collision.sum())} ({int(c.after_cache.sum())})")
        lines.append(f"| {r} | {len(c)} | " + " | ".join(cells) + " |")
    lines += ["", "Paired difference to ICP (same goals mode), mean [bootstrap 95 % interval]:", "",
              "| method | " + " | ".join(NAMES[m] for m in ["sr", "nt", "cr", "cr_after_start",
                                                          "infeasible_share"]) + " |",
              "|---|" + "---|" * 5]  # fmt: skip
    for r in rows:
        ref = reference(r)
        if r == ref or ref not in rows:
            continue
        a = here[here.row == r].set_index("case")
        b = here[here.row == ref].set_index("case")
        common = a.index.intersection(b.index)
        a, b = a.loc[common], b.loc[common]
        both = a.success & b.success
        cells = []
        for m in ["sr", "nt", "cr", "cr_after_start", "infeasible_share"]:
            mask = slice(None) if m in ALL else both
            d = (a[m].astype(float) - b[m].astype(float))[mask].to_numpy()
            mean, lo, hi = boot(d)
            cells.append(f"{mean:+.3f} [{lo:+.3f}, {hi:+.3f}]")
        lines.append(f"| {r} − {ref} | " + " | ".join(cells) + " |")
table = "\n".join(lines)
print(table)

# %% [markdown]
# ## Tuning and mechanism (seed 1)
# Every exploratory configuration on social-force crowds; a collision "after cache" is one
# whose last planning instant fell back to the cached plan (an infeasible solve).


# %%
def tuning_rows(paths: list[str]) -> pd.DataFrame:
    c, steps = load(paths)
    if not len(c):
        return pd.DataFrame()
    rows = []
    keys = ["method", "simulator", "windows", "correction", "aggregation", "gamma", "gamma_start",
            "feedback_from", "relax", "fallback"]  # fmt: skip
    keys = [k for k in keys if k in c]
    for key, g in c.groupby(keys, dropna=False):
        setting = dict(zip(keys, key, strict=True))
        s_ = steps[steps.job_hash.isin(g.job_hash.unique())]
        after_cache = 0
        for _, r in g[g.collision].iterrows():
            last = s_[s_.case == r.case].sort_values("t").tail(1)
            after_cache += int(bool(last.cache_use.any()))
        ok = g[g.success]
        rows.append({**{k: v for k, v in setting.items() if not pd.isna(v)} | {},
                     "n": len(g), "SR": g.success.mean(), "CR*": ok.cr_after_start.mean(),
                     "CR": ok.cr.mean(), "NT": ok.nt.mean(),
                     "infeasible": g.infeasible_solves.sum() / g.mpc_solves.sum(),
                     "cache uses": int(g.cache_uses.sum()), "collisions": int(g.collision.sum()),
                     "after cache": after_cache, "r5 mean": s_.radius_tau5.mean()})  # fmt: skip
    return pd.DataFrame(rows)


def md_table(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in frame.iterrows():
        out.append("| " + " | ".join(cell(k, v) for k, v in r.items()) + " |")
    return "\n".join(out)


def cell(key: str, value) -> str:
    if not isinstance(value, str) and pd.isna(value):
        return ""
    if key == "feedback_from":
        return str(int(value))
    return f"{value:.3f}" if isinstance(value, float) else str(value)


tuning = tuning_rows(TUNING)
if len(tuning):
    tuning = tuning[tuning.simulator == "social_force"].drop(columns="simulator")
    tuning = tuning.sort_values(["windows", "method", "correction", "aggregation", "gamma"],
                                na_position="first")  # fmt: skip
tuning_md = md_table(tuning) if len(tuning) else "(no tuning runs found)"
print(tuning_md)

# %%
windows = sorted(str(w) for w in cases.get("windows", pd.Series(["simulated"])).dropna().unique())
seeds = sorted(int(s) for s in cases.seed.unique())
stamp = (f"<!-- stamp: generated by analysis/beyond.py at commit {commit(Path('.').resolve())}, "
         f"base seeds {seeds} (case k: SeedSequence([seed, k])), runs {', '.join(RUNS + OPTIONS)}, "
         f"tuning runs {', '.join(TUNING)} (seed 1), "
         f"calibration windows {windows} -->")  # fmt: skip
Path(OUT).mkdir(parents=True, exist_ok=True)
notes = Path(__file__).with_name("beyond_notes.md") if "__file__" in globals() else None
text = notes.read_text().split("<!-- split -->") if notes and notes.exists() else ["", ""]
document = (text[0].rstrip() + "\n\n" + text[-1].strip()
            + "\n\n## Study: 100 paired cases per test crowd, seeds 0 and 2 (not tuned on)\n"
            + table
            + "\n\n## Tuning runs (seed 1, 30 social-force cases each)\n\n" + tuning_md
            + "\n\n" + stamp + "\n")  # fmt: skip
(Path(OUT) / "beyond.md").write_text(document)
print(stamp)
