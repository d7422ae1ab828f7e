"""The paper's Table 1 (SPEC §9: 10 humans, 100 cases) and our rows beside it."""

from __future__ import annotations

import pandas as pd

from icp_pipeline.analysis.tables import CONFIG_COLUMNS

METRICS = ("sr", "itr", "sd", "pl", "nt", "cr")
# (method, ni, cs, es) -> (SR, ITR, SD, PL, NT, CR) means as printed in the paper (std left out).
PAPER_TABLE1: dict[tuple[str, int, int, str], tuple[float, ...]] = {
    ("orca", -1, -1, "-"): (0.99, 0.26, 1.23, 12.66, 17.48, float("nan")),
    ("offcp", -1, 8, "pse"): (0.99, 0.17, 1.28, 12.57, 11.35, 0.85),
    ("acp_a", -1, -1, "pse"): (0.99, 0.16, 1.29, 12.89, 11.60, 0.89),
    ("acp_w", -1, -1, "pse"): (0.98, 0.16, 1.30, 12.96, 11.66, 0.91),
    ("icp", 3, 8, "pse"): (0.98, 0.15, 1.32, 12.59, 11.12, 0.93),
    ("icp", 3, 2, "pse"): (0.97, 0.15, 1.32, 12.68, 11.21, 0.93),
    ("icp", 3, 4, "pse"): (0.96, 0.14, 1.32, 12.61, 11.13, 0.93),
    ("icp", 3, 16, "pse"): (0.97, 0.15, 1.32, 12.59, 11.09, 0.93),
    ("icp", 3, 32, "pse"): (0.96, 0.15, 1.32, 12.61, 11.11, 0.93),
    ("icp", 3, 64, "pse"): (0.96, 0.15, 1.32, 12.62, 11.12, 0.93),
    ("icp", 1, 8, "pse"): (0.98, 0.16, 1.32, 12.61, 11.16, 0.93),
    ("icp", 10, 8, "pse"): (0.99, 0.16, 1.30, 12.58, 11.10, 0.93),
    ("offcp", -1, 8, "sse"): (1.00, 0.16, 1.29, 12.39, 11.25, 0.82),
    ("acp_a", -1, -1, "sse"): (0.98, 0.15, 1.27, 12.58, 11.58, 0.91),
    ("acp_w", -1, -1, "sse"): (0.96, 0.14, 1.30, 13.46, 12.95, 0.96),
    ("icp", 3, 8, "sse"): (0.97, 0.14, 1.31, 12.58, 11.33, 0.90),
}


def compare_with_paper(table: pd.DataFrame, cases: pd.DataFrame) -> pd.DataFrame:
    """Our Table-1 means beside the paper's, for the rows the paper has.

    table: ``tables.table1`` output; cases: the cases it was built from (for ``cr_after_start``,
    the coverage without the first frame, mean over successful cases). Returns one row per
    matched configuration with ``<metric>`` (ours), ``<metric>_paper`` and ``cr_after_start``.
    """
    extra = (
        cases[cases["success"]]
        .groupby(list(CONFIG_COLUMNS), dropna=False, sort=False)["cr_after_start"]
        .mean()
        .rename("cr_after_start")
    )
    rows = []
    for _, r in table.iterrows():
        key = (r["method"], int(r["ni"]), int(r["cs"]), r["es"])
        if key not in PAPER_TABLE1:
            continue
        row = {"label": r["label"], "es": r["es"]}
        for m, paper in zip(METRICS, PAPER_TABLE1[key], strict=True):
            row[m] = r["sr"] if m == "sr" else r[f"{m}_mean"]
            row[f"{m}_paper"] = paper
        row["cr_after_start"] = extra.get(tuple(r[c] for c in CONFIG_COLUMNS), float("nan"))
        rows.append(row)
    return pd.DataFrame(rows)


def comparison_markdown(comparison: pd.DataFrame) -> str:
    """'ours / paper' per metric, one row per configuration."""
    head = ["Method", "ES", *(m.upper() for m in METRICS), "CR without t=0"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in comparison.iterrows():
        cells = [r["label"], r["es"].upper()]
        cells += [f"{r[m]:.2f} / {r[f'{m}_paper']:.2f}".replace("nan", "-") for m in METRICS]
        cells.append(f"{r['cr_after_start']:.2f}".replace("nan", "-"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
