"""The Table 1 grid (``-m experiment=table1``: 16 rows x 100 cases, 10 humans, 2 joblib jobs)
end to end: wall time beside the DESIGN target and the figure at 7a5421a (``PREVIOUS_COMMIT``),
and the CPU time of the processes (the figure to compare when the shared machine is busy).

Run: .venv/bin/python benchmarks/bench_grid.py [--cases 100]   (minutes; `make bench` runs it
last, BENCH_GRID=0 skips it). Outputs go to a temporary folder, removed afterwards.
"""

from __future__ import annotations

import icp_pipeline  # noqa: F401  (first: the numerics contract pins numpy and BLAS)

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import figure, load_average, print_figures

TARGET_S = 90.0  # DESIGN "Speed"
PREVIOUS_S = 181.0  # at 7a5421a, quiet machine (DESIGN: 3 min 01 s; 6 min 07 s loaded)
ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cases", type=int, default=100)
    args = parser.parse_args()
    load = load_average()
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "-m", "icp_pipeline", "-m", "experiment=table1",
                   f"cases={args.cases}", "name=bench_grid", f"hydra.sweep.dir={out}",
                   "progress=false"]  # fmt: skip
        tic = time.perf_counter()
        subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
        wall = time.perf_counter() - tic
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = usage.ru_utime + usage.ru_stime
    scale = args.cases / 100
    rows = [
        figure(f"Table 1 grid, 16 rows x {args.cases} cases, wall", wall, "s",
               TARGET_S * scale, PREVIOUS_S * scale),
        figure("  CPU time of all its processes", cpu, "s"),
    ]  # fmt: skip
    print_figures(rows, load)


if __name__ == "__main__":
    main()
