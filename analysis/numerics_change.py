"""Which results moved when the numerics changed: per configuration, the paired per-case
difference (new - old) of every metric with its 95 % bootstrap interval, for two sets of runs of
the same experiments (the same configurations, seeds and case indices).

Run: .venv/bin/python analysis/numerics_change.py OLD_RUNS NEW_RUNS --out FILE.md
(each a folder holding job folders, e.g. runs/results of the old and of the new code). A row is
listed when the interval of at least one metric excludes 0; the others are counted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from icp_pipeline.analysis.stats import bootstrap_mean
from icp_pipeline.analysis.tables import CONFIG_COLUMNS, load_runs

METRICS = ("success", "nt", "pl", "itr", "sd", "cr", "min_dist")
# the settings that identify a configuration of the tables; not the job hash, which also counts
# settings whose names changed with the code
IDENTITY = tuple(c for c in CONFIG_COLUMNS if c != "job_hash")


def _label(row: pd.Series, keys: list[str]) -> str:
    return " ".join(f"{k}={row[k]}" for k in keys if pd.notna(row[k]))


def paired_changes(old: pd.DataFrame, new: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """One row per (configuration, metric) with n pairs, mean difference new - old and its 95 %
    interval; ``moved`` when the interval excludes 0."""
    keys = [c for c in IDENTITY if c in old.columns and c in new.columns]
    filled = [k + "_key" for k in keys]
    frames = []
    for frame in (old, new):
        frame = frame.copy()
        for k, f in zip(keys, filled, strict=True):
            frame[f] = frame[k].astype(object).map(lambda v: "null" if pd.isna(v) else str(v))
        frames.append(frame)
    pairs = frames[0].merge(frames[1], on=[*filled, "case"], suffixes=("_old", "_new"))
    shown = [k for k, f in zip(keys, filled, strict=True) if pairs[f].nunique() > 1]  # varying
    rng = np.random.default_rng(seed)
    rows = []
    for _, group in pairs.groupby(filled, sort=False, dropna=False):
        first = group.iloc[0]
        label = _label(pd.Series({k: first[k + "_new"] for k in shown}), shown)
        for metric in METRICS:
            both = group[[metric + "_old", metric + "_new"]].astype(float).dropna()
            diff = (both[metric + "_new"] - both[metric + "_old"]).to_numpy()
            mean, lo, hi = bootstrap_mean(diff, rng)
            rows.append({"configuration": label, "metric": metric, "n": len(diff),
                         "mean_old": both[metric + "_old"].mean(),
                         "mean_new": both[metric + "_new"].mean(),
                         "difference": mean, "low": lo, "high": hi,
                         "moved": bool(len(diff)) and (lo > 0 or hi < 0)})  # fmt: skip
    return pd.DataFrame(rows)


def report(changes: pd.DataFrame, title: str) -> str:
    """Markdown: the configurations with a moved metric, and the counts."""
    moved = changes[changes["moved"]]
    configs = changes["configuration"].nunique()
    lines = [f"### {title}", "",
             f"{configs} configurations compared, {len(changes)} (configuration, metric) pairs; "
             f"{len(moved)} moved (95 % paired interval of new - old excludes 0), in "
             f"{moved['configuration'].nunique()} configurations.", ""]  # fmt: skip
    if len(moved):
        lines += ["| configuration | metric | n | old | new | new - old [95 %] |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for _, r in moved.iterrows():
            lines.append(f"| {r['configuration']} | {r['metric']} | {r['n']} | "
                         f"{r['mean_old']:.4g} | {r['mean_new']:.4g} | {r['difference']:+.4g} "
                         f"[{r['low']:+.4g}, {r['high']:+.4g}] |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    sections = []
    for study in sorted(p.name for p in args.new.iterdir() if p.is_dir()):
        if not (args.old / study).is_dir():
            continue
        old = load_runs([args.old / study]).cases
        new = load_runs([args.new / study]).cases
        changes = paired_changes(old, new)
        sections.append(report(changes, study))
        changes.to_csv(args.out.with_name(f"{args.out.stem}_{study}.csv"), index=False)
    args.out.write_text("\n".join(sections))
    print(args.out.read_text())


if __name__ == "__main__":
    main()
