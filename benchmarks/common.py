"""Small timing helpers shared by the benchmark scripts (figures, not assertions).

Every script prints its figures beside their targets (../shared/DESIGN.md "Speed") and beside
the figures measured at commit ``PREVIOUS_COMMIT`` (constants in each script), with the
machine's load average: the machine is shared, and timings taken under load are slower.
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import os
import time
from collections.abc import Callable

import numpy as np

PREVIOUS_COMMIT = "7a5421a"  # the figures each script compares against were measured there
FIGURE_HEADER = ["what", "median", "target", "/ target", f"at {PREVIOUS_COMMIT}", "/ previous"]


def median_time(fn: Callable[[], object], *, repeat: int = 200, warmup: int = 5) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = np.empty(repeat)
    for k in range(repeat):
        start = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - start
    return float(np.median(times))


def load_average() -> str:
    """The 1, 5 and 15 minute load averages and the core count, as one line."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def figure(
    what: str, value: float, unit: str, target: float | None = None, previous: float | None = None
) -> list[object]:
    """One table row: the figure, its target and previous figure, and the ratios to both."""

    def cell(x: float | None) -> str:
        return "-" if x is None else f"{x:.3g} {unit}"

    return [
        what,
        cell(value),
        cell(target),
        "-" if target is None else f"{value / target:.2f}",
        cell(previous),
        "-" if previous is None else f"{value / previous:.2f}",
    ]


def print_figures(rows: list[list[object]], load_before: str) -> None:
    """The figure table, with the load average before and after the measurement."""
    print(f"before: {load_before}")
    print_table(FIGURE_HEADER, rows)
    print(f"after:  {load_average()}")


def print_table(header: list[str], rows: list[list[object]]) -> None:
    """Print rows as an aligned plain-text table."""
    cells = [header] + [[f"{c:.3g}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
        if k == 0:
            print("  ".join("-" * w for w in widths))
