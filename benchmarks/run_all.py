"""Run every benchmark script of this folder in turn (each prints its own table of figures
beside their targets and the figures at 7a5421a, with the machine's load). The Table 1 grid
(bench_grid.py, minutes) runs last; BENCH_GRID=0 skips it."""

import os
import runpy
import sys
from pathlib import Path

from icp_pipeline import numerics  # first: the numerics contract pins numpy and BLAS

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    sys.path.insert(0, str(HERE))  # the scripts import benchmarks/common.py as a sibling
    machine = numerics.effective()
    print(f"machine: {numerics.summary(machine)}")
    for line in numerics.breaches(machine):
        print(f"outside the numerics contract: {line}")
    scripts = sorted(p for p in HERE.glob("bench_*.py") if p.name != "bench_grid.py")
    if os.environ.get("BENCH_GRID", "1") != "0":
        scripts.append(HERE / "bench_grid.py")
    for script in scripts:
        print(f"\n== {script.name}", flush=True)
        argv, sys.argv = sys.argv, [str(script)]
        try:
            runpy.run_path(str(script), run_name="__main__")
        finally:
            sys.argv = argv
